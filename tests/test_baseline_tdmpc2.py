"""TD-MPC2 baseline (baselines/tdmpc2): its maths on hand-made tensors (SimNorm, two-hot,
random shift, frame stacks and sub-trajectory sampling, the consistency loss), MPPI on a
one-dimensional latent problem with a known best action, a tiny agent learning on a fixed
dataset of a real env, and the script end to end through its real loop, with kill -9 and
resume giving the logs of an uninterrupted run."""
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
import yaml

from sd.agent.replay import Replay
from sd.agent.run import KILL_AT_STEP_ENV
from sd.runtime import load_sibling
from tests.helpers import rows

FOLDER = Path(__file__).resolve().parent.parent / "baselines" / "tdmpc2"


T = load_sibling(FOLDER / "train.py", "tdmpc2")
SCRIPT = load_sibling(FOLDER / "train.py", "train", "tdmpc2_train_script")

TIMING = {"fps", "ups", "time", "time/act_ms"}
# a tiny, cheap configuration: the paper's recipe with the tiny model, small batches, half
# an update per agent step and a small planning budget (the planner itself is the paper's)
COMMON = ["--task", "dmc/cartpole-swingup", "--seed", "1", "--size", "tiny", "--render-quality", "fast",
          "--threads", "1", "--no-progress", "--eval-episodes", "1", "--eval-every", "200",
          "--log-every", "100", "--ckpt-every", "100", "--prefill", "100",
          "--set", "episode_limit=50", "--set", "baseline.batch_size=4", "--set", "baseline.utd=0.5",
          "--set", "baseline.num_samples=64", "--set", "baseline.num_elites=8",
          "--set", "baseline.num_pi_trajs=4", "--set", "baseline.iterations=2"]


def strip_timing(items):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in items]


# --- maths on hand-made tensors ----------------------------------------------------------

def test_simnorm_outputs_are_simplices_per_group():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(5, 3, 32, generator=g) * 4
    x[0, 0, :8] += 200.0                              # a group far above the rest of its row
    y = T.simnorm(x, 8)
    groups = y.view(5, 3, 4, 8)
    assert y.shape == x.shape and (y >= 0).all()
    assert torch.allclose(groups.sum(-1), torch.ones(5, 3, 4), atol=1e-6)
    # softmax within each group, not across the row or across groups
    assert torch.allclose(groups, torch.softmax(x.view(5, 3, 4, 8), -1), atol=1e-6)
    assert not torch.allclose(y, torch.softmax(x, -1), atol=1e-3)
    # shifting one group leaves it unchanged (softmax) and the other groups too
    x2 = x.clone()
    x2[..., 8:16] += 3.0
    assert torch.allclose(T.simnorm(x2, 8), y, atol=1e-6)
    # gradients flow and sum to zero within a group (the simplex constraint)
    z = x.clone().requires_grad_(True)
    (T.simnorm(z, 8) * torch.randn(5, 3, 32, generator=g)).sum().backward()
    assert torch.allclose(z.grad.view(5, 3, 4, 8).sum(-1), torch.zeros(5, 3, 4), atol=1e-5)


def _two_hot_code(values, bins):
    """The regression target soft_ce puts on each value, read off its gradient at zero
    logits: d CE / d logits = softmax(logits) - code."""
    logits = torch.zeros(len(values), len(bins), requires_grad=True)
    T.soft_ce(logits, values, bins).sum().backward()
    return 1.0 / len(bins) - logits.grad


