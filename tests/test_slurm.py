"""profiles/slurm for real (issue 36): what a GPU training job of the `paper` study asks
SLURM for (checked against a stand-in sbatch that records its arguments, so it runs
anywhere), and jobs of the smoke study on a one-node SLURM cluster on this machine
(scripts/slurm_local.sh; root with Debian's slurm-wlm and munge, which CI installs)."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
SNAKEMAKE = Path(sys.executable).parent / "snakemake"
SLURM_LOCAL = REPO / "scripts" / "slurm_local.sh"
# squeue, not sacct: the one-node cluster keeps no accounting (scripts/slurm_local.sh)
STATUS = ["--slurm-status-command", "squeue", "--slurm-init-seconds-before-status-checks", "5",
          "--slurm-no-account"]

FAKE_SBATCH = """#!/bin/bash
printf '%s\\n' "$@" > "$FAKE_SLURM_ARGS"
echo 4242
"""
FAKE_SQUEUE = "#!/bin/bash\nexit 0\n"
# The SLURM plugin (2.8.0) guesses an account from `sacct` before each submission, even with
# --slurm-no-account, and fails the job where sacct is missing (a machine without slurm-wlm):
# a stand-in that knows no account lets it proceed without one, as on a cluster without
# accounting.
FAKE_SACCT = "#!/bin/bash\nexit 0\n"


def test_a_paper_training_job_asks_for_what_the_profile_promises(tmp_path):
    """The sbatch line of one paper-profile training run: the `gpu` partition, one GPU,
    4 CPUs, 32 GB and 72 h (profiles/slurm/config.yaml's `train`), run in the workdir."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for name, text in (("sbatch", FAKE_SBATCH), ("squeue", FAKE_SQUEUE), ("sacct", FAKE_SACCT)):
        (bin_dir / name).write_text(text)
        (bin_dir / name).chmod(0o755)
    args_file, work = tmp_path / "sbatch.args", tmp_path / "work"
    work.mkdir()
    env = {**os.environ, "PATH": f"{bin_dir}:{os.environ['PATH']}", "FAKE_SLURM_ARGS": str(args_file)}
    proc = subprocess.Popen(
        [str(SNAKEMAKE), "--profile", str(REPO / "profiles/slurm"), "-s", str(REPO / "Snakefile"),
         "-d", str(work), "--config", "profile=paper", *STATUS, "-j", "1",
         "results/paper/runs/dmc-cheetah-run/dreamer/seed0/done"],
        cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        while not args_file.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.5)
        time.sleep(0.5)                       # the stand-in has written all its lines
    finally:
        if proc.poll() is None:                   # (a failed submission ends it: keep its output)
            os.killpg(proc.pid, signal.SIGKILL)   # it would wait for job 4242 for ever
        output = proc.communicate()[0]
    assert args_file.exists(), output[-3000:]
    args = args_file.read_text().splitlines()

    def value(flag):
        return args[args.index(flag) + 1]

    assert value("-p") == "gpu" and "--gpus=1" in args and "--cpus-per-task=4" in args
    assert value("--mem") == "32000" and value("-t") == "4320"        # MB, minutes
    assert "--signal=TERM@600" in args          # a stop at its episode end before the limit
    assert value("-D") == str(work) and "--export=ALL" in args
    wrapped = next(a for a in args if a.startswith("--wrap="))
    assert "--target-jobs 'train:task=dmc-cheetah-run,method=dreamer,seed=0'" in wrapped
    assert "--config 'profile=paper'" in wrapped


# ---------------------------------------------------------------------------------------
# On a one-node cluster
# ---------------------------------------------------------------------------------------

def _cluster_reason() -> str | None:
    """Why the cluster tests cannot run here (None: they can)."""
    if os.geteuid() != 0:
        return ("needs root to start slurmctld/slurmd: run as root with CI=true "
                "(scripts/slurm_local.sh installs slurm-wlm and munge), as .ci/run does")
    if os.environ.get("CI") != "true" and not shutil.which("slurmctld"):
        return ("slurm-wlm and munge are not installed: `apt-get install slurm-wlm munge`, or "
                "set CI=true to let scripts/slurm_local.sh install them")
    return None


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    reason = _cluster_reason()
    if reason:
        pytest.skip(reason)
    state = tmp_path_factory.mktemp("slurm")
    env = {**os.environ, "SD_SLURM_DIR": str(state), "SLURM_CONF": str(state / "slurm.conf")}
    subprocess.run(["bash", str(SLURM_LOCAL), "start"], env=env, check=True, timeout=600)
    try:
        yield env
    finally:
        subprocess.run(["bash", str(SLURM_LOCAL), "stop"], env=env, timeout=120)


# A small study of the smoke profile: a table of two methods (Dreamer and the random
# baseline), a longer SD-GT run that is cancelled in the middle (checkpoints every episode)
# and shown in the table too, and a run whose config is bad.
STUDY = """\
profile: smoke
experiments:
  main: {tasks: [dmc/cartpole-swingup], methods: [dreamer, random], seeds: [0]}
  cancelled:
    tasks: [dmc/cartpole-swingup]
    methods: [sd-gt]
    seeds: [0]
    run: {size: tiny, steps: 1000, eval_every: 200, eval_episodes: 2, train_ratio: 16,
          render_quality: fast, prefill: 100,
          set: {episode_limit: 100, log_every: 100, agent.batch_size: 4, agent.batch_length: 16,
                ckpt_every: 200}}
  bad:
    tasks: [dmc/cartpole-swingup]
    methods: [sd-gt]
    seeds: [1]
    run: {set: {agent.no_such_key: 1}}
tables:
  final: {title: Final test return (SLURM), experiments: [main, cancelled]}
figures: {}
"""
RUNS = "results/smoke/runs/dmc-cartpole-swingup"
TABLES = [f"results/smoke/tables/final{ext}" for ext in (".md", ".csv", ".tex")]
CANCELLED, BAD = f"{RUNS}/sd-gt/seed0", f"{RUNS}/sd-gt/seed1"


def slurm_command(work, *targets, extra=()):
    """Snakemake on the smoke study's targets through profiles/slurm, GPU rules pointed at
    the `cpu` partition (the node has no GPU)."""
    # targets first: --set-resources and --configfile take every word after them
    return [str(SNAKEMAKE), *targets, "--profile", str(REPO / "profiles/slurm"), "-s", str(REPO / "Snakefile"),
            "-d", str(work), "--config", "profile=smoke", *STATUS, "-j", "2",
            "--set-resources", "train:slurm_partition=cpu", "train:gpu=0", "train:cpus_per_task=1",
            "train:mem_mb=3000", "train:runtime=30",
            # the smoke study's one thread (the profile gives training 4, here capped at the
            # node's 2): the same threads as the local run, so the same reduction order
            "--set-threads", "train=1", *extra]


def _job_of(env, comment: str) -> str | None:
    """The SLURM job id whose comment (the plugin's `rule_<rule>_wildcards_<values>`) ends so."""
    listed = subprocess.run(["squeue", "--noheader", "-o", "%i %k"], env=env, capture_output=True,
                            text=True, timeout=60).stdout
    return next((line.split()[0] for line in listed.splitlines() if line.endswith(comment)), None)


def test_a_study_through_slurm_gives_the_local_tables_through_a_cancel_and_a_failing_job(
        cluster, tmp_path, long_timeout):
    """The same study through profiles/slurm (every job an sbatch job) and by Snakemake
    itself gives the same table and the same evaluations (same seeds, threads and machine),
    although SLURM cancels one run in the middle: its job fails, the profile's retry resubmits
    it, and it resumes from its checkpoint (its log says so) without repeating an evaluation.
    A run with a bad config fails with the suite's one-line error, and the others go on."""
    study = tmp_path / "study.yaml"
    study.write_text(STUDY)
    slurm, local = tmp_path / "slurm", tmp_path / "local"
    env = {**cluster, "MUJOCO_GL": "egl"}
    # beside the SLURM study, which waits on the scheduler most of its time
    local_proc = subprocess.Popen(
        [str(SNAKEMAKE), *TABLES, "-s", str(REPO / "Snakefile"), "-d", str(local), "-j", "1",
         "--config", "profile=smoke", "--configfile", str(study)],
        cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    proc = subprocess.Popen(slurm_command(slurm, *TABLES, f"{BAD}/done", extra=["--configfile", str(study)]),
                            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        ckpt, deadline, job = slurm / CANCELLED / "ckpt/latest.pt", time.monotonic() + long_timeout, None
        while job is None and proc.poll() is None and time.monotonic() < deadline:
            if ckpt.exists():                 # the first checkpoint is on disk: cancel it now
                job = _job_of(env, "_sd-gt_0")
            time.sleep(0.5)
        assert job is not None, "the SD-GT run never ran as a SLURM job past its first checkpoint"
        subprocess.run(["scancel", job], env=env, check=True, timeout=60)
        output = proc.communicate(timeout=long_timeout)[0]
        local_output = local_proc.communicate(timeout=long_timeout)[0]
    finally:
        for p in (proc, local_proc):
            if p.poll() is None:
                p.kill()
    assert local_proc.returncode == 0, local_output[-3000:]
    assert proc.returncode != 0, output[-3000:]                     # the bad run failed
    assert output.count("has been submitted with SLURM jobid") >= 6, output[-3000:]   # 4 runs, 2 retries, table
    for table in TABLES:
        assert (slurm / table).read_text() == (local / table).read_text(), table
    for run in (f"{RUNS}/dreamer/seed0", f"{RUNS}/random/seed0", CANCELLED):
        assert (slurm / run / "eval.jsonl").read_text() == (local / run / "eval.jsonl").read_text(), run
    # the cancelled run: stopped at an episode end after a checkpoint, resumed, each
    # evaluation once
    log = (slurm / CANCELLED / "train.log").read_text()
    assert "sd: stopped by SIGTERM at env step" in log and "checkpoint written" in log, log[-2000:]
    assert "from its checkpoint at env step" in log and "Traceback" not in log, log[-2000:]
    steps = [json.loads(line)["step"] for line in (slurm / CANCELLED / "eval.jsonl").read_text().splitlines()]
    assert steps == [0, 200, 400, 600, 800, 1000]
    # the bad run: one line naming the key, in its job's log
    assert not (slurm / BAD / "done").exists()
    bad_log = (slurm / "results/smoke/logs/train/dmc-cartpole-swingup/sd-gt/seed1.log").read_text()
    assert "agent.no_such_key" in bad_log and "Traceback" not in bad_log, bad_log[-2000:]
