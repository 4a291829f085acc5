"""The pipeline end to end, in temporary folders (never the user's results/):

- from finished runs (the hand-made logs of tests/data/runs): tables and figures come out
  of Snakemake with the numbers the logs were made with, and `--report` renders them;
- the smoke profile for real: mask examples, mask fit, training, a baseline, every table
  and figure kind, the report (of the tables after the main job, then `make report`'s),
  and its runs restored from their small files (`sd restore`) into a fresh folder;
  a few minutes on 2 idle cores (the timeout, a guard against hangs only, is
  SD_TEST_LONG_TIMEOUT: see tests/conftest.py).
"""
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml

from analysis import labels
from analysis.study import load_study
from sd.agent import rundir
from sd.cli import main as cli_main
from test_report import make_report_args

REPO = Path(__file__).resolve().parent.parent
SNAKEMAKE = Path(sys.executable).parent / "snakemake"
DATA_RUNS = Path(__file__).resolve().parent / "data" / "runs"


def snakemake(work, *args, timeout=600):
    result = subprocess.run([str(SNAKEMAKE), "-s", str(REPO / "Snakefile"), "-d", str(work), *args],
                            capture_output=True, text=True, timeout=timeout)
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-4000:]
    return result.stdout + result.stderr


@pytest.mark.slow
def test_tables_figures_and_report_from_finished_runs(tmp_path):
    methods = ["dreamer", "sd-gt"]
    tasks = ["dmc/cartpole-swingup", "dmc/reacher-easy"]
    study = tmp_path / "study.yaml"
    quick_run = yaml.safe_load((REPO / "configs/study/quick.yaml").read_text())["run"]
    study.write_text(yaml.safe_dump({
        "profile": "quick", "seeds": [0, 1],
        "run": {**quick_run, "steps": 19000},          # the logs' budget (tests/data/make_runs.py)
        "experiments": {"dmc": {"tasks": tasks, "methods": methods}},
        "tables": {"final": {"title": "From hand-made logs", "experiments": ["dmc"], "reference": True}},
        "figures": {"curves": {"kind": "curves", "experiments": ["dmc"]},
                    "pr": {"kind": "precision-recall", "experiments": ["dmc"],
                           "methods": ["sd-gt"], "tasks": ["dmc/cartpole-swingup"]}}}))
    work = tmp_path / "work"
    for task in tasks:
        for method in methods:
            for seed in (0, 1):
                rel = Path(task.replace("/", "-", 1)) / method / f"seed{seed}"
                shutil.copytree(DATA_RUNS / rel, work / "results/runs" / rel)
    plan = snakemake(work, "-n", "all", "--configfile", str(study))
    assert "rule train:" not in plan                       # the runs are finished
    snakemake(work, "-j2", "all", "--configfile", str(study))
    md = (work / "results/tables/final.md").read_text()
    # seeds 0 and 1 only: dreamer 100/200, sd-gt 700/800 on cartpole (no paper numbers)
    assert "| Cartpole Swingup | 150 ± 50 | **750 ± 50** |" in md
    assert "Budget (study profile quick)" in md
    assert len(pd.read_csv(work / "results/aggregate/runs.csv")) == 8
    assert (work / "results/figures/pr.pdf").is_file()
    snakemake(work, "--report", "results/report.html", "--configfile", str(study))
    report = (work / "results/report.html").read_text()
    assert "curves.png" in report and "final.html" in report


