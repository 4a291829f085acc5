"""baselines/dreamerv3-torch/driver.py without the peer checkout: its metrics.jsonl -> eval.jsonl
converter on a hand-made log, and our config -> the peer's config keys."""
from __future__ import annotations

import importlib.util
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from sd.agent.config import make_config

ROOT = Path(__file__).resolve().parent.parent
DRIVER = ROOT / "baselines" / "dreamerv3-torch" / "driver.py"
DATA = Path(__file__).resolve().parent / "data" / "peer"


def _load_script():
    spec = importlib.util.spec_from_file_location("dreamerv3_torch_driver", DRIVER)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


peer = _load_script()


def _row(step, mean, returns, length):
    return {"step": step, "return_mean": mean, "returns": returns, "length_mean": length,
            "iou_mean": None, "ious": None}


def test_convert_hand_made_log():
    # Evaluations only; the resumed run's re-evaluation at 2000 replaces the first one
    # there; the half-written last line (no newline) is left out.
    assert not (DATA / "metrics.jsonl").read_text().endswith("\n")
    assert peer.convert(DATA / "metrics.jsonl") == [
        _row(1000, 5.5515472032038815, [5.5515472032038815], 500.0),
        _row(2000, 13.75, [13.75], 480.5),
        _row(3000, 31.0, [31.0], 500.0),
    ]


def test_convert_resume_drops_later_rows(tmp_path):
    log = tmp_path / "metrics.jsonl"
    rows = [{"step": 1000, "eval_return": 1.0, "eval_length": 500.0, "eval_episodes": 1.0},
            {"step": 3000, "eval_return": 3.0, "eval_length": 500.0, "eval_episodes": 1.0},
            {"step": 2000, "eval_return": 2.5, "eval_length": 500.0, "eval_episodes": 1.0}]
    log.write_text("".join(json.dumps(r) + "\n" for r in rows))
    assert [(r["step"], r["return_mean"]) for r in peer.convert(log)] == [(1000, 1.0), (2000, 2.5)]


def test_convert_bad_middle_line_is_an_error(tmp_path):
    log = tmp_path / "metrics.jsonl"
    log.write_text('{"step": 0, "eval_return": 1.0}\n{"step": 10, "eval_\n{"step": 20}\n')
    with pytest.raises(ValueError, match=r"metrics.jsonl:2: not JSON"):
        peer.convert(log)


def _episode(folder: Path, stamp: str, uid: str, rewards, mtime: int) -> None:
    rewards = np.asarray([0.0, *rewards], np.float32)      # first entry: the reset transition
    path = folder / f"{stamp}-{uid}-{len(rewards)}.npz"
    np.savez_compressed(path, reward=rewards, is_first=np.eye(1, len(rewards), dtype=bool)[0])
    os.utime(path, ns=(mtime, mtime))


def test_convert_per_episode_returns_from_eval_episodes(tmp_path):
    log, eval_dir = tmp_path / "metrics.jsonl", tmp_path / "eval_eps"
    eval_dir.mkdir()
    # eval at 1000: episodes 1.0 and 3.0; then an evaluation cut off by a crash (4.0, no
    # row); eval at 2000: 5.0 and 7.0, the second reset in the same second as the first
    # (its uuid sorts first: modification time orders them); eval at 3000: no files.
    _episode(eval_dir, "20260101T000001", "bb", [0.5, 0.5], 1)
    _episode(eval_dir, "20260101T000002", "aa", [3.0], 2)
    _episode(eval_dir, "20260101T000100", "cc", [4.0], 3)
    _episode(eval_dir, "20260101T000200", "ff", [5.0], 4)
    _episode(eval_dir, "20260101T000200", "ee", [7.0], 5)
    rows = [{"step": 1000, "eval_return": 2.0, "eval_length": 1.5, "eval_episodes": 2.0},
            {"step": 2000, "eval_return": 6.0, "eval_length": 1.0, "eval_episodes": 2.0},
            {"step": 3000, "eval_return": 9.0, "eval_length": 1.0, "eval_episodes": 2.0}]
    log.write_text("".join(json.dumps(r) + "\n" for r in rows))
    assert peer.convert(log, eval_dir) == [_row(1000, 2.0, [1.0, 3.0], 1.5),
                                           _row(2000, 6.0, [5.0, 7.0], 1.0),
                                           _row(3000, 9.0, [9.0], 1.0)]