def test_two_hot_regression_round_trips():
    bins = torch.linspace(-10, 10, 101)
    values = torch.tensor([0.0, 0.37, -1.5, 3.0, 42.0, -250.0, 1000.0, 1e6, -1e6])
    code = _two_hot_code(values, bins)
    assert torch.allclose(code.sum(-1), torch.ones(9), atol=1e-5) and (code > -1e-6).all()
    support = code > 1e-6
    assert (support.sum(-1) <= 2).all()
    for row in support:                                        # two neighbouring bins
        where = torch.nonzero(row).flatten()
        assert where.numel() == 1 or where[1] - where[0] == 1
    # in symlog space the code interpolates linearly; values beyond +-10 go to the end bin
    symlog = torch.sign(values) * torch.log1p(values.abs())
    assert torch.allclose(code @ bins, symlog.clamp(-10, 10), atol=1e-4)
    # decoding the code as logits gives the value back (the end bin for +-1e6)
    decoded = T.decode(torch.log(code.clamp_min(0) + 1e-30), bins)
    want = torch.sign(values) * torch.expm1(symlog.abs().clamp(max=10))
    assert torch.allclose(decoded, want, rtol=1e-3, atol=1e-3)
    assert torch.allclose(decoded[:7], values[:7], rtol=1e-3, atol=1e-3)
    # the cross-entropy is smallest for the code itself (its entropy)
    own = T.soft_ce(torch.log(code[3] + 1e-9), values[3], bins)
    other = T.soft_ce(torch.log(code[2] + 1e-9), values[3], bins)
    assert own < other


def test_random_shift_is_replicate_padding_then_a_crop():
    g = torch.Generator().manual_seed(0)
    x = torch.randint(0, 256, (6, 9, 64, 64), generator=g, dtype=torch.uint8)
    offsets = torch.tensor([[0, 0], [6, 6], [3, 3], [0, 6], [5, 1], [2, 4]])
    padded = F.pad(x.float(), (3, 3, 3, 3), mode="replicate")
    want = torch.stack([padded[i, :, dy:dy + 64, dx:dx + 64] for i, (dy, dx) in enumerate(offsets.tolist())])
    got = T.shift_crop(x, offsets, 3)
    assert got.dtype == torch.uint8 and torch.equal(got.float(), want)
    assert torch.equal(got[2], x[2])                            # offset (pad, pad): no shift
    assert not torch.equal(got[1], x[1])


def _numbered_replay(lengths):
    """Episodes of the given lengths (agent steps); every transition's image, action and
    reward carry its global index, so a sampled batch shows where each entry came from."""
    replay = Replay(10_000, 64, None, seed=0)
    index = 0
    for length in lengths:
        for t in range(length + 1):                   # + the last observation
            replay.add({"image": np.full((64, 64, 3), index % 251, np.uint8),
                        "action": np.array([index], np.float32), "reward": np.float32(index),
                        "is_first": t == 0, "is_last": t == length, "is_terminal": False})
            index += 1
    return replay


def test_sub_trajectories_stay_in_one_episode_and_stack_frames_like_a_reset():
    lengths = [5, 9, 3, 12]
    starts = np.cumsum([0] + [n + 1 for n in lengths])[:-1]
    episode_of = np.concatenate([np.full(n + 1, e) for e, n in enumerate(lengths)])
    replay = _numbered_replay(lengths)
    batch = T.sample_batch(replay, 64, horizon=3, frames=3)
    assert batch["obs"].shape == (4, 64, 9, 64, 64) and batch["action"].shape == (3, 64, 1)
    for b in range(64):
        ids = batch["obs"][:, b, ::3, 0, 0].astype(int)          # (H+1, F): frame index per slot
        now = ids[:, -1]
        assert (np.diff(now) == 1).all()                         # consecutive observations
        assert len(set(episode_of[now])) == 1                    # inside one episode
        start = starts[episode_of[now[0]]]
        for t in range(4):
            want = np.maximum(now[t] - 2 + np.arange(3), start)  # earlier frames repeat the first
            assert (ids[t] == want).all(), (b, t, ids[t], want)
        assert (batch["action"][:, b, 0] == now[:-1]).all()      # the action taken at obs t
        assert (batch["reward"][:, b] == now[1:]).all()          # the reward on reaching t+1
    # windows really are redrawn: some batch row starts an episode's rollout at its first step
    firsts = {int(batch["obs"][0, b, -3, 0, 0]) for b in range(64)}
    assert firsts & set(starts.tolist())
    # episodes no longer than the horizon give no window: a one-line error, not a hang
    with pytest.raises(T.UserError, match="horizon=3"):
        T.sample_batch(_numbered_replay([2, 2, 2]), 4, horizon=3, frames=3, max_tries=20)


