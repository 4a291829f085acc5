"""The RePo baseline (baselines/repo/): its distinctive maths on hand-made tensors (the
dual-ascent multiplier, the balanced KL, the detached multiplier in the model loss), the
autograd check that no image gradient reaches the encoder, the suite presets, a tiny model
lowering its objective on a fixed dataset, and the script end to end through the real
loop (run folder, one-line errors, kill -9 resume, refusal of another config)."""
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

from sd.agent.baseline import main as baseline_main
from sd.agent.baseline import resolve_hyper
from sd.agent.config import make_config
from sd.agent.maths import categorical_kl, unimix_logits
from sd.agent.run import KILL_AT_STEP_ENV
from sd.errors import UserError
from sd.runtime import load_sibling
from tests.helpers import TINY_RUN, rows, square_dataset

FOLDER = Path(__file__).resolve().parent.parent / "baselines" / "repo"


# the name train.py loads it under, so both share one module object
repo = load_sibling(FOLDER / "train.py", "repo", "baselines_repo_method")


def logits(*shape, scale=1.0, seed=0):
    g = torch.Generator().manual_seed(seed)
    return unimix_logits(scale * torch.randn(*shape, generator=g), 0.01)   # normalised


def tiny_agent(task="dmc/cartpole-swingup", method="repo", sets=(), action_dim=1, seed=0):
    cfg = make_config(size="tiny", sets=["agent.batch_size=4", "agent.batch_length=16", *sets],
                      task=task, method=method)
    hyper = resolve_hyper("repo", repo.Hyper, cfg.baseline)
    spec, factory = repo.build(cfg, hyper)
    return factory(cfg.agent, spec, action_dim, "cpu", seed), cfg


# ----------------------------------------------------------------------------------------
# The multiplier: dual gradient ascent, log space
# ----------------------------------------------------------------------------------------

def test_multiplier_rises_above_target_and_falls_not_below_zero_under_it():
    log_beta = torch.nn.Parameter(torch.tensor(math.log(1e-5)))
    opt = torch.optim.Adam([log_beta], lr=1e-4)          # the paper's dual learning rate
    target = 3.0
    betas = [1e-5]
    for _ in range(50):                                  # KL above the target: beta rises
        betas.append(float(repo.dual_step(log_beta, opt, 4.5, target)["repo/beta"]))
    assert all(b > a for a, b in zip(betas, betas[1:])), betas[:5]
    # Adam's first steps are lr-sized in log space: beta grows by ~exp(1e-4) per step
    assert betas[-1] == pytest.approx(1e-5 * math.exp(50 * 1e-4), rel=1e-3)
    peak = betas[-1]
    falling = []
    for _ in range(200):                                 # KL below the target: beta falls
        falling.append(float(repo.dual_step(log_beta, opt, 1.0, target)["repo/beta"]))
    turn = next(i for i, b in enumerate(falling) if b < peak)    # Adam's momentum turns first
    assert turn < 20 and all(b < a for a, b in zip(falling[turn:], falling[turn + 1:]))
    assert falling[-1] < 1e-5

    # pushed down hard (lr 1: a factor e per step), it approaches 0 but never crosses it
    fast = torch.optim.Adam([log_beta], lr=1.0)
    for _ in range(60):
        beta = float(repo.dual_step(log_beta, fast, 0.0, target)["repo/beta"])
        assert beta > 0.0 and math.isfinite(beta)
    assert beta < 1e-25
    # and it climbs back once the KL exceeds the target again
    for _ in range(20):
        up = float(repo.dual_step(log_beta, fast, 10.0, target)["repo/beta"])
    assert up > beta