@pytest.mark.slow
@pytest.mark.runs_first
def test_smoke_profile_end_to_end(tmp_path, long_timeout):
    # the main job (`make tables`), the report of what it made, then `make report`: what the
    # tables do not need (the figures), then the report of every table and figure
    snakemake(tmp_path, "-j2", "tables", "--config", "profile=smoke", timeout=long_timeout)
    snakemake(tmp_path, "--report", "results/smoke/report-tables.html", "tables",
              "--config", "profile=smoke")
    snakemake(tmp_path, *make_report_args("smoke"), timeout=long_timeout)
    study = load_study({"profile": "smoke"})
    results = tmp_path / study.results
    assert study.results == "results/smoke"   # its own root: never mixed with quick's runs
    # every run folder holds the contract files
    for run in study.runs.values():
        folder = tmp_path / run.dir
        assert (folder / "done").is_file() and (folder / "eval.jsonl").is_file(), folder
        assert (folder / "config.yaml").is_file() and (folder / "provenance.json").is_file(), folder
    # every table has every configured task and method with finite numbers
    for name, spec in study.tables.items():
        frame = pd.read_csv(results / f"tables/{name}.csv")
        ours = frame[frame.source == "ours"]
        expected = {(t, m) for e in spec.experiments for t in study.experiments[e]["tasks"]
                    for m in study.experiments[e]["methods"]}
        assert set(zip(ours.task, ours.method)) == expected
        seeds = {(t, m): len(study.experiments[e].get("seeds", study.config["seeds"]))
                 for e in spec.experiments
                 for t in study.experiments[e]["tasks"] for m in study.experiments[e]["methods"]}
        assert [seeds[t, m] for t, m in zip(ours.task, ours.method)] == list(ours.n_seeds)
        assert ours["mean"].map(math.isfinite).all()
        # a standard error needs two seeds: one seed's cell says so by having none
        several = ours.n_seeds >= 2
        assert ours["sem"][several].map(math.isfinite).all() and ours["sem"][~several].isna().all()
        md = (results / f"tables/{name}.md").read_text()
        assert all(labels.method_label(m) in md for _, m in expected)
        assert "last 10% of evaluations" in md and "study profile smoke" in md
    assert "Mask sources vs ground truth" in (results / "tables/mask-quality.md").read_text()
    for name in study.figures:
        for ext in (".png", ".pdf"):
            assert (results / f"figures/{name}{ext}").stat().st_size > 1000
    assert len(pd.read_csv(results / "aggregate/runs.csv")) == len(study.runs)
    # finished means finished: nothing left to do, no half-written temp files
    assert "Nothing to be done" in snakemake(tmp_path, "-n", "all", "--config", "profile=smoke")
    assert not [p for p in results.rglob(".*tmp*") if p.is_file()]
    report = (results / "report.html").read_text()
    assert len(report) > 10_000 and "mask-quality.html" in report
    assert all(f"{n}.html" in report for n in study.tables)
    assert all(f"{n}.png" in report for n in study.figures)
    tables_only = (results / "report-tables.html").read_text()
    assert "final-dmc.html" in tables_only and "dmc-curves.png" not in tables_only

    # the committed small files of every run (docs/results/ keeps no more) restore into a
    # fresh folder that has the fitted mask models: Snakemake then trains and fits nothing,
    # and draws the same table from them
    committed, fresh = tmp_path / "committed", tmp_path / "fresh"
    for run in study.runs.values():
        rel = Path(run.dir).relative_to(Path(study.results) / "runs")
        (committed / rel).mkdir(parents=True)
        for name in rundir.SMALL_FILES:
            if (tmp_path / run.dir / name).exists():
                shutil.copy2(tmp_path / run.dir / name, committed / rel / name)
    shutil.copytree(results / "masks", fresh / study.results / "masks")
    assert cli_main(["restore", "--profile", "smoke", str(committed), "--root", str(fresh)]) == 0
    assert all((fresh / run.dir / "done").is_file() for run in study.runs.values())
    plan = snakemake(fresh, "-n", "all", "--config", "profile=smoke")
    assert not [r for r in ("rule train:", "rule baseline_", "rule fit_", "rule collect_") if r in plan], plan[-3000:]
    snakemake(fresh, "-j2", f"{study.results}/tables/final-dmc.csv", "--config", "profile=smoke")
    assert ((fresh / study.results / "tables/final-dmc.csv").read_text()
            == (results / "tables/final-dmc.csv").read_text())

    # a finished run survives a change of the study that reruns it (Snakemake keeps its
    # update() `done`): another config is refused in one line and `done` restored, a
    # resumable change is accepted as it is
    run = study.runs[("dmc/cartpole-swingup", "dreamer", 0)]
    kept = {name: (tmp_path / run.dir / name).read_bytes() for name in ("done", "eval.jsonl")}
    profile = yaml.safe_load((REPO / "configs/study/smoke.yaml").read_text())
    for name, change, refused in (("other", {"eval_episodes": 3}, True),
                                  ("resumable", {"set": {**profile["run"]["set"], "ckpt_every": 1000}}, False)):
        edited = tmp_path / f"{name}.yaml"
        edited.write_text(yaml.safe_dump({"profile": "smoke", "run": {**profile["run"], **change}}))
        args = [str(SNAKEMAKE), "-s", str(REPO / "Snakefile"), "-d", str(tmp_path), "-j1",
                f"{run.dir}/done", "--configfile", str(edited)]
        result = subprocess.run(args, capture_output=True, text=True, timeout=600)
        text = result.stdout + result.stderr
        assert "Params have changed" in text and (result.returncode != 0) == refused, text[-3000:]
        assert ("holds a finished run of another config (eval_episodes: 2 -> 3)" in text) == refused
        assert {n: (tmp_path / run.dir / n).read_bytes() for n in kept} == kept
    assert "Nothing to be done" in snakemake(tmp_path, "-n", f"{run.dir}/done", "--configfile", str(edited))
