"""Evaluation in lockstep (several test envs, one batched policy call per step) gives each
episode the result it gets when evaluated alone, whatever the number of envs."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from sd.agent.agent import Agent
from sd.agent.config import make_config
from sd.agent.driver import Driver, evaluate, make_env
from sd.methods import load_method


class _SeedLengthEnv:
    """An env whose episode length and rewards depend on the reset seed and the actions, so
    drivers finish at different times and a wrong action shows in the return."""

    class _Space:
        shape = (2,)

    action_space = _Space()

    def reset(self, seed=None):
        self.rng = np.random.default_rng(seed)
        self.length, self.t = 3 + seed % 5, 0
        return self._obs(), {}

    def _obs(self):
        return {"image": self.rng.integers(0, 256, (64, 64, 3), dtype=np.uint8)}

    def step(self, action):
        self.t += 1
        reward = float(np.sum(action * np.array([1.0, -0.5])))
        return self._obs(), reward, False, self.t >= self.length, {}

    def close(self):
        pass


def _tiny_agent(action_dim: int) -> Agent:
    cfg = make_config(size="tiny")
    return Agent(cfg.agent, load_method("dreamer"), action_dim, seed=0)


@pytest.mark.parametrize("mode", ["sample", "mode"])
def test_lockstep_returns_match_sequential_with_uneven_lengths(mode):
    agent = _tiny_agent(2)
    seeds = [11, 12, 13, 14, 15, 16, 17]          # lengths 4, 5, 6, 7, 3, 4, 5
    results = {}
    for n_envs in (1, 3):
        drivers = [Driver(_SeedLengthEnv()) for _ in range(n_envs)]
        finished = []
        results[n_envs] = evaluate(agent, drivers, len(seeds), seeds, mode,
                                   torch.Generator().manual_seed(5), finished.append)
        assert [len(f) for f in finished] == list(range(1, len(seeds) + 1))   # progress per episode
    assert results[1]["length_mean"] == np.mean([3 + s % 5 for s in seeds])
    for n_envs in (3,):
        np.testing.assert_allclose(results[n_envs]["returns"], results[1]["returns"], rtol=1e-5, atol=1e-6)
    if mode == "sample":                          # the noise is per episode: returns differ
        assert len(set(np.round(results[1]["returns"], 6))) == len(seeds)


def test_evaluation_generator_changes_the_noise():
    agent = _tiny_agent(2)
    seeds = [11, 12, 13]
    a = evaluate(agent, Driver(_SeedLengthEnv()), 3, seeds, "sample", torch.Generator().manual_seed(1))
    b = evaluate(agent, Driver(_SeedLengthEnv()), 3, seeds, "sample", torch.Generator().manual_seed(2))
    assert a["returns"] != b["returns"]


def test_act_batch_rows_match_act_alone():
    """A row of a batched act call, with its own generator, equals `act` on that observation
    with a generator in the same state; rows are independent of each other."""
    agent = _tiny_agent(3)
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (4, 64, 64, 3), dtype=np.uint8)
    state = tuple(t.expand(4, -1).clone() for t in agent.initial_state())
    gens = [torch.Generator().manual_seed(100 + i) for i in range(4)]
    actions, _ = agent.act_batch({"image": images}, state, np.ones(4, bool), "sample", gens)
    for i in range(4):
        alone, _ = agent.act({"image": images[i]}, agent.initial_state(), True, "sample",
                             torch.Generator().manual_seed(100 + i))
        np.testing.assert_allclose(actions[i], alone, rtol=1e-5, atol=1e-6)
    assert not np.allclose(actions[0], actions[1])


def test_lockstep_on_a_real_env_matches_sequential():
    """The real cartpole (clean env, fast render): 3 episodes of 15 steps, 1 env vs 2."""
    cfg = make_config(size="tiny", task="dmc/cartpole-swingup", render_quality="fast", episode_limit=15)
    spec = load_method("dreamer-star")
    out, agent = {}, None
    for n_envs in (1, 2):
        drivers = [Driver(make_env(cfg, spec, "test", 0), None, cfg.episode_limit) for _ in range(n_envs)]
        agent = agent or Agent(cfg.agent, spec, int(drivers[0].env.action_space.shape[0]), seed=0)
        try:
            out[n_envs] = evaluate(agent, drivers, 3, [7, 8, 9], "sample", torch.Generator().manual_seed(0))
        finally:
            for d in drivers:
                d.env.close()
    assert out[1]["length_mean"] == 15
    np.testing.assert_allclose(out[2]["returns"], out[1]["returns"], rtol=1e-4, atol=1e-5)


class _MaskedEnv(_SeedLengthEnv):
    """With a GT mask and its parts map (four random parts per frame) for mask-model methods."""

    def _obs(self):
        obs = super()._obs()
        obs["parts"] = self.rng.integers(0, 5, (64, 64)).astype(np.int32)   # 0 = background
        obs["mask"] = obs["parts"] > 0
        return obs


def test_random_mask_corruption_is_per_episode_in_evaluation():
    """As Input acts on the image masked by a random corruption of the GT mask: each eval
    episode draws its corruption from its own seed, so lockstep matches sequential, and the
    training stream of the shared mask source is left where it was."""
    from sd.masks import load_mask_source, make_obs_hook

    cfg = make_config(size="tiny")
    agent = Agent(cfg.agent, load_method("as-input@corrupt-drop0.5"), 2, seed=0)
    hook = make_obs_hook(load_mask_source("corrupt-drop0.5", seed=0))
    before = hook.state_dict()
    seeds = [21, 22, 23, 24]
    out = {}
    for n_envs in (1, 3):
        drivers = [Driver(_MaskedEnv(), hook, episode_hook_state=True) for _ in range(n_envs)]
        out[n_envs] = evaluate(agent, drivers, len(seeds), seeds, "mode")
    assert out[3]["ious"] == out[1]["ious"]
    assert len(set(out[1]["ious"])) == len(seeds)          # the corruption is random per episode
    np.testing.assert_allclose(out[3]["returns"], out[1]["returns"], rtol=1e-5, atol=1e-6)
    assert hook.state_dict() == before
    # a training driver (no episode state) advances the shared stream
    train = Driver(_MaskedEnv(), hook)
    train.reset(21)
    train.step(np.zeros(2, np.float32))
    assert hook.state_dict() != before


def test_evaluation_time_is_not_training_time_on_the_progress_bar():
    """During an evaluation a second bar counts episodes; afterwards the training bar's clock
    has moved past the evaluation, so its rate and ETA come from training steps only."""
    import io
    import time

    from tqdm import tqdm

    from sd.agent.progress import EvalProgress

    cfg = make_config(size="tiny", eval_episodes=3)
    stream = io.StringIO()
    train_bar = tqdm(total=100, file=stream, mininterval=0)
    train_bar.update(10)
    start, last_print = train_bar.start_t, train_bar.last_print_t
    with EvalProgress(cfg, 10, train_bar) as progress:
        assert cfg.progress
        time.sleep(0.3)                              # an evaluation that takes a while
        progress([5.0])
        progress([5.0, 7.0])
        progress([5.0, 7.0, 9.0])
    assert train_bar.start_t - start >= 0.3 and train_bar.last_print_t - last_print >= 0.3
    train_bar.close()


def _segformer_hook():
    """A real SegFormer MiT-b0 mask source (random init: cost and batching do not depend on
    the weights), its predict calls recorded by batch size."""
    from sd.masks import make_obs_hook
    from sd.masks.segformer import SegformerMaskModel, SegformerSettings

    model = SegformerMaskModel(5, settings=SegformerSettings(input_size=64, seed=3))
    calls, predict = [], model.predict

    def counted(images, **kw):
        calls.append(len(images))
        return predict(images, **kw)

    model.predict = counted
    return make_obs_hook(model), calls


def test_batched_mask_hook_equals_per_frame_masks():
    """Evaluation hooks its lockstep envs' frames in one SegFormer call; the masks equal the
    per-frame ones. Tolerance: at most 1 pixel in 1,000 may differ (a logit tie flipped by
    float32 rounding in a batched convolution); measured: none differ."""
    hook, calls = _segformer_hook()
    rng = np.random.default_rng(0)
    frames = [{"image": rng.integers(0, 256, (64, 64, 3), dtype=np.uint8),
               "mask": rng.random((64, 64)) < 0.3} for _ in range(6)]
    one_by_one = [hook(f)["mask_fm"] for f in frames]
    batched = hook.batch(frames)
    assert calls == [1] * 6 + [6]
    for f, alone, b in zip(frames, one_by_one, batched):
        assert b["image"] is f["image"] and "mask_fm" not in f
        assert b["mask_fm"].dtype == bool and b["mask_fm"].shape == (64, 64)
        assert np.mean(b["mask_fm"] != alone) <= 1e-3
    share = np.mean(one_by_one)
    assert 0.02 < share < 0.98, share        # the masks are not all one class: the check can fail


def test_lockstep_evaluation_batches_the_mask_model_and_matches_sequential():
    """As Input acts on the image masked by the mask model, so a wrong mask changes the
    actions: 3 lockstep envs (one predict call of 3 frames per step) give each episode the
    IoUs and return it gets alone, one frame per call."""
    cfg = make_config(size="tiny")
    agent = Agent(cfg.agent, load_method("as-input@segformer-5"), 2, seed=0)
    seeds = [31, 32, 33, 34]
    out, sizes = {}, {}
    for n_envs in (1, 3):
        hook, calls = _segformer_hook()
        drivers = [Driver(_MaskedEnv(), hook, episode_hook_state=True) for _ in range(n_envs)]
        out[n_envs] = evaluate(agent, drivers, len(seeds), seeds, "mode")
        sizes[n_envs] = set(calls)
    assert sizes[1] == {1} and 3 in sizes[3]
    np.testing.assert_allclose(out[3]["ious"], out[1]["ious"], atol=1e-3)
    np.testing.assert_allclose(out[3]["returns"], out[1]["returns"], rtol=1e-4, atol=1e-5)
    assert len(set(np.round(out[1]["ious"], 6))) == len(seeds)


class _SuccessEnv(_SeedLengthEnv):
    """Meta-World-like: info["success"] on the steps where the seed says so (seed 41: at
    step 2 only, then not again; seed 42: never)."""

    def reset(self, seed=None):
        obs, _ = super().reset(seed)
        return obs, {"success": False}

    def step(self, action):
        obs, reward, term, trunc, _ = super().step(action)
        return obs, reward, term, trunc, {"success": self.seed_success and self.t == 2}

    def __init__(self):
        self.seed_success = True


def test_evaluation_reports_success_at_any_step_where_the_env_has_the_signal():
    agent = _tiny_agent(2)

    class Env(_SuccessEnv):
        def reset(self, seed=None):
            self.seed_success = seed == 41
            return super().reset(seed)

    out = evaluate(agent, [Driver(Env()), Driver(Env())], 3, [41, 42, 41], "mode")
    assert out["successes"] == [True, False, True]          # step 2's success counts at the end
    assert out["success_rate"] == pytest.approx(2 / 3)
    plain = evaluate(agent, Driver(_SeedLengthEnv()), 2, [11, 12], "mode")
    assert "success_rate" not in plain and "successes" not in plain     # DMC rows stay as they were