def test_dual_hook_steps_on_the_batch_kl_and_the_model_never_moves_the_multiplier():
    agent, _ = tiny_agent()
    assert not any(p is agent.log_beta for p in agent.wm.parameters())
    assert not any(p is agent.log_beta for g in agent.model_opt.param_groups for p in g["params"])
    assert "log_beta" in agent.state_dict() and "repo_beta" in agent.extra_optimizers
    S, C = agent.cfg.stoch, agent.cfg.classes
    # identical posterior and prior: KL = 0 < 3 -> beta falls; very different: KL > 3 -> rises
    same = logits(2, 3, S, C)
    start = float(agent.beta)
    metrics = agent.dual_hook({"post": same, "prior": same.clone()})
    assert float(metrics["repo/beta"]) < start
    post, prior = logits(2, 3, S, C, scale=8.0, seed=1), logits(2, 3, S, C, scale=8.0, seed=2)
    assert categorical_kl(post, prior).mean() > agent.hyper.target_kl
    low = float(agent.beta)
    for _ in range(5):
        agent.dual_hook({"post": post, "prior": prior})
    assert float(agent.beta) > low


def test_balanced_kl_value_is_the_kl_and_alpha_splits_its_gradient():
    alpha = repo.kl_balance(5)
    assert alpha == pytest.approx(5 / 6)
    raw_post, raw_prior = torch.randn(2, 3, 4, 5), torch.randn(2, 3, 4, 5)

    def grads(fn):
        p, q = raw_post.clone().requires_grad_(), raw_prior.clone().requires_grad_()
        value = fn(unimix_logits(p, 0.01), unimix_logits(q, 0.01))
        value.sum().backward()
        return value.detach(), p.grad, q.grad

    value, g_post, g_prior = grads(lambda p, q: repo.balanced_kl(p, q, alpha))
    plain, g_post_kl, g_prior_kl = grads(categorical_kl)
    assert value.shape == (2, 3)
    torch.testing.assert_close(value, plain)                       # same value as KL(q || p)
    torch.testing.assert_close(g_prior, alpha * g_prior_kl)        # prior side: alpha
    torch.testing.assert_close(g_post, (1 - alpha) * g_post_kl)    # posterior side: 1 - alpha


def test_constraint_term_is_the_detached_multiplier_times_the_violation():
    agent, _ = tiny_agent(sets=["baseline.init_beta=0.25", "baseline.target_kl=1.5"])
    S, C = agent.cfg.stoch, agent.cfg.classes
    post = logits(2, 3, S, C, seed=3).requires_grad_()
    prior = logits(2, 3, S, C, seed=4).requires_grad_()
    terms, metrics = agent.constraint_term({"post": post, "prior": prior})
    kl = categorical_kl(post, prior)
    torch.testing.assert_close(terms["repo_kl"], 0.25 * (kl - 1.5))
    terms["repo_kl"].sum().backward()
    assert agent.log_beta.grad is None                   # the model side never moves beta
    assert post.grad.abs().sum() > 0 and prior.grad.abs().sum() > 0
    assert float(metrics["repo/kl_violation"]) == pytest.approx(float(kl.detach().mean()) - 1.5, abs=1e-5)


# ----------------------------------------------------------------------------------------
# Reconstruction-free: autograd check
# ----------------------------------------------------------------------------------------

