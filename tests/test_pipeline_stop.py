"""Stopping a study on purpose through the real pipeline: Ctrl-C (SIGINT to Snakemake's
whole process group, as a terminal sends it) or SIGTERM to the group reaches the training
command, which stops at its episode end after a checkpoint and says so in its logs; the
job's shell and its tee wait for it instead of dying first (workflow/rules/common.smk,
train_shell)."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
import yaml

REPO = Path(__file__).resolve().parent.parent
SNAKEMAKE = Path(sys.executable).parent / "snakemake"
RUN = "results/smoke/runs/dmc-cartpole-swingup/dreamer/seed0"
EPISODE = 200          # env steps per episode in the smoke profile (episode_limit 100, repeat 2)


def _first_metrics_step(path: Path, proc, timeout: float) -> int:
    deadline = time.time() + timeout
    while time.time() < deadline:
        assert proc.poll() is None, "snakemake ended before the run logged a row"
        if path.is_file():
            lines = path.read_text().splitlines()
            if lines:
                return json.loads(lines[-1])["step"]
        time.sleep(0.5)
    raise AssertionError(f"no metrics row in {path} after {timeout} s")


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_signal_to_the_pipeline_stops_the_run_at_an_episode_end_with_a_checkpoint(tmp_path, long_timeout, sig):
    profile = yaml.safe_load((REPO / "configs/study/smoke.yaml").read_text())
    study = tmp_path / "study.yaml"        # a budget the run cannot finish before the signal
    study.write_text(yaml.safe_dump({"profile": "smoke", "run": {**profile["run"], "steps": 20000}}))
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.Popen([str(SNAKEMAKE), "-s", str(REPO / "Snakefile"), "-d", str(tmp_path), "-j1",
                             f"{RUN}/done", "--configfile", str(study)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env, start_new_session=True)
    try:
        seen = _first_metrics_step(tmp_path / RUN / "metrics.jsonl", proc, long_timeout)
        os.killpg(proc.pid, sig)                 # the whole group: snakemake, shell, tee, sd
        output, _ = proc.communicate(timeout=long_timeout)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode != 0                   # the run did not finish: the job failed
    run = tmp_path / RUN
    name = signal.Signals(sig).name
    log = (run / "train.log").read_text()
    line = next(x for x in log.splitlines() if x.startswith(f"sd: stopped by {name} at env step"))
    stopped_at = int(line.split("env step ")[1].split(" ")[0].replace(",", ""))
    assert "checkpoint written" in line and "Traceback" not in log, log[-2000:]
    assert stopped_at >= seen and stopped_at % EPISODE == 0
    ckpt = torch.load(run / "ckpt" / "latest.pt", map_location="cpu", weights_only=True)
    assert ckpt["counters"]["step"] == stopped_at and not (run / "done").exists()
    # the job's own log (Snakemake's) has the line too: tee outlived the signal
    job_log = tmp_path / "results/smoke/logs/train/dmc-cartpole-swingup/dreamer/seed0.log"
    assert line in job_log.read_text()
