"""`make report`: the Snakemake command it runs (everything the report shows, then the
report, via Snakemake's --report-after-run) and where the report lands per profile. The
smoke test (tests/test_pipeline_smoke.py) runs that same command after the main job."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
VENV = Path(sys.executable).parent.parent


def make_report(profile: str | None) -> subprocess.CompletedProcess:
    """`make report` with `echo` for snakemake and without the set-up step."""
    if shutil.which("make") is None:
        pytest.skip("no make")
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MAKELEVEL", "MFLAGS")}
    args = ["make", "--no-print-directory", "-s", "-o", "setup", "report", "SNAKEMAKE=echo",
            f"VENV={VENV}", "JOBS=2", *([f"PROFILE={profile}"] if profile else [])]
    return subprocess.run(args, cwd=REPO, env=env, capture_output=True, text=True, timeout=120)


def make_report_args(profile: str) -> list[str]:
    """The snakemake arguments `make report PROFILE=<profile>` runs (in the repo root)."""
    result = make_report(profile)
    assert result.returncode == 0, result.stdout + result.stderr
    return result.stdout.strip().splitlines()[-1].split()


def test_make_report_builds_everything_then_the_report():
    assert make_report_args("smoke") == [
        "-j2", "all", "--config", "profile=smoke",
        "--report", "results/smoke/report.html", "--report-after-run"]


def test_make_report_default_profile_writes_results_report_html():
    result = make_report(None)
    assert result.returncode == 0, result.stderr
    assert "--config profile=quick --report results/report.html --report-after-run" in result.stdout


def test_make_report_bad_profile_is_one_line_and_runs_nothing():
    result = make_report("nope")
    assert result.returncode != 0 and result.stdout == ""
    from analysis.study import profile_names
    assert (f"study config error: unknown study profile 'nope'; valid: "
            f"{', '.join(profile_names())}") in result.stderr.splitlines()