def test_acting_history_is_the_replays_stack_when_seeding_ends_inside_an_episode():
    # steps numbered by frame value; an episode starts at step 4 (is_first); the acting
    # state built from the latest F-1 replayed steps must hold the frames stack_index gives
    # the same observation (earlier ones clamped to the episode's first frame)
    n, frames = 9, 3
    images = np.arange(n, dtype=np.uint8)[:, None, None, None] * np.ones((1, 2, 2, 3), np.uint8)
    is_first = np.zeros(n, bool)
    is_first[[0, 4]] = True
    want = T.stack_index(is_first[None], frames)[0]                # (n-F+1, F): frames of obs F-1..n-1
    for now in range(1, n):                                        # the observation being acted on
        if is_first[now]:
            continue                    # an episode's first step starts a fresh stack (is_first)
        k = min(frames - 1, now)                                   # what replay.latest(F-1) returns
        window_first = is_first[now - k:now].copy()
        window_first[0] = True                                     # as Replay.latest marks it
        hist = T.history_frames(images[now - k:now], window_first, frames)
        assert hist.shape == (frames - 1, 3, 2, 2)
        got = list(hist[:, 0, 0, 0]) + [now]
        start = max(i for i in range(now + 1) if is_first[i])
        expect = [max(now - frames + 1 + j, start) for j in range(frames)]
        assert got == expect, (now, got, expect)
        if now >= frames - 1:
            assert expect == list(want[now - frames + 1])
    agent = T.TDMPC2Agent(T.resolve({"model_size": "tiny"}, "tiny"), action_dim=1, discount=0.99)
    frames64 = np.zeros((2, 3, 64, 64), np.uint8)
    frames64[1] = 7
    hist_state, mean = agent.state_with_history(frames64)
    assert hist_state.shape == agent.initial_state()[0].shape and int(hist_state.view(2, 3, 64, 64)[1].min()) == 7
    assert not mean.any()


def test_a_row_plans_the_same_alone_and_in_lockstep_with_other_envs():
    # evaluation runs envs in lockstep and promises per-episode results that do not depend on
    # how many share the batch: a row's plan must not depend on the other rows
    agent = T.TDMPC2Agent(T.resolve({"model_size": "tiny"}, "tiny"), action_dim=6, discount=0.99, seed=3)
    images = np.random.default_rng(0).integers(0, 256, (3, 64, 64, 3), dtype=np.uint8)
    state = tuple(t.expand(3, -1).clone() for t in agent.initial_state())
    gens = [torch.Generator().manual_seed(i) for i in range(3)]
    together, _ = agent.act_batch({"image": images}, state, np.ones(3, bool), "eval", gens)
    alone, _ = agent.act_batch({"image": images[1:2]}, agent.initial_state(), np.ones(1, bool), "eval",
                               [torch.Generator().manual_seed(1)])
    assert np.array_equal(together[1], alone[0])


def test_consistency_loss_is_zero_when_dynamics_match_the_encoders_next_latent():
    torch.manual_seed(0)
    model = T.WorldModel(T.resolve({"model_size": "tiny"}, "tiny"), action_dim=2)
    g = torch.Generator().manual_seed(1)
    z0 = T.simnorm(torch.randn(7, model.h.latent_dim, generator=g), 8)
    actions = torch.rand(3, 7, 2, generator=g) * 2 - 1
    with torch.no_grad():                                      # "encoder" latents = the dynamics' own
        targets, z = [], z0
        for t in range(3):
            z = model.next(z, actions[t])
            targets.append(z)
        targets = torch.stack(targets)
    loss, zs = T.consistency_loss(z0, actions, targets, model.next, rho=0.5)
    assert float(loss.detach()) == 0.0 and zs.shape == (4, 7, model.h.latent_dim)
    # a mismatch at step t costs rho^t MSE / H: temporal decay of the paper's objective
    for t in (0, 2):
        off = targets.clone()
        off[t] = torch.roll(off[t], 1, dims=0)
        mse = F.mse_loss(targets[t], off[t])
        loss_t, _ = T.consistency_loss(z0, actions, off, model.next, rho=0.5)
        assert torch.isclose(loss_t, 0.5 ** t * mse / 3, rtol=1e-5)