def test_convert_only_writes_eval_and_metrics_jsonl(tmp_path):
    logdir = tmp_path / "run" / peer.LOGDIR
    logdir.mkdir(parents=True)
    (logdir / "metrics.jsonl").write_bytes((DATA / "metrics.jsonl").read_bytes())
    assert peer.main(["--out", str(tmp_path / "run"), "--convert-only"]) == 0
    rows = [json.loads(line) for line in (tmp_path / "run" / "eval.jsonl").read_text().splitlines()]
    assert [(r["step"], r["return_mean"]) for r in rows] == [(1000, 5.5515472032038815), (2000, 13.75), (3000, 31.0)]
    # the training rows under our names, of the branch the resume at 2000 kept (its 3000
    # model row came before the resume and is dropped); no evaluation or bare step rows
    metrics = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert [(r["step"], r.get("train/return"), r.get("model_loss")) for r in metrics] == \
        [(0, 7.360527077980805, None), (1000, None, 877.8), (3000, 20.0, None)]
    assert metrics[0]["train/length"] == 500.0 and "train_return" not in metrics[0]
    log = tmp_path / "two.jsonl"                             # two rows at one step: merged
    log.write_text('{"step": 5, "train_return": 1.0}\n{"step": 5, "kl": 2.0}\n{"step": 6, "kl": 3.0}\n'
                   '{"step": 0, "train_return": 2.0, "train_length": 10}\n'    # a resume at 0:
                   '{"step": 0, "train_return": 4.0, "train_length": 30}\n'    # two prefill episodes
                   '{"step": 0, "train_return": 9.0, "train_length": 20}\n')
    assert peer.metrics_rows(log) == [{"step": 0, "train/return": 5.0, "train/length": 20.0}]
    log.write_text('{"step": 5, "train_return": 1.0}\n{"step": 5, "kl": 2.0}\n{"step": 6, "kl": 3.0}\n')
    assert peer.metrics_rows(log) == [{"step": 5, "train/return": 1.0, "wm/kl": 2.0}, {"step": 6, "wm/kl": 3.0}]
    assert not (tmp_path / "run" / "done").exists()


@pytest.mark.parametrize("ours, theirs", [
    ("dmc/cheetah-run", "dmc_cheetah_run"),
    ("dmc/cartpole-swingup-sparse", "dmc_cartpole_swingup_sparse"),
    ("dmc/ball_in_cup-catch", "dmc_cup_catch"),
])
def test_peer_task(ours, theirs):
    assert peer.config_map.peer_task(ours) == theirs


def test_peer_task_rejects_other_suites():
    with pytest.raises(peer.UsageError, match="only DeepMind Control"):
        peer.config_map.peer_task("metaworld/reach")


def test_config_mapping_hand_written_case():
    cfg = make_config(size="tiny", sets=["agent.batch_size=4", "agent.batch_length=16",
                                         "agent.model_lr=2e-4", "agent.horizon=100",
                                         "episode_limit=100", "agent.bins=101"],
                      steps=2000, prefill=1001, eval_every=1000, eval_episodes=1, train_ratio=64,
                      seed=3, task="dmc/cheetah-run")
    overrides, mapping, notes = peer.config_map.peer_overrides(cfg, make_config(size="tiny"), "dmc/cheetah-run")
    assert overrides == {
        "task": "dmc_cheetah_run",
        "dyn_deter": 64, "dyn_hidden": 64, "units": 64, "dyn_stoch": 8, "dyn_discrete": 8,
        "actor": {"layers": 1}, "critic": {"layers": 1}, "reward_head": {"layers": 1},
        "cont_head": {"layers": 1},
        "encoder": {"cnn_depth": 8}, "decoder": {"cnn_depth": 8}, "size": [64, 64],
        "batch_size": 4, "batch_length": 16, "train_ratio": 64.0,
        "prefill": 501,              # policy steps: ceil(1001 frames / action repeat 2)
        "steps": 2000, "eval_every": 1000, "eval_episode_num": 1, "action_repeat": 2,
        "time_limit": 200,           # 100 decisions x 2 frames
        "log_every": 1000, "dataset_size": 1_000_000, "seed": 3, "device": "cpu",
        "model_lr": 2e-4, "discount": 0.99,     # set away from our defaults: passed
        "envs": 1, "parallel": False, "compile": False, "precision": 32,
        "video_pred_log": False, "deterministic_run": False,
    }
    assert "agent.units=64 -> dyn_hidden=64, units=64" in mapping
    assert "prefill=1001 -> prefill=501" in mapping
    assert any(n.startswith("agent.bins=101 has no peer counterpart") for n in notes)
    assert not any("agent.deter" in n for n in notes)


