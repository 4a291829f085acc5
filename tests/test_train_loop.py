"""`sd train` end to end on the real environments (tiny model, fast render, short
episodes): the run-folder contract, user errors, kill -9 + resume giving the same logs as
an uninterrupted run (which also shows determinism, here with a random mask corruption),
a stop on SIGTERM at an episode end that resumes the same way, and refusing foreign,
corrupt or pickled checkpoints."""
import json
import os
import signal
import subprocess
import sys

import numpy as np
import pytest
import torch
import yaml

from sd.agent.checkpoint import CKPT_VERSION
from sd.agent.run import KILL_AT_STEP_ENV, TERM_AT_STEP_ENV
from sd.agent.train import StopRequest
from sd.cli import main
from tests.helpers import rows

TIMING = {"fps", "ups", "time"}
COMMON = ["--size", "tiny", "--render-quality", "fast", "--threads", "1", "--no-progress",
          "--eval-episodes", "1", "--log-every", "100", "--prefill", "100", "--train-ratio", "32",
          "--set", "episode_limit=50", "--set", "agent.batch_size=4", "--set", "agent.batch_length=16"]


def train_args(out, steps=400, method="dreamer", task="dmc/cartpole-swingup", extra=()):
    return ["train", "--task", task, "--method", method, "--seed", "1", "--steps", str(steps),
            "--out", str(out), *COMMON, *extra]


def strip_timing(items):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in items]