def random_batch(B=2, T=5, A=1, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {"image": torch.randint(0, 256, (B, T, 64, 64, 3), generator=g, dtype=torch.uint8),
            "action": torch.rand(B, T, A, generator=g) * 2 - 1,
            "reward": torch.rand(B, T, generator=g),
            "is_first": torch.zeros(B, T, dtype=torch.bool).index_fill_(1, torch.tensor([0]), True),
            "is_terminal": torch.zeros(B, T, dtype=torch.bool)}


def test_no_image_reconstruction_gradient_reaches_the_encoder():
    agent, cfg = tiny_agent()
    wm = agent.wm
    assert wm.decoder is None and agent.probe is not None          # no core decoder at all
    assert cfg.agent.loss_scales["dyn"] == 0 and cfg.agent.loss_scales["rep"] == 0
    loss, ctx, metrics = wm.loss(random_batch(), agent.train_gen)
    probe = metrics["loss/repo_probe"]
    assert probe > 0 and ctx["rgb"].shape == (2, 5, 3, 64, 64)     # the qualitative dump's image
    terms = {}
    for fn in wm.extra_terms:
        terms.update(fn(ctx)[0])
    upstream = [*wm.encoder.parameters(), *wm.rssm.parameters()]
    grads = torch.autograd.grad(terms["repo_probe"].mean(), upstream + list(agent.probe.parameters()),
                                allow_unused=True, retain_graph=True)
    assert all(g is None for g in grads[:len(upstream)])           # nothing upstream of feat
    assert any(g is not None and g.abs().sum() > 0 for g in grads[len(upstream):])
    # the whole model loss does train the encoder (through reward and the KL constraint)
    enc = torch.autograd.grad(loss, list(wm.encoder.parameters()), allow_unused=True)
    assert any(g is not None and g.abs().sum() > 0 for g in enc)


def test_without_the_probe_decoder_there_is_no_image_term():
    agent, cfg = tiny_agent(sets=["baseline.decoder=false"])
    assert agent.probe is None and "repo_probe" not in cfg.agent.loss_scales
    _, ctx, metrics = agent.wm.loss(random_batch(), agent.train_gen)
    assert ctx["rgb"] is None and "loss/repo_probe" not in metrics and "loss/repo_kl" in metrics


# ----------------------------------------------------------------------------------------
# Presets and bad input
# ----------------------------------------------------------------------------------------

def test_presets_follow_the_task_suite_and_are_recorded():
    cfg = make_config(size="tiny", task="metaworld/drawer-close", method="repo-star")
    spec, _ = repo.build(cfg, resolve_hyper("repo", repo.Hyper, cfg.baseline))
    assert cfg.baseline["preset"] == "maniskill" and spec.env == "clean" and spec.rgb_target == "none"
    assert {k: cfg.baseline[k] for k in repo.PRESETS["maniskill"]} == repo.PRESETS["maniskill"]
    cfg = make_config(size="tiny", task="dmc/walker-run", method="repo",
                      sets=["baseline.beta_lr=1e-3", "baseline.prior_train_steps=4"])
    spec, _ = repo.build(cfg, resolve_hyper("repo", repo.Hyper, cfg.baseline))
    assert spec.env == "distracted"
    assert cfg.baseline == {"preset": "dmc", "target_kl": 3.0, "init_beta": 1e-5, "beta_lr": 1e-3,
                            "prior_train_steps": 4, "beta_eps": 1e-8, "decoder": True}
    cfg = make_config(size="tiny", task="dmc/walker-run", method="repo", sets=["baseline.preset=maniskill"])
    repo.build(cfg, resolve_hyper("repo", repo.Hyper, cfg.baseline))
    assert cfg.baseline["preset"] == "maniskill"


@pytest.mark.parametrize("sets, match", [
    (["baseline.preset=atari"], "unknown repo preset 'atari'"),
    (["baseline.target_kl=lots"], "target_kl='lots' is not a valid float"),
    (["baseline.init_beta=0"], "init_beta=0.0 must be > 0"),
    (["baseline.prior_train_steps=2.5"], "prior_train_steps=2.5 is not a valid int"),
    (["baseline.nope=1"], "unknown repo hyperparameter 'nope'"),
])
def test_bad_hyperparameters_are_one_line_errors(sets, match):
    cfg = make_config(size="tiny", task="dmc/cheetah-run", method="repo", sets=sets)
    with pytest.raises(UserError) as err:
        repo.build(cfg, resolve_hyper("repo", repo.Hyper, cfg.baseline))
    assert match in str(err.value) and "\n" not in str(err.value)


def test_method_names_are_repo_and_repo_star():
    cfg = make_config(size="tiny", task="dmc/cheetah-run", method="dreamer")
    with pytest.raises(UserError, match="repo-star"):
        repo.build(cfg, repo.Hyper())


# ----------------------------------------------------------------------------------------
# It learns: a tiny model on a fixed dataset lowers its own objective
# ----------------------------------------------------------------------------------------

def test_tiny_model_lowers_its_objective_on_a_fixed_dataset():
    torch.manual_seed(0)
    torch.set_num_threads(1)  # a shared 2-core machine: one thread avoids OpenMP contention
    agent, _ = tiny_agent(action_dim=2, sets=["agent.model_lr=6e-4"])
    replay = square_dataset(np.random.default_rng(0))
    history = [agent.update(replay.sample(4, 16)) for _ in range(80)]   # ~20 s of CPU

    def mean(key, part):
        return float(np.mean([float(m[key]) for m in part]))

    keys = ("loss/reward", "loss/repo_probe", "loss/model")
    first = {k: mean(k, history[:10]) for k in keys}
    last = {k: mean(k, history[-20:]) for k in keys}
    # The objective RePo's model minimises is reward + continue + beta * (KL - epsilon)
    # (+ the probe decoder's own term); beta ~1e-5 here, so the reward term carries it.
    # Measured: reward 5.46 -> 3.07 (5.54 = log 255 is the zero-initialised head's
    # uniform prediction), probe 3140 -> 168, model 3140 -> 170.
    assert last["loss/reward"] < 0.75 * first["loss/reward"], (first, last)
    assert last["loss/repo_probe"] < 0.2 * first["loss/repo_probe"], (first, last)
    assert last["loss/model"] < 0.2 * first["loss/model"], (first, last)
    betas = [float(m["repo/beta"]) for m in history]
    assert all(b > 0 for b in betas) and betas[-1] != betas[0]
    assert all(np.isfinite(float(m["loss/actor"])) for m in history)


# ----------------------------------------------------------------------------------------
# The script end to end: run folder, errors, kill -9 resume, another config refused
# ----------------------------------------------------------------------------------------

TRAIN = FOLDER / "train.py"
TINY = ["--task", "dmc/cartpole-swingup", "--seed", "0", "--steps", "300", *TINY_RUN]


def run_main(out, *extra):
    return baseline_main("repo", repo.Hyper, repo.build, [*TINY, "--out", str(out), *extra])


@pytest.mark.slow
def test_script_runs_resumes_after_kill9_and_refuses_another_config(tmp_path, capsys, long_timeout):
    assert run_main(tmp_path / "bad", "--set", "baseline.nope=1") == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "unknown repo hyperparameter 'nope'" in err

    # the real script, killed (SIGKILL) when its checkpoint at env step 200 would be written
    crashed = tmp_path / "crashed"
    env = {**os.environ, "OMP_NUM_THREADS": "1", KILL_AT_STEP_ENV: "200"}
    proc = subprocess.run([sys.executable, str(TRAIN), *TINY, "--out", str(crashed)],
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, timeout=long_timeout)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()[-2000:]
    assert (crashed / "ckpt" / "latest.pt").exists() and not (crashed / "done").exists()
    ckpt = torch.load(crashed / "ckpt" / "latest.pt", map_location="cpu", weights_only=True)
    assert set(ckpt["agent"]["extra_opts"]) == {"repo_beta"} and "log_beta" in ckpt["agent"]["modules"]

    # another hyperparameter value: the checkpoint is refused with one line naming it
    assert run_main(crashed, "--set", "baseline.target_kl=2.0") == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "another config" in err and "baseline.target_kl" in err

    # the same config resumes and finishes like an uninterrupted run
    assert run_main(crashed) == 0
    ref = tmp_path / "ref"
    assert run_main(ref) == 0
    capsys.readouterr()
    for name in ("eval.jsonl", "metrics.jsonl"):
        got, want = rows(crashed / name), rows(ref / name)
        keys = [k for k in want[0] if k not in ("fps", "ups", "time") and not k.startswith("time/")]
        assert [{k: r.get(k) for k in keys} for r in got] == [{k: r.get(k) for k in keys} for r in want]
    evals = rows(ref / "eval.jsonl")
    assert [r["step"] for r in evals] == [0, 200, 300] and all(math.isfinite(r["return_mean"]) for r in evals)
    last = rows(ref / "metrics.jsonl")[-1]
    assert {"loss/repo_kl", "loss/repo_probe", "repo/beta", "repo/kl"} <= set(last)
    assert 0 < last["repo/beta"] != 1e-5
    config = (ref / "config.yaml").read_text()
    assert "preset: dmc" in config and "target_kl: 3.0" in config
    assert json.loads((ref / "done").read_text())["evals"] == 3
    assert list((ref / "qual").glob("*.png"))