def test_config_mapping_default_recipe_is_left_to_the_peer():
    cfg = make_config(size="s")
    overrides, _, notes = peer.config_map.peer_overrides(cfg, make_config(size="s"), "dmc/walker-run")
    assert not {"model_lr", "discount", "kl_free", "unimix_ratio"} & set(overrides)
    assert overrides["time_limit"] == 1000 and overrides["prefill"] == 1250
    assert not any("no peer counterpart" in n for n in notes)


def test_profile_then_flags(tmp_path):
    args = peer.build_parser().parse_args(
        ["--profile", str(DATA / "profile.yaml"), "--task", "dmc/cheetah-run", "--seed", "2",
         "--eval-every", "3000", "--set", "agent.units=48", "--out", str(tmp_path)])
    cfg, default_cfg, _ = peer.config_map.resolve_ours(args)
    assert (cfg.size, cfg.steps, cfg.prefill, cfg.train_ratio, cfg.eval_every, cfg.eval_episodes,
            cfg.seed, cfg.threads) == ("tiny", 6000, 1000, 32.0, 3000, 4, 2, 1)
    assert (cfg.agent.batch_size, cfg.agent.batch_length, cfg.agent.deter, cfg.agent.units,
            cfg.agent.stoch) == (8, 32, 96, 48, 8)
    assert default_cfg.agent.deter == 64


def test_missing_profile_names_the_file(tmp_path):
    args = peer.build_parser().parse_args(["--profile", "no-such-profile", "--out", str(tmp_path)])
    with pytest.raises(peer.UsageError, match="no-such-profile.yaml not found"):
        peer.config_map.resolve_ours(args)


def test_peer_config_merges_onto_its_sections(tmp_path):
    cfg = make_config(size="tiny", steps=2000, prefill=1000)
    overrides, _, _ = peer.config_map.peer_overrides(cfg, make_config(size="tiny"), "dmc/cheetah-run")
    config = peer.config_map.peer_config(DATA, overrides, tmp_path / "logdir")
    assert config["actor"] == {"layers": 1, "dist": "normal", "entropy": 3e-4, "lr": 3e-5,
                               "eps": 1e-5, "grad_clip": 100.0}
    assert config["encoder"] == {"mlp_keys": "$^", "cnn_keys": "image", "cnn_depth": 8,
                                 "kernel_size": 4, "minres": 4}
    assert (config["envs"], config["model_lr"], config["pretrain"], config["logdir"]) == \
        (1, 1e-4, 100, str(tmp_path / "logdir"))
    with pytest.raises(peer.UsageError, match="not_a_key"):
        peer.config_map.peer_config(DATA, {**overrides, "not_a_key": 1}, tmp_path)


def test_rerun_without_a_saved_agent_is_refused(tmp_path):
    logdir = tmp_path / "run" / "peer_logdir"
    peer.repair.check_resumable(logdir)                       # nothing yet: a fresh start
    (logdir / "train_eps").mkdir(parents=True)
    peer.repair.check_resumable(logdir)                       # an empty replay folder: still fresh
    (logdir / "train_eps" / "20261216T000000-abc-501.npz").write_bytes(b"")
    with pytest.raises(peer.UsageError, match="1 train episodes but no latest.pt"):
        peer.repair.check_resumable(logdir)
    (logdir / "latest.pt").write_bytes(b"")
    peer.repair.check_resumable(logdir)                       # a saved agent: the peer resumes it


