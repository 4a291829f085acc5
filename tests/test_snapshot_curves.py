"""scripts/snapshot_curves.py draws runs that have not finished (no `done`) and copies their
small files (eval.jsonl, metrics.jsonl); nothing matching is a one-line error."""
import json
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SCRIPT = REPO / "scripts" / "snapshot_curves.py"
DATA_RUNS = REPO / "tests" / "data" / "runs"


def test_snapshot_of_unfinished_runs(tmp_path):
    runs = tmp_path / "runs"
    shutil.copytree(DATA_RUNS, runs)
    (runs / "dmc-cartpole-swingup" / "dreamer" / "seed0" / "done").unlink()   # still running
    (runs / "dmc-cartpole-swingup" / "dreamer" / "seed0" / "provenance.json").write_text('{"cpu": {}}')
    shutil.copytree(runs / "dmc-cartpole-swingup" / "dreamer" / "seed1",       # a kept copy: not a run
                    runs / "dmc-cartpole-swingup" / "dreamer" / "seed1-to-72k")
    out = tmp_path / "fig" / "curves"
    proc = subprocess.run([sys.executable, str(SCRIPT), "--runs", str(runs), "--task", "dmc/cartpole-swingup",
                           "--methods", "dreamer,sd-gt", "--reference", "dreamerv3", "--out", str(out),
                           "--copy-evals", str(tmp_path / "copies")], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert out.with_suffix(".png").read_bytes()[:4] == b"\x89PNG" and out.with_suffix(".pdf").exists()
    copied = sorted(p.relative_to(tmp_path / "copies").as_posix() for p in (tmp_path / "copies").rglob("eval.jsonl"))
    assert "dmc-cartpole-swingup/dreamer/seed0/eval.jsonl" in copied        # the unfinished run too
    assert not any("seed1-to-72k" in p for p in copied)
    assert all(p.startswith("dmc-cartpole-swingup/") and ("/dreamer/" in p or "/sd-gt/" in p) for p in copied)
    rows = [json.loads(line) for line in (tmp_path / "copies" / copied[0]).read_text().splitlines()]
    assert rows and "return_mean" in rows[0]
    metrics = tmp_path / "copies" / "dmc-cartpole-swingup" / "dreamer" / "seed0" / "metrics.jsonl"
    assert metrics.read_bytes() == (runs / "dmc-cartpole-swingup" / "dreamer" / "seed0" / "metrics.jsonl").read_bytes()
    assert (metrics.parent / "provenance.json").read_text() == '{"cpu": {}}'
    assert not (metrics.parent / "done").exists()            # a copy is not a run folder

    # the training-vs-test figure of the same runs; a method with no runs (misspelt here) is
    # left out with a warning, not silently
    tvt = subprocess.run([sys.executable, str(SCRIPT), "--runs", str(runs), "--task", "dmc/cartpole-swingup",
                          "--methods", "dreamer,sd-gt,sd-gtt", "--kind", "train-vs-test", "--out", str(out) + "-tvt"],
                         capture_output=True, text=True, timeout=300)
    assert tvt.returncode == 0, tvt.stderr
    assert "warning: no runs of sd-gtt (dmc/cartpole-swingup) with an eval.jsonl" in tvt.stderr
    assert "warning" not in proc.stderr
    assert Path(f"{out}-tvt.png").read_bytes()[:4] == b"\x89PNG"

    # the peer check so far, dreamer against sd-gt's seed range, up to a budget: its table
    check = subprocess.run([sys.executable, str(SCRIPT), "--runs", str(runs), "--task", "dmc/cartpole-swingup",
                            "--methods", "dreamer,sd-gt", "--out", str(out), "--peer-check", "dreamer,sd-gt",
                            "--budget", "19000"], capture_output=True, text=True, timeout=300)
    assert check.returncode == 0, check.stderr
    table = Path(f"{out}-peer-check.md").read_text()
    assert "## Cartpole Swingup: " in table and "first 33% of the budget (19,000 env steps)" in table
    assert "| 19,000 |" in table and "| 20,000 |" not in table
    for bad in ("dreamer,tia", "dreamer,dreamer", "dreamer"):
        wrong = subprocess.run([sys.executable, str(SCRIPT), "--runs", str(runs), "--task", "dmc/cartpole-swingup",
                                "--methods", "dreamer,sd-gt", "--out", str(out), "--peer-check", bad],
                               capture_output=True, text=True, timeout=300)
        assert wrong.returncode == 2 and "--peer-check" in wrong.stderr.strip().splitlines()[-1]

    none = subprocess.run([sys.executable, str(SCRIPT), "--runs", str(runs), "--task", "dmc/walker-run",
                           "--methods", "dreamer", "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert none.returncode == 2 and len(none.stderr.strip().splitlines()) == 1


def test_snapshot_table_of_runs_in_progress_read_up_to_a_budget(tmp_path):
    runs = tmp_path / "runs"
    shutil.copytree(DATA_RUNS, runs)
    (runs / "dmc-cartpole-swingup" / "dreamer" / "seed0" / "done").unlink()   # still running
    out = tmp_path / "curves"
    evals = [json.loads(line) for line in
             (runs / "dmc-cartpole-swingup" / "sd-gt" / "seed0" / "eval.jsonl").read_text().splitlines()]
    budget = int(evals[len(evals) // 2]["step"])
    kept = [r["return_mean"] for r in evals if int(r["step"]) <= budget]
    proc = subprocess.run([sys.executable, str(SCRIPT), "--runs", str(runs), "--task", "dmc/cartpole-swingup",
                           "--methods", "dreamer,sd-gt,tia", "--out", str(out), "--table",
                           "--budget", str(budget)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    table = Path(f"{out}-table.md").read_text()
    assert "| Task | Dreamer | SD^GT |" in table and "Cartpole" in table
    assert f"sd-gt seed 0: to {budget:,} ({len(kept)} evaluations)" in table   # nothing past the budget
    assert "dreamer seed 0: to" in table and f"read up to {budget:,} env steps" in table
    # the footnote names the runs that stop short of the budget, not the ones without `done`
    # (dreamer seed 0 here: a copy of a run that got there has none)
    assert f"every run to {budget:,} env steps" in table
    assert table.splitlines()[0] == "# Final test return, dmc/cartpole-swingup"   # not "in progress"
    for seed, done in ((1, False), (2, True)):        # stopped early; finished at a smaller budget
        run = runs / "dmc-cartpole-swingup" / "sd-gt" / f"seed{seed}"
        rows = (run / "eval.jsonl").read_text().splitlines()
        (run / "eval.jsonl").write_text("".join(r + "\n" for r in rows if json.loads(r)["step"] <= 5000))
        (run / "done").unlink(missing_ok=True)
        if done:
            (run / "done").write_text("")
    proc = subprocess.run([sys.executable, str(SCRIPT), "--runs", str(runs), "--task", "dmc/cartpole-swingup",
                           "--methods", "dreamer,sd-gt", "--out", str(out), "--table",
                           "--budget", str(budget)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    table = Path(f"{out}-table.md").read_text()
    assert (f"short of {budget:,} env steps: sd-gt seed 1 to 5,000, sd-gt seed 2 to 5,000 (finished)."
            in table.replace("\n", " ")), table
    assert table.splitlines()[0] == "# Final test return, dmc/cartpole-swingup (runs in progress)"
    assert "TIA" not in table.split("\n\n")[1]                                  # no runs: no column
    wrong = subprocess.run([sys.executable, str(SCRIPT), "--runs", str(runs), "--task", "dmc/cartpole-swingup",
                            "--methods", "dreamer", "--out", str(out), "--budget", "0"],
                           capture_output=True, text=True, timeout=300)
    assert wrong.returncode == 2 and "--budget 0" in wrong.stderr.strip().splitlines()[-1]


def test_snapshot_labels_an_offline_mask_model_unless_said_pretrained(tmp_path):
    # a SegFormer run is labelled (offline) unless --pretrained says its weights were the
    # pretrained ones, as the pipeline's tables read masks.weights
    runs = tmp_path / "runs"
    task_dir = runs / "dmc-cartpole-swingup"
    shutil.copytree(DATA_RUNS / "dmc-cartpole-swingup" / "sd-gt", task_dir / "sd-approx@segformer-1")
    tables = {}
    for pretrained in ([], ["--pretrained", "segformer"]):
        out = tmp_path / f"curves{len(pretrained)}"
        proc = subprocess.run([sys.executable, str(SCRIPT), "--runs", str(runs), "--task", "dmc/cartpole-swingup",
                               "--methods", "sd-approx@segformer-1", "--out", str(out), "--table", *pretrained],
                              capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr
        tables[bool(pretrained)] = Path(f"{out}-table.md").read_text()
    assert "(offline)" in tables[False] and "(offline)" not in tables[True]
    wrong = subprocess.run([sys.executable, str(SCRIPT), "--runs", str(runs), "--task", "dmc/cartpole-swingup",
                            "--methods", "sd-approx@segformer-1", "--out", str(tmp_path / "x"),
                            "--pretrained", "persam"], capture_output=True, text=True, timeout=300)
    assert wrong.returncode == 2 and "--pretrained persam" in wrong.stderr.strip().splitlines()[-1]


def test_budget_keeps_the_peer_evaluation_past_it_so_an_offset_grid_is_interpolated(tmp_path):
    runs = tmp_path / "runs"
    shutil.copytree(DATA_RUNS, runs)
    for seed in (runs / "dmc-cartpole-swingup" / "sd-gt").glob("seed*"):      # the "peer": off our grid
        rows = [json.loads(line) for line in (seed / "eval.jsonl").read_text().splitlines()]
        (seed / "eval.jsonl").write_text("".join(json.dumps({**r, "step": r["step"] + 500 * (r["step"] > 0)}) + "\n"
                                                 for r in rows))
    out = tmp_path / "curves"
    proc = subprocess.run([sys.executable, str(SCRIPT), "--runs", str(runs), "--task", "dmc/cartpole-swingup",
                           "--methods", "dreamer,sd-gt", "--out", str(out), "--peer-check", "dreamer,sd-gt",
                           "--budget", "19000"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    row = next(line for line in Path(f"{out}-peer-check.md").read_text().splitlines() if line.startswith("| 19,000 |"))
    assert "no peer" not in row and "(3)" in row.split("|")[3], row        # 18,500 and 19,500 both read


def test_snapshot_of_meta_world_success_rates(tmp_path):
    from tests.helpers import success_runs

    success_runs(tmp_path / "runs", {"dreamer": [0.25, 0.75], "sd-gt": [1.0, 1.0]})
    out = tmp_path / "success"
    proc = subprocess.run([sys.executable, str(SCRIPT), "--runs", str(tmp_path / "runs"),
                           "--task", "metaworld/coffee-button", "--methods", "dreamer,sd-gt",
                           "--score", "success", "--out", str(out), "--table", "--budget", "9000"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    table = Path(f"{out}-table.md").read_text()
    assert table.splitlines()[0] == "# Final test success rate, metaworld/coffee-button"
    # the last evaluation of each seed is its final 10%: dreamer (0.25 + 0.75) / 2, sd-gt 1
    assert "| 0.50 ± 0.25 | **1.00 ± 0.00** |" in table, table
    assert "Final success rate of a run" in table and Path(f"{out}.png").stat().st_size > 1000
    # a DMC task logs no success rate: one line
    wrong = subprocess.run([sys.executable, str(SCRIPT), "--runs", str(DATA_RUNS), "--task", "dmc/cartpole-swingup",
                            "--methods", "dreamer", "--score", "success", "--out", str(out)],
                           capture_output=True, text=True, timeout=300)
    assert wrong.returncode == 2 and len(wrong.stderr.strip().splitlines()) == 1, wrong.stderr
    assert "log no success rate" in wrong.stderr
