"""DreamerPro baseline (baselines/dreamerpro/): its distinctive maths on hand-made tensors
(Sinkhorn-Knopp, the random shift, the swapped and temporal prototype terms), the
reconstruction-free check by autograd, the EMA / prototype-freeze schedule and its exact
resume, learning on a fixed real-env dataset, and the script end to end through the real
training loop (kill -9, refused resume with another hyperparameter, resume to `done`)."""
import copy
import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from sd.agent.agent import Agent, to_torch
from sd.agent.config import make_config
from sd.agent.run import KILL_AT_STEP_ENV
from sd.errors import UserError
from sd.runtime import load_sibling
from sd.methods import load_method
from tests.helpers import TINY_RUN, rows

FOLDER = Path(__file__).resolve().parent.parent / "baselines" / "dreamerpro"
dp = load_sibling(FOLDER / "train.py", "dreamerpro")     # as train.py loads it: one module


def load_script():
    import importlib.util
    spec = importlib.util.spec_from_file_location("dreamerpro_train", FOLDER / "train.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def tiny_agent(method="dreamerpro", seed=0, sets=(), **hyper):
    torch.manual_seed(seed)
    cfg = make_config(size="tiny", sets=["agent.batch_size=4", "agent.batch_length=16", *sets])
    cfg.method = method
    spec, factory = dp.build(cfg, dp.Hyper(**hyper))
    return factory(cfg.agent, spec, 1, "cpu", seed), cfg


def random_batch(seed=0, B=4, T=16, size=64):
    rng = np.random.default_rng(seed)
    batch = {"image": rng.integers(0, 256, (B, T, size, size, 3), dtype=np.uint8),
             "action": rng.uniform(-1, 1, (B, T, 1)).astype(np.float32),
             "reward": rng.normal(size=(B, T)).astype(np.float32),
             "is_first": np.zeros((B, T), bool), "is_last": np.zeros((B, T), bool),
             "is_terminal": np.zeros((B, T), bool)}
    batch["is_first"][:, 0] = True
    return batch


# --- Sinkhorn-Knopp ------------------------------------------------------------------------

def test_sinkhorn_gives_doubly_stochastic_assignments():
    g = torch.Generator().manual_seed(0)
    for K, N in [(7, 5), (3, 11), (50, 40)]:
        scores = torch.randn(K, N, generator=g)
        q = dp.sinkhorn(scores, eps=0.5, iters=3)       # the paper's 3 iterations
        assert q.shape == (K, N) and (q >= 0).all()
        torch.testing.assert_close(q.sum(0), torch.ones(N))            # each sample: a distribution
        assert (q.sum(1) - N / K).abs().max() < 0.5 * N / K             # prototypes: near-balanced
        # converged: Q / N has uniform marginals 1/K (rows) and 1/N (columns)
        q = dp.sinkhorn(scores, eps=0.5, iters=500)
        torch.testing.assert_close(q.sum(1), torch.full((K,), N / K), atol=1e-4, rtol=0)
        torch.testing.assert_close(q.sum(0), torch.ones(N), atol=1e-5, rtol=0)
        # and is the classic alternating row/column normalisation of exp(scores / eps)
        ref = torch.exp(scores.double() / 0.5)
        ref = ref / ref.sum()
        for _ in range(3):
            ref = ref / ref.sum(1, keepdim=True) / K
            ref = ref / ref.sum(0, keepdim=True) / N
        torch.testing.assert_close(dp.sinkhorn(scores, 0.5, 3).double(), ref * N, atol=1e-5, rtol=1e-4)
    # a batch in which every sample prefers prototype 0: a softmax puts all mass there, the
    # Sinkhorn assignment spreads it evenly over the prototypes (equipartition)
    K, N = 4, 8
    scores = torch.zeros(K, N)
    scores[0] = 1.0
    scores[1:] = torch.linspace(0, 0.5, N)
    q = dp.sinkhorn(scores, eps=0.0125, iters=200)
    assert torch.softmax(scores / 0.0125, 0)[0].min() > 0.99
    torch.testing.assert_close(q.sum(1), torch.full((K,), N / K), atol=1e-3, rtol=0)
    # uniform scores give uniform assignments
    torch.testing.assert_close(dp.sinkhorn(torch.zeros(K, N), 0.05, 3), torch.full((K, N), 1 / K))


# --- random shift ----------------------------------------------------------------------------

def test_random_shift_is_a_shift():
    g = torch.Generator().manual_seed(1)
    x = torch.rand(3, 2, 3, 10, 12, generator=g)                       # (N, T, C, H, W)
    # integer shifts move every pixel by exactly (dx, dy), edges replicated
    delta = torch.tensor([[2.0, -1.0], [-3.0, 3.0], [0.0, 0.0]])[:, None].expand(3, 2, 2)
    out = dp.translate(x, delta)
    for n, (dx, dy) in enumerate(delta[:, 0].tolist()):
        rows = (torch.arange(10) - int(dy)).clamp(0, 9)
        cols = (torch.arange(12) - int(dx)).clamp(0, 11)
        torch.testing.assert_close(out[n], x[n][..., rows, :][..., cols], atol=1e-5, rtol=0)
    torch.testing.assert_close(dp.translate(x, delta, bilinear=False), out, atol=1e-5, rtol=0)
    # sub-pixel shifts interpolate bilinearly: a linear ramp is shifted exactly (inside)
    yy, xx = torch.meshgrid(torch.arange(10.0), torch.arange(12.0), indexing="ij")
    ramp = (0.3 * xx - 0.7 * yy + 2.0).expand(1, 1, 1, 10, 12)
    d = torch.tensor([[[1.4, -2.25]]])
    shifted = dp.translate(ramp, d)[0, 0, 0]
    expect = 0.3 * (xx - 1.4) - 0.7 * (yy + 2.25) + 2.0
    torch.testing.assert_close(shifted[1:7, 3:], expect[1:7, 3:], atol=1e-4, rtol=0)
    # random_shift: one offset per sequence in [-3, 3]^2, the same for all its frames
    seq = torch.rand(1, 1, 3, 16, 16, generator=g).expand(6, 4, 3, 16, 16)  # 6 copies, 4 equal frames
    a = dp.random_shift(seq, torch.Generator().manual_seed(7), max_delta=3.0)
    b = dp.random_shift(seq, torch.Generator().manual_seed(7), max_delta=3.0)
    torch.testing.assert_close(a, b)                                    # from the generator alone
    assert a.shape == seq.shape
    for t in range(1, 4):
        torch.testing.assert_close(a[:, t], a[:, 0])                    # same across time
    assert len({tuple(a[n, 0].flatten()[:5].tolist()) for n in range(6)}) == 6  # per sequence
    d = dp.sample_shifts(1000, 5, 3.0, torch.Generator().manual_seed(0))
    assert d.abs().max() <= 3.0 and d.abs().max() > 2.9 and (d == d[:, :1]).all()
    di = dp.sample_shifts(1000, 1, 3.0, torch.Generator().manual_seed(0), bilinear=False)
    assert set(di.unique().tolist()) == {-3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0}


# --- the prototype terms ---------------------------------------------------------------------

def test_prototype_terms_are_swapped_and_temporal_cross_entropies():
    g = torch.Generator().manual_seed(2)
    B, T, D, K, tau, eps, warm = 2, 4, 5, 6, 0.1, 0.05, 1
    obs, feat = torch.randn(2 * B, T, D, generator=g), torch.randn(2 * B, T, D, generator=g)
    target = F.normalize(torch.randn(2 * B, T, D, generator=g), dim=-1)
    protos = F.normalize(torch.randn(K, D, generator=g), dim=-1)
    terms, q = dp.prototype_terms(obs, feat, target, protos, temperature=tau, sinkhorn_eps=eps,
                                  sinkhorn_iters=3, warm_up=warm)
    assert terms["swav"].shape == terms["temp"].shape == (2 * B, T - warm)
    assert terms["norm"].shape == (2 * B, T)
    # by hand: one Sinkhorn problem per view over its B * (T - warm) samples
    codes = {}
    for view in (0, 1):
        rows = [(b, t) for b in range(view * B, (view + 1) * B) for t in range(warm, T)]
        scores = torch.stack([protos @ target[b, t] for b, t in rows], 1)  # (K, N)
        for (b, t), col in zip(rows, dp.sinkhorn(scores, eps, 3).t()):
            codes[b, t] = col
    for b in range(2 * B):
        partner = (b + B) % (2 * B)                     # the same sequence, other view
        for t in range(warm, T):
            torch.testing.assert_close(q[b, t - warm], codes[b, t])
            logp_obs = torch.log_softmax(protos @ F.normalize(obs[b, t], dim=0) / tau, 0)
            logp_feat = torch.log_softmax(protos @ F.normalize(feat[b, t], dim=0) / tau, 0)
            torch.testing.assert_close(terms["swav"][b, t - warm], -(codes[partner, t] * logp_obs).sum())
            torch.testing.assert_close(terms["temp"][b, t - warm], -(codes[b, t] * logp_feat).sum())
        norm = (obs[b].norm(dim=-1) - 1) ** 2 + (feat[b].norm(dim=-1) - 1) ** 2
        torch.testing.assert_close(terms["norm"][b], norm)
    # the targets carry no gradient; predictions and prototypes do
    obs.requires_grad_(True), protos.requires_grad_(True), target.requires_grad_(True)
    terms, _ = dp.prototype_terms(obs, feat, target, protos, temperature=tau, sinkhorn_eps=eps,
                                  sinkhorn_iters=3, warm_up=warm)
    terms["swav"].sum().backward()
    assert target.grad is None and obs.grad.abs().sum() > 0 and protos.grad.abs().sum() > 0


# --- reconstruction-free ---------------------------------------------------------------------

def _loss_and_encoder_grads(agent, batch, x):
    """World-model loss and its gradient on the encoder with the encoder input fixed to x
    (from the agent's state before the first call: the loss renormalises the prototypes)."""
    if not hasattr(agent, "_test_state"):
        agent._test_state = {k: v.clone() for k, v in agent.state_dict().items()}
    agent.load_state_dict(agent._test_state)
    agent.train()
    agent.wm.train_view = lambda _x, _g: x
    loss, _, stats = agent.wm.loss(batch, torch.Generator().manual_seed(0))
    grads = torch.autograd.grad(loss, list(agent.wm.encoder.parameters()), allow_unused=True)
    return loss.detach(), [torch.zeros(1) if g is None else g for g in grads], stats


def test_no_image_reconstruction_gradient_reaches_the_encoder():
    agent, _ = tiny_agent()
    assert agent.wm.decoder is None and not list(agent.wm.objective.parameters())
    owners = {name.split(".")[0] for name, _ in agent.wm.named_parameters()}
    assert owners == {"encoder", "rssm", "reward_head", "cont_head", "extra_modules"}
    assert not any(p.requires_grad for p in agent.target.parameters())
    images = random_batch(0)
    other = dict(images, image=random_batch(99)["image"])   # other pixels, same everything else
    batch, batch_other = dp.two_views(to_torch(images, "cpu")), dp.two_views(to_torch(other, "cpu"))
    x = dp.random_shift(agent.wm.objective.encoder_input(batch), torch.Generator().manual_seed(3))
    loss, grads, stats = _loss_and_encoder_grads(agent, batch, x)
    loss2, grads2, _ = _loss_and_encoder_grads(agent, batch_other, x)
    assert {k for k in stats if k.startswith("loss/")} == {
        "loss/reward", "loss/cont", "loss/dyn", "loss/rep", "loss/swav", "loss/temp", "loss/norm", "loss/model"}
    # the pixels reach the loss only through the encoder input: no image target anywhere
    assert torch.equal(loss, loss2) and all(torch.equal(a, b) for a, b in zip(grads, grads2))
    assert sum(g.abs().sum() for g in grads) > 0          # the encoder does learn (swav, temp, ...)
    # the check can fail: the core's Dreamer reconstructs the image, and the same swap of
    # pixels (encoder input fixed) changes its loss and its encoder gradient
    torch.manual_seed(0)
    cfg = make_config(size="tiny", sets=["agent.batch_size=4", "agent.batch_length=16"]).agent
    dreamer = Agent(cfg, load_method("dreamer"), 1, seed=0)
    single, single_other = to_torch(images, "cpu"), to_torch(other, "cpu")
    loss, grads, stats = _loss_and_encoder_grads(dreamer, single, x[:4])
    loss2, grads2, _ = _loss_and_encoder_grads(dreamer, single_other, x[:4])
    assert "loss/image" in stats and not torch.equal(loss, loss2)
    assert max((a - b).abs().max() for a, b in zip(grads, grads2)) > 1e-6
    # a full update never gives the momentum target a gradient
    agent.wm.train_view = agent._train_view
    agent.update(images)
    assert all(p.grad is None for p in agent.target.parameters())


# --- schedules and resume --------------------------------------------------------------------

def test_ema_target_and_prototype_freeze_follow_the_schedule():
    agent, _ = tiny_agent(freeze_prototypes=2, ema_fraction=0.05)
    head, batch = agent.head, random_batch(1)
    online = lambda: [p.detach().clone() for _, p in agent._online_target_pairs()]  # noqa: E731
    target = lambda: [t.detach().clone() for t, _ in agent._online_target_pairs()]  # noqa: E731
    assert all(torch.equal(t, s) for t, s in zip(target(), online()))          # a copy at start
    start = F.normalize(head.prototypes.detach().clone(), dim=-1)
    frozen = []
    for n in range(4):
        before = target()
        metrics = agent.update(batch)
        frozen.append(float(metrics["dreamerpro/prototypes_frozen"]))
        assert int(head.updates) == n + 1
        after, now = target(), online()
        if n == 0:                                     # the first update copies the online nets
            assert all(torch.equal(t, s) for t, s in zip(after, now))
        else:                                          # then target <- 0.95 target + 0.05 online
            for t, t0, s in zip(after, before, now):
                torch.testing.assert_close(t, 0.95 * t0 + 0.05 * s)
            assert any(not torch.equal(t, s) for t, s in zip(after, now))
        if n < 2:                                      # frozen: zero gradient, no Adam step
            assert torch.equal(head.prototypes.grad, torch.zeros_like(head.prototypes))
            torch.testing.assert_close(head.prototypes.detach(), start, atol=1e-6, rtol=0)
        else:
            assert head.prototypes.grad.abs().sum() > 0
    assert frozen == [1.0, 1.0, 0.0, 0.0]
    assert (head.prototypes.detach() - start).abs().max() > 1e-5               # moved once free
    torch.testing.assert_close(head.prototypes.norm(dim=-1), torch.ones(len(start)), atol=1e-2, rtol=0)
    assert "wm.extra_modules.0.updates" in agent.state_dict()


def test_agent_state_resumes_exactly():
    # the update counter, momentum target, prototypes, optimiser and generators all come
    # back from full_state: the next update of a restored agent equals the original's
    a, _ = tiny_agent(freeze_prototypes=3)
    for seed in range(3):
        a.update(random_batch(seed))
    b, _ = tiny_agent(seed=5, freeze_prototypes=3)
    b.load_full_state(copy.deepcopy(a.full_state()))   # as from a file: no shared tensors
    assert int(b.head.updates) == 3
    batch = random_batch(10)
    ma, mb = a.update(batch), b.update(batch)
    assert {k: float(v) for k, v in ma.items()} == {k: float(v) for k, v in mb.items()}
    assert float(ma["dreamerpro/prototypes_frozen"]) == 0.0
    for (ka, va), (kb, vb) in zip(a.state_dict().items(), b.state_dict().items()):
        assert ka == kb and torch.equal(va, vb), ka


def test_methods_scales_and_bad_values():
    agent, cfg = tiny_agent("dreamerpro")
    assert agent.spec.env == "distracted" and agent.spec.rgb_target == "none"
    assert {k: cfg.agent.loss_scales[k] for k in dp.TERMS} == {"swav": 1.0, "temp": 1.0, "norm": 1.0}
    star, cfg = tiny_agent("dreamerpro-star")
    assert star.spec.env == "clean" and cfg.agent.loss_scales["norm"] == 0.0   # norm_off
    assert cfg.agent.loss_scales["reward"] == 1.0 and cfg.agent.loss_scales["dyn"] == 0.5  # the core's
    for hyper, match in [({"temperature": 0.0}, "temperature=0.0; valid: > 0"),
                         ({"warm_up": 16}, "warm_up=16; valid: in [0, agent.batch_length - 1 = 15]"),
                         ({"ema_fraction": 1.5}, "ema_fraction=1.5; valid: in (0, 1]")]:
        with pytest.raises(UserError, match=match.replace("(", r"\(").replace(")", r"\)")
                           .replace("[", r"\[").replace("]", r"\]")):
            tiny_agent(**hyper)
    with pytest.raises(UserError, match="unknown method of baseline dreamerpro 'dreamer'"):
        tiny_agent("dreamer")


# --- learning ----------------------------------------------------------------------------------

def real_env_replay(episodes=2, length=60):
    """A small fixed replay of random actions on the distracted cartpole (the real env)."""
    import sd.envs
    from sd.agent.replay import Replay

    env = sd.envs.make("dmc/cartpole-swingup", distracted=True, seed=0, render_quality="fast",
                       with_mask=False)
    rng, replay = np.random.default_rng(0), Replay(capacity=10_000, chunk=64, seed=0)
    try:
        for ep in range(episodes):
            obs = env.reset(seed=ep)
            obs = obs[0] if isinstance(obs, tuple) else obs
            for t in range(length):
                action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
                nxt, reward = env.step(action)[:2]
                replay.add({"image": obs["image"], "action": action, "reward": np.float32(reward),
                            "is_first": t == 0, "is_last": t == length - 1, "is_terminal": False})
                obs = nxt
    finally:
        env.close()
    return replay


def test_tiny_model_lowers_its_objective():
    torch.set_num_threads(1)
    replay = real_env_replay()
    agent, _ = tiny_agent(sets=["agent.model_lr=1e-3", "agent.imag_horizon=3"], freeze_prototypes=20)
    history = [agent.update(replay.sample(4, 16)) for _ in range(80)]
    objective = [float(m["loss/swav"]) + float(m["loss/temp"]) for m in history]
    first, last = np.mean(objective[:10]), np.mean(objective[-10:])
    # measured: 17.8 -> 15.3 (swav 6.9, temp 8.4 at the end); log K = 7.82 per term is a uniform prediction's cross entropy
    assert last < first - 1.5, (first, last)
    assert np.mean([float(m["loss/swav"]) for m in history[-10:]]) < math.log(2500) - 0.3
    assert all(math.isfinite(float(m["loss/model"])) for m in history)


# --- the script through the real loop ---------------------------------------------------------

COMMON = ["--task", "dmc/cartpole-swingup", "--seed", "0", "--steps", "300", *TINY_RUN]


@pytest.mark.slow
def test_script_end_to_end_kill_resume_and_refusals(tmp_path, capsys, long_timeout):
    out = tmp_path / "run"
    argv = [*COMMON, "--out", str(out)]
    env = {**os.environ, "OMP_NUM_THREADS": "1", KILL_AT_STEP_ENV: "200", "MUJOCO_GL": "egl"}
    proc = subprocess.run([sys.executable, str(FOLDER / "train.py"), *argv], env=env,
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, timeout=long_timeout)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()[-2000:]
    assert (out / "ckpt" / "latest.pt").exists() and not (out / "done").exists()
    script = load_script()
    # another hyperparameter value on a folder with a checkpoint: refused, one line
    assert script.run([*argv, "--set", "baseline.temperature=0.2"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "another config" in err and "baseline.temperature" in err
    # an unknown hyperparameter: exit 2, one line naming the valid ones
    assert script.run([*argv, "--set", "baseline.nope=1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "unknown dreamerpro hyperparameter 'nope'" in err
    assert "prototypes" in err and "sinkhorn_eps" in err
    assert script.run(argv) == 0                      # resume from step 100 and finish
    assert (out / "done").exists()
    evals = rows(out / "eval.jsonl")
    assert [r["step"] for r in evals] == [0, 200, 300]
    assert all(math.isfinite(r["return_mean"]) and len(r["returns"]) == 1 for r in evals)
    last = rows(out / "metrics.jsonl")[-1]
    assert {"loss/swav", "loss/temp", "loss/norm", "loss/reward", "loss/cont", "loss/dyn",
            "loss/rep", "dreamerpro/prototypes_frozen"} <= set(last)
    assert "loss/image" not in last and last["updates"] == 25
    prov = json.loads((out / "provenance.json").read_text())
    assert [r["from_step"] for r in prov["resumes"]] == [100]
    import yaml
    config = yaml.safe_load((out / "config.yaml").read_text())
    assert config["method_spec"]["rgb_target"] == "none" and config["method_spec"]["env"] == "distracted"
    assert config["baseline"] == {**vars(dp.Hyper())}
    assert config["agent"]["loss_scales"]["swav"] == 1.0