def test_episodes_saved_after_the_checkpoint_are_set_aside(tmp_path):
    logdir = tmp_path / "peer_logdir"
    eps = logdir / "train_eps"
    eps.mkdir(parents=True)
    assert peer.repair.set_aside_unsaved_episodes(logdir) == []        # no checkpoint: nothing to match
    names = [f"20261216T0{k}0000-u{k}-501.npz" for k in range(4)]
    for k, name in enumerate(names):                             # saved at t = 100, 200, 300, 400
        (eps / name).write_bytes(b"")
        os.utime(eps / name, ns=(k * 100 + 100, (k * 100 + 100) * 10**9))
    (logdir / "latest.pt").write_bytes(b"")
    os.utime(logdir / "latest.pt", ns=(250 * 10**9, 250 * 10**9))   # between the 2nd and 3rd
    moved = peer.repair.set_aside_unsaved_episodes(logdir)
    assert [f.name for f in moved] == names[2:]
    assert sorted(f.name for f in eps.glob("*.npz")) == names[:2]  # what the agent trained on
    assert all(f.parent == logdir / "train_eps_after_ckpt" / "1" and f.is_file() for f in moved)
    assert peer.repair.set_aside_unsaved_episodes(logdir) == []         # nothing newer now
    (eps / "20261216T090000-u9-501.npz").write_bytes(b"")          # a later stop: a second folder
    assert [f.parent.name for f in peer.repair.set_aside_unsaved_episodes(logdir)] == ["2"]
    shutil.rmtree(logdir / "train_eps_after_ckpt" / "1")            # numbered past the highest
    (eps / "20261216T100000-u10-501.npz").write_bytes(b"")
    assert [f.parent.name for f in peer.repair.set_aside_unsaved_episodes(logdir, 2000)] == ["3"]
    # more than a save interval plus an episode newer than latest.pt (times lost in a copy):
    # refused with one line, nothing moved
    for k in range(6):
        (eps / f"20261216T11000{k}-c{k}-501.npz").write_bytes(b"")
    with pytest.raises(peer.UsageError, match=r"6 episodes \(3000 policy steps\) are newer than latest.pt") as info:
        peer.repair.set_aside_unsaved_episodes(logdir, 2000)
    assert "\n" not in str(info.value) and len(list(eps.glob("*-c*-501.npz"))) == 6
    assert len(peer.repair.set_aside_unsaved_episodes(logdir, 2500)) == 6      # within a block + an episode


def test_a_half_written_last_log_line_is_cut_before_a_resume(tmp_path):
    log = tmp_path / "metrics.jsonl"
    assert not peer.repair.cut_half_written_line(log)                 # no log yet
    log.write_text('{"step": 1}\n{"step": 2}\n')
    assert not peer.repair.cut_half_written_line(log) and log.read_text().count("\n") == 2
    log.write_text('{"step": 1}\n{"step": 2, "kl": 0.')        # killed mid-append
    assert peer.repair.cut_half_written_line(log)
    assert log.read_text() == '{"step": 1}\n'
    log.write_text('{"step": 1')                               # the first line, half written
    assert peer.repair.cut_half_written_line(log) and log.read_text() == ""


# --- the driver end to end, on a stand-in checkout ---------------------------------------
# A fake dreamerv3-torch (the two modules and configs.yaml the child reads): its main()
# logs one evaluation row at FAKE_EVAL_STEP in the peer's own metrics.jsonl form, writes
# its pid, then trains forever. The real peer is not in CI; this runs the driver's own
# parts: the child process, the log refresh, the stop after the final evaluation, `done`,
# and a SIGTERM to the driver.
FAKE_DREAMER = '''
import json, os, pathlib, time
def main(config):
    logdir = pathlib.Path(config.logdir)
    logdir.mkdir(parents=True, exist_ok=True)
    (logdir / "pid").write_text(str(os.getpid()))
    with open(logdir / "metrics.jsonl", "a") as f:
        f.write(json.dumps({"step": int(os.environ["FAKE_EVAL_STEP"]), "eval_return": 4.5,
                            "eval_length": 500.0, "eval_episodes": 1}) + "\\n")
    print("fake peer: evaluated", flush=True)
    while True:
        time.sleep(0.5)
'''
FAKE_TOOLS = '''
class Logger:
    pass
def args_type(default):
    return lambda value: value
'''