@pytest.mark.parametrize("override,match", [
    ({"--task": "dmc/nope"}, "unknown task 'dmc/nope'; valid: dmc/cartpole-swingup"),
    ({"--method": "dreamerx"}, "unknown method 'dreamerx'; valid:"),
    ({"--size": "huge"}, "unknown size 'huge'; valid: cpu, m, s, tiny, xs"),
    ({"--set": "agent.bogus=1"}, "unknown config key 'agent.bogus'; valid:"),
    ({"--set": "baseline.utd=0.5"}, "baseline.utd: a baseline's hyperparameter, but method 'dreamer' is a core method"),
    ({"--train-ratio": "-1"}, "train_ratio must be positive, got -1.0"),
])
def test_user_errors_are_one_line(tmp_path, capsys, override, match):
    opts = {"--task": "dmc/cartpole-swingup", "--method": "dreamer", "--steps": "10",
            "--out": str(tmp_path / "r"), **override}
    assert main(["train", *[x for item in opts.items() for x in item]]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and match in err


@pytest.mark.slow
def test_run_folder_contract_and_noop_rerun(tmp_path, capsys):
    out = tmp_path / "run"
    (out / "qual").mkdir(parents=True)       # a picture of an earlier run in the folder
    (out / "qual" / "step00000100.png").write_bytes(b"old")
    assert main(train_args(out, steps=300, method="dreamer-star",
                           extra=["--eval-every", "200", "--ckpt-every", "100"])) == 0
    for name in ("config.yaml", "provenance.json", "metrics.jsonl", "eval.jsonl", "metrics.csv",
                 "eval.csv", "done", "ckpt/final.pt"):
        assert (out / name).exists(), name
    assert list((out / "tb").glob("events.out.tfevents.*"))
    assert not (out / "ckpt" / "replay").exists()             # removed once done
    config = yaml.safe_load((out / "config.yaml").read_text())
    assert config["agent"]["deter"] == 64 and config["method_spec"]["env"] == "clean"
    assert config["env"]["distracted"] is False and config["derived"]["action_dim"] == 1
    prov = json.loads((out / "provenance.json").read_text())
    assert {"git_commit", "packages", "device", "torch_threads", "hostname", "start_time", "cpu"} <= set(prov)
    # which CPU and which kernels: runs of a study may move between machines
    assert set(prov["cpu"]) == {"model", "vendor", "family", "model_number", "vector_flags", "fast_bf16"}
    assert {"torch", "cpu_capability", "blas", "onednn"} <= set(prov["numerics"])
    metrics = rows(out / "metrics.jsonl")
    assert [r["step"] for r in metrics] == [100, 200, 300]
    assert {"loss/image", "loss/reward", "loss/dyn", "loss/rep", "fps", "ups", "updates"} <= set(metrics[-1])
    # 100-step episodes, a row every 100 steps: each row has the one episode that ended in it
    assert [(r.get("train/episodes"), "train/return" in r) for r in metrics] == [(1, True)] * 3
    evals = rows(out / "eval.jsonl")
    assert [r["step"] for r in evals] == [0, 200, 300]
    assert all(len(r["returns"]) == 1 and r["iou_mean"] is None for r in evals)
    done = json.loads((out / "done").read_text())
    assert done["steps"] == 300 and done["evals"] == 3
    # a qualitative dump per eval once replay holds frames (none at step 0); the older
    # run's picture is gone
    assert sorted(p.name for p in (out / "qual").glob("*.png")) == ["step00000200.png", "step00000300.png"]
    before = (out / "metrics.jsonl").read_bytes()
    same = train_args(out, steps=300, method="dreamer-star", extra=["--eval-every", "200"])
    assert main(same) == 0                                      # done: a no-op
    assert (out / "metrics.jsonl").read_bytes() == before
    # a finished run is never passed off as a run of another budget
    assert main(train_args(out, steps=600, method="dreamer-star", extra=["--eval-every", "200"])) == 2
    err = capsys.readouterr().err
    assert "finished run of another config" in err and "steps: 300 -> 600" in err
    assert (out / "metrics.jsonl").read_bytes() == before
    # ... while a shorter budget reuses it: its evaluations up to there are that budget's
    assert main(train_args(out, steps=200, method="dreamer-star", extra=["--eval-every", "200"])) == 0
    assert (out / "metrics.jsonl").read_bytes() == before and json.loads((out / "done").read_text())["steps"] == 300


def _run_until_killed(argv, out, kill_at, timeout):
    """Run `sd train` in a subprocess that kills itself (SIGKILL, like kill -9) when its
    checkpoint due at env step `kill_at` would be written: a known point, no polling race."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", KILL_AT_STEP_ENV: str(kill_at)}
    proc = subprocess.run([sys.executable, "-m", "sd.cli", *argv], stdout=subprocess.DEVNULL,
                          stderr=subprocess.PIPE, env=env, timeout=timeout)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()[-2000:]
    assert (out / "ckpt" / "latest.pt").exists() and not (out / "done").exists()


@pytest.mark.slow
def test_kill9_resume_matches_uninterrupted_run(tmp_path, capsys, long_timeout):
    # A random corruption: the mask source's generator must be checkpointed, or the resumed
    # run draws other masks (and other losses) than the uninterrupted one. Also exercises
    # obs_hook, mask_fm, the mask head and IoU.
    method = "sd-approx@corrupt-drop0.3+erode1"
    extra = ["--eval-every", "200", "--ckpt-every", "100"]
    ref, crashed = tmp_path / "ref", tmp_path / "crashed"
    steps = 500
    assert main(train_args(ref, steps, method, extra=extra)) == 0
    # episodes are 100 env steps; checkpoints at 100, 200, 300; killed at 400, after the
    # metrics and eval rows of step 400 were written: the resume must drop them
    _run_until_killed(train_args(crashed, steps, method, extra=extra), crashed, 400, long_timeout)
    ckpt = torch.load(crashed / "ckpt" / "latest.pt", map_location="cpu", weights_only=True)
    assert ckpt["counters"]["step"] == 300 and ckpt["obs_hook"]["spec"] == "corrupt-drop0.3+erode1"
    assert [r["step"] for r in rows(crashed / "eval.jsonl")] == [0, 200, 400]
    assert [r["step"] for r in rows(crashed / "metrics.jsonl")] == [100, 200, 300, 400]

    # a different config refuses the checkpoint and names the differing key
    assert main(train_args(crashed, steps, method, extra=extra + ["--set", "agent.units=32"])) == 2
    err = capsys.readouterr().err
    assert "another config" in err and "agent.units" in err
    # a corrupt checkpoint is a user error too (on a copy, so the real one stays intact)
    broken = tmp_path / "broken"
    (broken / "ckpt").mkdir(parents=True)
    data = (crashed / "ckpt" / "latest.pt").read_bytes()
    (broken / "ckpt" / "latest.pt").write_bytes(data[: len(data) // 2])
    assert main(train_args(broken, steps, method, extra=extra)) == 2
    err = capsys.readouterr().err.strip()
    assert "corrupt checkpoint" in err and len(err.splitlines()) == 1

    assert main(train_args(crashed, steps, method, extra=extra)) == 0   # resume and finish
    assert "from its checkpoint at env step 300" in capsys.readouterr().err   # the log says where
    ref_metrics, got_metrics = rows(ref / "metrics.jsonl"), rows(crashed / "metrics.jsonl")
    assert [r["step"] for r in got_metrics] == [r["step"] for r in ref_metrics]
    assert strip_timing(got_metrics) == strip_timing(ref_metrics)
    ref_eval, got_eval = rows(ref / "eval.jsonl"), rows(crashed / "eval.jsonl")
    assert got_eval == ref_eval
    assert all(r["iou_mean"] is not None and len(r["ious"]) == 1 for r in got_eval)
    # the corruption really is random: the mask model's IoU with GT varies between rows
    assert len({r["mask/iou_fm"] for r in got_metrics if "mask/iou_fm" in r}) >= 2
    assert all(r["iou_mean"] < 1 for r in got_eval)
    prov = json.loads((crashed / "provenance.json").read_text())
    assert len(prov["resumes"]) == 1 and prov["resumes"][0]["from_step"] == 300
    # the finished run's model file is plain data too
    final = torch.load(crashed / "ckpt" / "final.pt", map_location="cpu", weights_only=True)
    assert final["version"] == CKPT_VERSION and final["modules"]


def test_stop_request_records_the_signal_and_a_second_ctrl_c_stops_at_once():
    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    with StopRequest() as stop:
        assert stop.signum is None
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.signum == signal.SIGTERM           # recorded, the process lives on
        os.kill(os.getpid(), signal.SIGTERM)           # SLURM may repeat it: still a stop request
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)        # Ctrl-C after a stop request: now
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before


@pytest.mark.slow
def test_sigterm_stops_at_the_episode_end_with_a_checkpoint_and_resumes_exactly(tmp_path, long_timeout):
    # Episodes are 100 env steps and no regular checkpoint falls in the run (--ckpt-every
    # 1000): the one at 200 exists only because SIGTERM came mid-episode, at step 150.
    extra = ["--eval-every", "200", "--ckpt-every", "1000"]
    ref, stopped = tmp_path / "ref", tmp_path / "stopped"
    assert main(train_args(ref, 300, extra=extra)) == 0
    env = {**os.environ, "OMP_NUM_THREADS": "1", TERM_AT_STEP_ENV: "150"}
    proc = subprocess.run([sys.executable, "-m", "sd.cli", *train_args(stopped, 300, extra=extra)],
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, timeout=long_timeout)
    err = proc.stderr.decode()
    assert proc.returncode == 128 + signal.SIGTERM, err[-2000:]
    assert "Traceback" not in err
    assert "sd: stopped by SIGTERM at env step 200 (checkpoint written; rerun the same command" in err
    ckpt = torch.load(stopped / "ckpt" / "latest.pt", map_location="cpu", weights_only=True)
    assert ckpt["counters"]["step"] == 200 and not (stopped / "done").exists()
    assert main(train_args(stopped, 300, extra=extra)) == 0                 # resume and finish
    assert strip_timing(rows(stopped / "metrics.jsonl")) == strip_timing(rows(ref / "metrics.jsonl"))
    assert rows(stopped / "eval.jsonl") == rows(ref / "eval.jsonl")


class _RunsCode:
    """Unpickling this would create `marker`: what a planted checkpoint could do."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_checkpoint_with_a_pickled_object_is_refused(tmp_path, capsys):
    out, marker = tmp_path / "run", tmp_path / "code-ran"
    (out / "ckpt").mkdir(parents=True)
    planted = {"version": CKPT_VERSION, "config": {}, "counters": {}, "payload": _RunsCode(marker)}
    torch.save(planted, out / "ckpt" / "latest.pt")
    assert main(train_args(out, 200)) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert "refusing checkpoint" in err and "pickled Python object (io.open)" in err
    assert str(out / "ckpt") in err
    assert not marker.exists()
    # numpy arrays (what v1 checkpoints held) are pickled objects too: refused, not run
    torch.save({"version": CKPT_VERSION, "x": np.zeros(3)}, out / "ckpt" / "latest.pt")
    assert main(train_args(out, 200)) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "refusing checkpoint" in err


def test_a_refitted_mask_model_makes_its_runs_another_config(tmp_path):
    """A run records the digest of its mask model's model.json; after a refit (a new
    model.json in the same folder) its finished folder is refused in one line, not reused."""
    from sd.agent.config import make_config, to_dict
    from sd.agent.train import record_mask_model, train
    from sd.errors import UserError
    from sd.masks.base import write_model_json

    model, out = tmp_path / "model", tmp_path / "run"
    fit = {"spec": "segformer-2", "name": "segformer-2", "label": "SF-2", "kind": "segformer"}
    write_model_json(model, {**fit, "created": "2026-12-17T01:00:00"})
    cfg = make_config(size="tiny", task="dmc/cartpole-swingup", method="sd-approx@segformer-2",
                      steps=100, out=str(out), mask_model=str(model))
    finished = make_config(size="tiny", task="dmc/cartpole-swingup", method="sd-approx@segformer-2",
                           steps=100, out=str(out), mask_model=str(model))
    record_mask_model(finished)
    assert finished.mask_model_digest and len(finished.mask_model_digest) == 16
    out.mkdir()
    (out / "config.yaml").write_text(yaml.safe_dump(to_dict(finished)))
    (out / "done").write_text(json.dumps({"steps": 100}))
    assert train(cfg) == {"steps": 100}                    # the same fit: the run is reused
    write_model_json(model, {**fit, "created": "2026-12-17T02:00:00"})     # a refit
    with pytest.raises(UserError, match="finished run of another config .mask_model_digest: ") as exc:
        train(make_config(size="tiny", task="dmc/cartpole-swingup", method="sd-approx@segformer-2",
                          steps=100, out=str(out), mask_model=str(model)))
    assert len(str(exc.value).splitlines()) == 1
    assert (out / "done").exists()


def test_global_rng_state_round_trips_through_a_safe_checkpoint(tmp_path):
    import random

    from sd.agent.checkpoint import global_rng_state, set_global_rng_state
    state = global_rng_state()
    torch.save(state, tmp_path / "rng.pt")
    want = (torch.rand(3), np.random.random(3), random.random())
    set_global_rng_state(torch.load(tmp_path / "rng.pt", weights_only=True))
    got = (torch.rand(3), np.random.random(3), random.random())
    assert torch.equal(got[0], want[0]) and np.array_equal(got[1], want[1]) and got[2] == want[2]


def test_bench_agent_smoke(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["bench", "agent", "--sizes", "tiny", "--batch", "2x8", "--updates", "1",
                 "--warmup", "0", "--threads", "1", "--kernel-floor", "--json", str(out)]) == 0
    (result,) = json.loads(out.read_text())
    assert result["size"] == "tiny" and result["s_per_update"] > 0
    assert result["tflop_per_update"] > 0 and 0 < result["peak_fraction"] < 1
    # the replayed kernels: encoder/decoder convolutions forward and backward, and matmuls
    ops = result["kernel_floor_by_op"]
    assert {"convolution", "convolution_backward", "mm"} <= set(ops) and all(v > 0 for v in ops.values())
    assert result["kernel_signatures"] >= 10 and result["kernel_floor_s"] < 10 * result["s_per_update"]
    printed = capsys.readouterr().out
    assert "s/update" in printed and "kernel floor" in printed


def test_bench_agent_times_a_baseline_on_the_core(tmp_path, capsys):
    """--method times that method's own update: TIA's two world models and adversary (its
    losses in the update's metrics), sd-gt with masks in the batch."""
    out = tmp_path / "bench.json"
    assert main(["bench", "agent", "--sizes", "tiny", "--batch", "2x8", "--updates", "1",
                 "--warmup", "0", "--threads", "1", "--method", "tia", "--json", str(out)]) == 0
    (result,) = json.loads(out.read_text())
    assert result["method"] == "tia" and result["s_per_update"] > 0
    assert "method tia" in capsys.readouterr().out
    from sd.agent.bench import method_agent
    from sd.agent.config import make_config
    spec, factory = method_agent("tia-star", make_config(size="tiny"))
    assert spec.name == "tia-star" and spec.env == "clean" and factory.func.__name__ == "TIAAgent"
    spec, _ = method_agent("sd-gt", make_config(size="tiny"))
    assert spec.mask_source == "gt"


def test_core_baselines_expose_name_hyper_and_build():
    """A folder says `core: true` in its baseline.yaml exactly when its train.py defines NAME,
    Hyper and build at module level (what the bench and sd.agent.baseline read); TD-MPC2
    (its own agent) and the folders without a train.py do not."""
    from sd.agent.core_baselines import load_core_baseline
    from sd.baselines import BASELINES_DIR, core_names, load_baselines
    from sd.runtime import load_file_module
    assert set(core_names()) == {"dreamerpro", "repo", "tia"}
    for folder in load_baselines().values():
        train = BASELINES_DIR / folder.name / "train.py"
        module = load_file_module(f"test_core_{folder.name.replace('-', '_')}", train) if train.is_file() else None
        has_three = module is not None and all(hasattr(module, a) for a in ("NAME", "Hyper", "build"))
        assert has_three == folder.core, folder.name
    for name in core_names():
        got_name, hyper_cls, build = load_core_baseline(name)
        assert got_name == name and callable(build) and hyper_cls() is not None


@pytest.mark.parametrize("method,message", [
    ("nope", "unknown method 'nope'; valid: as-input, dreamer"),
    ("tdmpc2", "'tdmpc2' is not on the DreamerV3 core (time it with baselines/tdmpc2/bench.py)"),
    ("random", "baseline 'random' is not on the DreamerV3 core; core baselines: dreamerpro, repo, tia"),
    ("tia", None),
])
def test_bench_agent_method_errors_are_one_line(method, message, capsys):
    args = ["bench", "agent", "--sizes", "tiny", "--method", method, "--updates", "1"]
    if message is None:     # a bad hyperparameter of a good baseline
        args += ["--set", "baseline.nope=1"]
        message = "unknown tia hyperparameter 'nope'"
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_kernel_recorder_replays_shapes_strides_and_dtypes():
    """What --kernel-floor replays has the recorded layout: transposed, expanded
    (zero-stride) and channels_last operands, argument lists and None."""
    from sd.agent.bench import _kernel_recorder, _materialise, kernel_floor
    a = torch.randn(5, 3).t()                                         # (3, 5), stride (1, 3)
    b = torch.randn(5).expand(4, 5).t()                               # (5, 4), stride (1, 0)
    x = torch.randn(2, 4, 8, 8).contiguous(memory_format=torch.channels_last)
    w = torch.randn(6, 4, 3, 3)
    with _kernel_recorder()() as rec:
        torch.mm(a, b)
        torch.nn.functional.conv2d(x, w, None, 2, 1)
        torch.relu(a)                                                 # not a kernel: ignored
    names = sorted(f._overloadpacket.__name__ for f, _, _ in rec.calls)
    assert names == ["convolution", "mm"]
    for (func, args_desc, _), count in rec.calls.items():
        args = _materialise(args_desc, "cpu")
        assert count == 1
        if func._overloadpacket.__name__ == "mm":
            assert [(t.shape, t.stride()) for t in args] == [(a.shape, a.stride()), (b.shape, b.stride())]
        else:
            assert args[0].shape == x.shape and args[0].stride() == x.stride() and args[2] is None
            assert list(args[3]) == [2, 2] and args[1].dtype == torch.float32
    floor = kernel_floor(rec.calls, "cpu", reps=1)
    assert set(floor["kernel_floor_by_op"]) == {"mm", "convolution"} and floor["kernel_floor_s"] > 0


def test_averager_means_tensor_and_python_metrics_exactly():
    from sd.agent.runlog import Averager
    avg = Averager()
    avg.add({"loss": torch.tensor(1.0, requires_grad=True) * 2, "big": torch.tensor(16777217),
             "half": torch.tensor(0.5, dtype=torch.bfloat16), "py": 3, "nan": float("nan")})
    avg.add({"loss": torch.tensor(4.0), "big": torch.tensor(16777219), "py": 5.0,
             "nan": torch.tensor(float("inf"))})
    got = avg.result()
    assert got == {"big": 16777218.0, "half": 0.5, "loss": 3.0, "py": 4.0}   # non-finite dropped
    assert avg.result() == {}
