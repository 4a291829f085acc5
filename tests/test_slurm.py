"""profiles/slurm for real (issue 36): what a GPU training job of the `paper` study asks
SLURM for (checked against a stand-in sbatch that records its arguments, so it runs
anywhere), and jobs of the smoke study on a one-node SLURM cluster on this machine
(scripts/slurm_local.sh; root with Debian's slurm-wlm and munge, which CI installs)."""
from __future__ import annotations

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


def test_a_paper_training_job_asks_for_what_the_profile_promises(tmp_path):
    """The sbatch line of one paper-profile training run: the `gpu` partition, one GPU,
    4 CPUs, 32 GB and 72 h (profiles/slurm/config.yaml's `train`), run in the workdir."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for name, text in (("sbatch", FAKE_SBATCH), ("squeue", FAKE_SQUEUE)):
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
        os.killpg(proc.pid, signal.SIGKILL)   # it would wait for job 4242 for ever
        output = proc.communicate()[0]
    assert args_file.exists(), output[-3000:]
    args = args_file.read_text().splitlines()

    def value(flag):
        return args[args.index(flag) + 1]

    assert value("-p") == "gpu" and "--gpus=1" in args and "--cpus-per-task=4" in args
    assert value("--mem") == "32000" and value("-t") == "4320"        # MB, minutes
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


def slurm_snakemake(env, work, *targets, extra=(), timeout=600):
    """The smoke study's targets through profiles/slurm, GPU rules pointed at the `cpu`
    partition (the node has no GPU); returns (exit status, output)."""
    # targets first: --set-resources and --configfile take every word after them
    cmd = [str(SNAKEMAKE), *targets, "--profile", str(REPO / "profiles/slurm"), "-s", str(REPO / "Snakefile"),
           "-d", str(work), "--config", "profile=smoke", *STATUS, "-j", "2",
           "--set-resources", "train:slurm_partition=cpu", "train:gpu=0", "train:cpus_per_task=1",
           "train:mem_mb=3000", "train:runtime=30",
           # the smoke study's one thread (the profile gives training 4, here capped at the
           # node's 2): the same threads as the local run, so the same reduction order
           "--set-threads", "train=1", *extra]
    result = subprocess.run(cmd, cwd=REPO, env={**env, "MUJOCO_GL": "egl"}, capture_output=True,
                            text=True, timeout=timeout)
    return result.returncode, result.stdout + result.stderr


def test_a_training_run_as_an_sbatch_job_gives_the_local_runs_numbers(cluster, tmp_path):
    """A smoke training run as a SLURM job gives the evaluations the same run gives when
    Snakemake runs it itself (same seed, threads and machine: the same numbers)."""
    targets = ["results/smoke/runs/dmc-cartpole-swingup/dreamer/seed0/done"]
    rc, out = slurm_snakemake(cluster, tmp_path / "slurm", *targets)
    assert rc == 0, out[-4000:]
    assert out.count("has been submitted with SLURM jobid") == 1
    local = subprocess.run([str(SNAKEMAKE), *targets, "-s", str(REPO / "Snakefile"), "-d", str(tmp_path / "local"),
                            "-j", "2", "--config", "profile=smoke"], cwd=REPO,
                           env={**os.environ, "MUJOCO_GL": "egl"}, capture_output=True, text=True,
                           timeout=600)
    assert local.returncode == 0, local.stdout[-3000:] + local.stderr[-3000:]
    for target in targets:
        evals = Path(target).parent / "eval.jsonl"
        assert (tmp_path / "slurm" / evals).read_text() == (tmp_path / "local" / evals).read_text()


def test_a_failing_job_is_one_line_and_the_others_go_on(cluster, tmp_path):
    """A run whose config is bad (a --set key no RunConfig has) fails its job with the
    suite's one-line error; keep-going lets the other run finish."""
    study = tmp_path / "study.yaml"
    study.write_text(
        "profile: smoke\n"
        "experiments:\n"
        "  good: {tasks: [dmc/cartpole-swingup], methods: [dreamer], seeds: [0]}\n"
        "  bad: {tasks: [dmc/cartpole-swingup], methods: [sd-gt], seeds: [0],\n"
        "        run: {set: {agent.no_such_key: 1}}}\n"
        "tables: {}\nfigures: {}\n")
    good = "results/smoke/runs/dmc-cartpole-swingup/dreamer/seed0/done"
    bad = "results/smoke/runs/dmc-cartpole-swingup/sd-gt/seed0/done"
    rc, out = slurm_snakemake(cluster, tmp_path / "work", good, bad,
                              extra=["--configfile", str(study), "--retries", "0"])
    assert rc != 0
    assert (tmp_path / "work" / good).exists() and not (tmp_path / "work" / bad).exists()
    log = (tmp_path / "work" / "results/smoke/logs/train/dmc-cartpole-swingup/sd-gt/seed0.log").read_text()
    assert "agent.no_such_key" in log and "Traceback" not in log, log[-2000:]