def _fake_checkout(tmp_path) -> Path:
    repo = tmp_path / "fake-dreamerv3-torch"
    repo.mkdir()
    (repo / "dreamer.py").write_text(FAKE_DREAMER)
    (repo / "tools.py").write_text(FAKE_TOOLS)
    shutil.copy(DATA / "configs.yaml", repo / "configs.yaml")
    return repo


def _start_driver(repo, out, eval_step):
    import subprocess
    import sys

    env = {**os.environ, "FAKE_EVAL_STEP": str(eval_step), "PYTHONDONTWRITEBYTECODE": "1"}
    return subprocess.Popen([sys.executable, str(DRIVER),
                             "--repo", str(repo), "--size", "tiny", "--steps", "2000", "--prefill", "1000",
                             "--eval-every", "1000", "--eval-episodes", "1", "--out", str(out), "--quiet"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_driver_stops_the_peer_after_its_final_evaluation(tmp_path):
    out = tmp_path / "run"
    proc = _start_driver(_fake_checkout(tmp_path), out, eval_step=2000)
    stdout, stderr = proc.communicate(timeout=240)
    assert proc.returncode == 0, stderr
    done = json.loads((out / "done").read_text())
    assert (done["final_step"], done["final_return"], done["stopped_after_final_eval"]) == (2000, 4.5, True)
    assert [json.loads(line)["step"] for line in (out / "eval.jsonl").read_text().splitlines()] == [2000]
    assert "fake peer: evaluated" in (out / "peer.log").read_text()
    assert _gone(int((out / peer.LOGDIR / "pid").read_text()))


def test_sigterm_to_the_driver_stops_the_peer_with_one_line(tmp_path):
    import signal
    import time

    out = tmp_path / "run"
    proc = _start_driver(_fake_checkout(tmp_path), out, eval_step=1000)   # not final: trains on
    pid_file = out / peer.LOGDIR / "pid"
    deadline = time.time() + 180
    while not (pid_file.is_file() and "evaluated" in (out / "peer.log").read_text()):
        assert proc.poll() is None and time.time() < deadline, proc.communicate()
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signal.SIGTERM
    assert stderr.strip().splitlines()[-1].startswith(
        "dreamerv3-torch: stopped by SIGTERM at frame 1,000; the peer saves latest.pt")
    assert stderr.strip().endswith(f"had not saved one yet, so a rerun is refused: delete {out} to start again")
    assert "Traceback" not in stderr
    assert _gone(int(pid_file.read_text()))
    assert not (out / "done").exists()
    assert [json.loads(line)["step"] for line in (out / "eval.jsonl").read_text().splitlines()] == [1000]


# A stand-in that keeps dreamer.main's step bookkeeping (dreamer.py:206-330 at 6ef8646)
# without an agent: the step recounted from the saved train episodes (count_steps), the
# prefill topping the replay up to config.prefill, an evaluation at the loop's head at
# logger step = frames, an episode saved at each time_limit, latest.pt after each eval_every
# block. With FAKE_HANG it stops mid-block after its first save and the evaluation after
# it, once an episode has been saved after latest.pt (what a stop leaves behind).
FAKE_RESUMING_DREAMER = '''
import json, os, pathlib, time, uuid
def main(config):
    logdir = pathlib.Path(config.logdir)
    train = logdir / "train_eps"
    train.mkdir(parents=True, exist_ok=True)
    ar = int(config.action_repeat)
    steps, every, limit = int(config.steps) // ar, int(config.eval_every) // ar, int(config.time_limit) // ar
    counted = sum(int(f.stem.rsplit("-", 1)[1]) - 1 for f in train.glob("*.npz"))
    in_episode = 0
    def simulate(n):
        nonlocal in_episode
        for _ in range(n):
            in_episode += 1
            if in_episode == limit:
                time.sleep(0.02)                       # modification times apart
                name = f"{time.strftime('%Y%m%dT%H%M%S')}-{uuid.uuid4().hex}-{limit + 1}.npz"
                (train / name).write_bytes(b"")
                in_episode = 0
    prefill = max(0, int(config.prefill) - counted)
    simulate(prefill)
    step, saves = counted + prefill, 0
    with open(logdir / "metrics.jsonl", "a") as log:
        while step < steps + every:
            log.write(json.dumps({"step": step * ar, "eval_return": float(step), "eval_length": float(limit),
                                  "eval_episodes": 1}) + "\\n")
            log.flush()
            if os.environ.get("FAKE_HANG") and saves:
                simulate(limit)                        # an episode saved after latest.pt
                (logdir / "hanging").write_text(str(os.getpid()))
                while True:
                    time.sleep(0.5)
            simulate(every)
            step += every
            time.sleep(0.02)
            (logdir / "latest.pt").write_bytes(b"")
            saves += 1
'''


def test_a_stop_then_a_rerun_gives_each_evaluation_once(tmp_path):
    """SIGTERM after the first save, mid-block, then the same command again: the episode
    saved after latest.pt is set aside, the resumed peer re-evaluates at its recounted step
    (the save's, less the episode then in progress), that row replaces the stopped branch's
    evaluation, and the run ends at the budget with every evaluation step once."""
    import signal
    import subprocess
    import sys
    import time

    repo = tmp_path / "fake-dreamerv3-torch"
    repo.mkdir()
    (repo / "dreamer.py").write_text(FAKE_RESUMING_DREAMER)
    (repo / "tools.py").write_text(FAKE_TOOLS)
    shutil.copy(DATA / "configs.yaml", repo / "configs.yaml")
    out, logdir = tmp_path / "run", tmp_path / "run" / peer.LOGDIR
    # episodes of 300 policy steps against blocks of 500: they end mid-block, as the
    # learn-check runs' do (prefill 1250 policy steps)
    command = [sys.executable, str(DRIVER), "--repo", str(repo), "--size", "tiny", "--steps", "3000",
               "--prefill", "1000", "--eval-every", "1000", "--eval-episodes", "1",
               "--set", "episode_limit=300", "--out", str(out), "--quiet"]
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    first = subprocess.Popen(command, env={**env, "FAKE_HANG": "1"}, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 180
    while not (logdir / "hanging").is_file():
        assert first.poll() is None and time.time() < deadline, first.communicate()
        time.sleep(0.2)
    first.send_signal(signal.SIGTERM)
    _, stderr = first.communicate(timeout=120)
    assert first.returncode == 128 + signal.SIGTERM, stderr
    assert stderr.strip().splitlines()[-1].endswith("a rerun of the same command resumes from the last one")
    assert [json.loads(line)["step"] for line in (out / "eval.jsonl").read_text().splitlines()] == [1000, 2000]
    assert not (out / "done").exists()

    second = subprocess.run(command, env=env, capture_output=True, text=True, timeout=240)
    assert second.returncode == 0, second.stderr
    assert "1 train episodes saved after it set aside" in second.stdout
    assert len(list((logdir / "train_eps_after_ckpt" / "1").glob("*.npz"))) == 1
    # recounted at 3 x 300 = 900 policy steps (the save at 1000 had 100 in progress): the
    # re-evaluation at 1800 frames replaces the stopped branch's 2000; then every 1000
    steps = [json.loads(line)["step"] for line in (out / "eval.jsonl").read_text().splitlines()]
    assert steps == [1000, 1800, 2800, 3800]
    done = json.loads((out / "done").read_text())
    assert (done["evaluations"], done["final_step"]) == (4, 3800)
    resumes = json.loads((out / "provenance.json").read_text())["resumes"]
    assert [r["episodes_set_aside"] for r in resumes] == [1]