class Line:
    """A hand-made 1-D latent world: z' = z + a, reward -(z')^2, no value beyond the
    horizon, a random policy prior. From z the best first action is -z. (The planner's
    model interface: latents (N, S or 1, 1) broadcast against actions (N, S, 1).)"""
    num_q = 2

    def next(self, z, a):
        return z + a

    def reward(self, z, a):
        return -((z + a) ** 2)[..., 0]

    def pi(self, z, eps):
        return torch.tanh(eps)

    def q_avg(self, z, a, pairs):
        return torch.zeros(a.shape[:2])


PLAN = dict(horizon=3, iterations=6, num_samples=512, num_elites=64, num_pi_trajs=24,
            min_std=0.05, max_std=2.0, temperature=0.5, discount=0.99)


def test_mppi_finds_the_known_best_action_of_a_one_dimensional_latent_problem():
    p = T.PlanSettings(**PLAN)
    z = torch.tensor([[0.5], [-0.3], [0.0], [0.8]])
    gens = [torch.Generator().manual_seed(s) for s in range(4)]
    action, mean = T.mppi(Line(), z, torch.zeros(4, 3, 1), torch.ones(4, dtype=torch.bool), True,
                          T.RowNoise(gens, 4, "cpu"), p)
    assert torch.allclose(action[:, 0], -z[:, 0], atol=0.06), action
    assert torch.allclose(mean[:, 0, 0], -z[:, 0], atol=0.03)      # the fitted plan
    assert mean[:, 1:].abs().max() < 0.1                             # then stay at 0
    # a row planned alone draws what it draws in the batch (its own generator)
    alone, _ = T.mppi(Line(), z[1:2], torch.zeros(1, 3, 1), torch.ones(1, dtype=torch.bool), True,
                      T.RowNoise([torch.Generator().manual_seed(1)], 1, "cpu"), p)
    assert torch.allclose(alone, action[1:2], atol=1e-6)
    # training mode adds noise of the final std (>= min_std) around the chosen elite
    noisy, _ = T.mppi(Line(), z, torch.zeros(4, 3, 1), torch.ones(4, dtype=torch.bool), False,
                      T.RowNoise([torch.Generator().manual_seed(s) for s in range(4)], 4, "cpu"), p)
    assert not torch.allclose(noisy, action) and (noisy - action).abs().max() < 0.5


def test_mppi_warm_starts_from_the_previous_plan_unless_an_episode_starts():
    # one iteration with a tiny std and no policy samples: the plan stays where it starts
    p = T.PlanSettings(**{**PLAN, "iterations": 1, "num_pi_trajs": 0, "min_std": 1e-4,
                          "max_std": 1e-4})

    class Flat(Line):
        def reward(self, z, a):
            return torch.zeros(a.shape[:2])

    prev = torch.tensor([[[0.9], [0.4], [-0.7]]]).repeat(2, 1, 1)
    action, mean = T.mppi(Flat(), torch.zeros(2, 1), prev, torch.tensor([False, True]), True,
                          T.RowNoise([torch.Generator().manual_seed(0)], 2, "cpu"), p)
    assert torch.allclose(action[0], torch.tensor([0.4]), atol=1e-3)    # shifted by one step
    assert torch.allclose(mean[0, :, 0], torch.tensor([0.4, -0.7, 0.0]), atol=1e-3)
    assert torch.allclose(action[1], torch.tensor([0.0]), atol=1e-3)    # a new episode: from 0


# --- learning on a fixed dataset of a real env --------------------------------------------

@pytest.fixture(scope="module")
def cartpole_replay():
    """Two episodes of 100 agent steps of uniform random actions on the clean cartpole."""
    import sd.envs

    env = sd.envs.make("dmc/cartpole-swingup", distracted=False, render_quality="fast",
                       with_mask=False, seed=0)
    replay = Replay(10_000, 1024, None, seed=0)
    rng = np.random.default_rng(0)
    try:
        for episode in range(2):
            obs, _ = env.reset(seed=episode)
            reward = 0.0
            for t in range(100):
                action = rng.uniform(-1, 1, 1).astype(np.float32)
                replay.add({"image": obs["image"], "action": action, "reward": np.float32(reward),
                            "is_first": t == 0, "is_last": False, "is_terminal": False})
                obs, reward, *_ = env.step(action)
            replay.add({"image": obs["image"], "action": np.zeros(1, np.float32),
                        "reward": np.float32(reward), "is_first": False, "is_last": True,
                        "is_terminal": False})
    finally:
        env.close()
    return replay


def test_tiny_agent_lowers_its_losses_on_a_fixed_dataset(cartpole_replay):
    torch.manual_seed(0)
    h = T.resolve({"model_size": "tiny", "batch_size": 8}, "tiny")
    agent = T.TDMPC2Agent(h, action_dim=1, discount=0.99, seed=0)
    before = {k: v.clone() for k, v in agent.model.q.state_dict().items() if k.startswith("target_")}
    history = []
    for _ in range(120):
        batch = T.sample_batch(cartpole_replay, h.batch_size, h.horizon, h.frame_stack)
        history.append({k: float(v) for k, v in agent.update(batch).items()})
    first = {k: np.mean([m[k] for m in history[:20]]) for k in history[0]}
    last = {k: np.mean([m[k] for m in history[-20:]]) for k in history[0]}
    for key in ("loss/total", "loss/reward", "loss/value", "loss/consistency"):
        assert last[key] < 0.6 * first[key], (key, first[key], last[key])
    assert all(np.isfinite(v) for m in history for v in m.values())
    # the target Qs moved towards the online Qs by Polyak averaging, and lag behind them
    q = agent.model.q
    assert any(not torch.equal(before[k], getattr(q, k)) for k in before)
    assert not torch.equal(q.target_w3, q.w3)


# --- the script end to end ----------------------------------------------------------------

@pytest.mark.parametrize("override,match", [
    ("baseline.nope=1", "unknown tdmpc2 hyperparameter 'nope'; valid:"),
    ("baseline.eval_act=dream", "unknown tdmpc2 eval_act 'dream'; valid: plan, policy"),
    ("baseline.model_size=huge", "unknown tdmpc2 model_size 'huge'; valid:"),
    ("baseline.num_elites=0", "num_elites=0 is out of range"),
    ("baseline.dropout=1.0", "dropout=1.0 is out of range"),
    ("baseline.simnorm_dim=0", "simnorm_dim=0 is out of range"),
])
def test_bad_hyperparameters_are_one_line_errors(tmp_path, capsys, override, match):
    code = SCRIPT.main(["--task", "dmc/cartpole-swingup", "--steps", "10", "--out", str(tmp_path / "r"),
                        "--set", override])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and match in err, err
    assert not (tmp_path / "r").exists()


def _kill9_run(argv, out, kill_at, timeout):
    """The script in a subprocess that SIGKILLs itself when the checkpoint due at env step
    `kill_at` would be written (sd.agent.run's test hook): a known point, no race."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", KILL_AT_STEP_ENV: str(kill_at)}
    proc = subprocess.run([sys.executable, str(FOLDER / "train.py"), *argv], stdout=subprocess.DEVNULL,
                          stderr=subprocess.PIPE, env=env, timeout=timeout)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()[-2000:]
    assert (out / "ckpt" / "latest.pt").exists() and not (out / "done").exists()


def test_script_runs_end_to_end_and_resumes_after_kill9_with_the_same_logs(tmp_path, capsys, long_timeout):
    ref, crashed = tmp_path / "ref", tmp_path / "crashed"
    argv = COMMON + ["--steps", "300"]
    assert SCRIPT.main(argv + ["--out", str(ref)]) == 0
    # the run folder contract
    for name in ("config.yaml", "provenance.json", "metrics.jsonl", "eval.jsonl", "eval.csv", "done",
                 "ckpt/final.pt"):
        assert (ref / name).exists(), name
    assert list((ref / "tb").glob("events.out.tfevents.*"))
    assert not (ref / "ckpt" / "replay").exists()
    config = yaml.safe_load((ref / "config.yaml").read_text())
    assert config["baseline"]["model_size"] == "tiny" and config["baseline"]["num_samples"] == 64
    assert config["baseline"]["horizon"] == 3 and config["method_spec"]["env"] == "distracted"
    assert config["env"]["split"] == "train" and config["derived"]["discount"] == 0.99
    evals = rows(ref / "eval.jsonl")
    assert [r["step"] for r in evals] == [0, 200, 300]
    assert all(len(r["returns"]) == 1 and np.isfinite(r["return_mean"]) for r in evals)
    metrics = rows(ref / "metrics.jsonl")
    assert [r["step"] for r in metrics] == [100, 200, 300]
    # seeding: 50 random agent steps, then their updates at once (utd 0.5: 25), then 0.5 per step
    assert [r["updates"] for r in metrics] == [25, 50, 75]
    assert {"loss/consistency", "loss/reward", "loss/value", "loss/pi", "time/act_ms"} <= set(metrics[-1])
    done = json.loads((ref / "done").read_text())
    assert done["steps"] == 300 and done["evals"] == 3 and done["updates"] == 75

    # kill -9 at the checkpoint due at step 200 (episodes are 100 env steps): the last
    # checkpoint is step 100's, and rows of step 200 were already written. This run keeps
    # its checkpoint when it finishes (a resumable setting: the configs still match)
    keep = ["--set", "keep_checkpoint=true"]
    _kill9_run(argv + keep + ["--out", str(crashed)], crashed, 200, long_timeout)
    ckpt = torch.load(crashed / "ckpt" / "latest.pt", map_location="cpu", weights_only=True)
    assert ckpt["counters"]["step"] == 100
    assert [r["step"] for r in rows(crashed / "eval.jsonl")] == [0, 200]
    # another hyperparameter refuses the checkpoint, in one line naming the key
    assert SCRIPT.main(argv + ["--out", str(crashed), "--set", "baseline.rho=0.4"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "another config" in err and "baseline.rho: 0.5 -> 0.4" in err
    assert SCRIPT.main(argv + keep + ["--out", str(crashed)]) == 0   # resume and finish
    assert strip_timing(rows(crashed / "metrics.jsonl")) == strip_timing(metrics)
    assert rows(crashed / "eval.jsonl") == evals
    prov = json.loads((crashed / "provenance.json").read_text())
    assert [r["from_step"] for r in prov["resumes"]] == [100]
    assert (crashed / "ckpt" / "latest.pt").exists()   # (replay chunks too, once one is full)
    assert not (ref / "ckpt" / "latest.pt").exists()
    # a finished run is reused only by its own config; more steps extend it only if it kept
    # its checkpoint
    assert SCRIPT.main(argv + ["--out", str(crashed)]) == 0
    assert SCRIPT.main(COMMON + ["--steps", "400", "--out", str(ref)]) == 2
    assert "finished run of another config" in capsys.readouterr().err
    assert SCRIPT.main(COMMON + ["--steps", "400", "--set", "baseline.rho=0.4", "--out", str(crashed)]) == 2
    assert "finished run of another config" in capsys.readouterr().err
    assert SCRIPT.main(COMMON + ["--steps", "400", "--out", str(crashed)]) == 0
    # it went on from its last checkpoint (step 200): the rows up to there are the 300-step
    # run's, its final evaluation at 300 is gone (not a periodic one), and it ends at 400
    assert [r["step"] for r in rows(crashed / "eval.jsonl")] == [0, 200, 400]
    assert rows(crashed / "eval.jsonl")[:2] == evals[:2]
    longer = rows(crashed / "metrics.jsonl")
    assert strip_timing(longer[:2]) == strip_timing(metrics[:2])
    assert [r["step"] for r in longer] == [100, 200, 300, 400] and longer[-1]["updates"] == 100
    assert json.loads((crashed / "done").read_text())["steps"] == 400
