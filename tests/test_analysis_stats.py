"""Aggregation and statistics on the hand-made run logs of tests/data/runs (see
tests/data/make_runs.py for how they were made and why the numbers below are exact)."""
import math
from pathlib import Path

import numpy as np
import pytest

from analysis import stats
from analysis.aggregate import discover_runs, load_run, load_runs
from sd.agent.rundir import RunLogError, read_jsonl

DATA_RUNS = Path(__file__).resolve().parent / "data" / "runs"


@pytest.fixture(scope="module")
def data():
    return load_runs(discover_runs(DATA_RUNS))


@pytest.fixture(scope="module")
def finals(data):
    return stats.final_scores(data.evals, 0.1)


def test_discover_maps_paths_back_to_names():
    records = discover_runs(DATA_RUNS)
    assert len(records) == 29
    keys = {(r["task"], r["method"], r["seed"]) for r in records}
    assert ("dmc/cartpole-swingup", "naive-l2@corrupt-drop0.3", 1) in keys
    assert ("dmc/reacher-easy", "sd-approx@persam-1", 0) in keys


def test_tidy_tables(data):
    evals = data.evals
    assert list(evals.columns[:3]) == ["task", "method", "seed"]
    assert len(evals) == 29 * 20            # the duplicated step is collapsed
    assert len(data.episodes) == 29 * 20 * 3
    assert data.metrics["mask/iou_fm"].dropna().between(0.69, 0.91).all()


def test_resumed_run_keeps_the_last_row_of_a_step(data):
    ev = data.evals
    row = ev[(ev.method == "dreamer") & (ev.seed == 0) & (ev.task == "dmc/cartpole-swingup")
             & (ev.step == 18000)]
    assert row["return_mean"].tolist() == [95.0]


@pytest.mark.parametrize("n, fraction, expected", [
    (20, 0.1, 2), (10, 0.1, 1), (30, 0.1, 3), (15, 0.1, 2), (1, 0.1, 1), (0, 0.1, 0), (7, 1.0, 7)])
def test_n_final(n, fraction, expected):
    assert stats.n_final(n, fraction) == expected


def test_final_scores_are_the_designed_values(finals):
    by_run = {(r.task, r.method, r.seed): r for r in finals.itertuples()}
    assert by_run[("dmc/cartpole-swingup", "dreamer", 0)].final == 100.0
    assert by_run[("dmc/cartpole-swingup", "dreamer", 2)].final == 300.0
    assert by_run[("dmc/reacher-easy", "naive-l2@persam-1", 2)].final == 700.0
    assert (finals.n_evals == 20).all() and (finals.n_final == 2).all()
    assert (finals.final_from_step == 18000).all() and (finals.last_step == 19000).all()


def test_summary_mean_sem_iqm(finals):
    summary = stats.summarize(finals, reps=300, confidence=0.95, seed=0)
    cell = {(r.task, r.method): r for r in summary.itertuples()}
    dreamer = cell[("dmc/cartpole-swingup", "dreamer")]
    assert dreamer.n_seeds == 3 and dreamer.mean == pytest.approx(200.0)
    assert dreamer.sem == pytest.approx(100 / math.sqrt(3))            # std 100 / sqrt(3)
    naive = cell[("dmc/reacher-easy", "naive-l2@persam-1")]
    assert naive.mean == pytest.approx(500.0) and naive.sem == pytest.approx(200 / math.sqrt(3))
    two = cell[("dmc/cartpole-swingup", "naive-l2@persam-1")]
    assert two.mean == pytest.approx(525.0) and two.sem == pytest.approx(25.0)
    # IQM of 3 seeds trims nothing (floor(0.25 * 3) = 0), so it is the mean; CI brackets it
    assert dreamer.iqm == pytest.approx(200.0)
    assert 100.0 <= dreamer.iqm_low <= dreamer.iqm <= dreamer.iqm_high <= 300.0
    single = cell[("dmc/reacher-easy", "sd-approx@persam-1")]
    assert single.n_seeds == 1 and single.mean == 400.0
    assert math.isnan(single.sem) and math.isnan(single.iqm)


def test_iqm_trims_and_is_reproducible():
    scores = [1.0, 2.0, 3.0, 10.0]
    a = stats.iqm_interval(scores, reps=200, confidence=0.95, seed=3)
    b = stats.iqm_interval(scores, reps=200, confidence=0.95, seed=3)
    assert a == b
    assert a[0] == pytest.approx(2.5)                 # mean of the middle two
    assert a[1] <= 2.5 <= a[2]
    state = np.random.get_state()[1].copy()
    stats.iqm_interval(scores, reps=50, confidence=0.9, seed=1)
    assert (np.random.get_state()[1] == state).all()  # the global RNG is put back


def test_malformed_logs_name_file_and_line(tmp_path):
    bad = tmp_path / "eval.jsonl"
    bad.write_text('{"step": 0, "return_mean": 1.0}\n{"step": 1, "retu\n')
    with pytest.raises(RunLogError, match=r"eval.jsonl:2: not JSON"):
        read_jsonl(bad)
    # a log still being written: its half-written last line is left out, an earlier bad one is not
    assert read_jsonl(bad, live=True) == [{"step": 0, "return_mean": 1.0}]
    bad.write_text('{"step": 0, "retu\n{"step": 1}\n')
    with pytest.raises(RunLogError, match=r"eval.jsonl:1: not JSON"):
        read_jsonl(bad, live=True)
    bad.write_text('{"step": 0}\n{"return_mean": 1.0}\n[1]\n')
    with pytest.raises(RunLogError, match=r"eval.jsonl:2: expected an object with 'step'"):
        read_jsonl(bad, need=("step",))
    with pytest.raises(RunLogError, match=r"eval.jsonl:3: expected an object$"):
        read_jsonl(bad)
    with pytest.raises(RunLogError, match="missing"):
        load_run({"task": "dmc/cheetah-run", "method": "dreamer", "seed": 0,
                  "dir": str(tmp_path / "nowhere")})


def test_a_run_is_read_up_to_its_study_budget(tmp_path, capsys):
    """A folder holding more than the study asked for (copied from a longer study, or
    extended later) is read up to the budget, so "final" is final at the budget."""
    (tmp_path / "eval.jsonl").write_text("".join(
        f'{{"step": {s}, "return_mean": {s / 100}, "returns": [{s / 100}]}}\n' for s in (0, 100, 200, 300)))
    (tmp_path / "metrics.jsonl").write_text("".join(f'{{"step": {s}, "loss/image": 1.0}}\n' for s in (100, 200, 300)))
    record = {"task": "dmc/cheetah-run", "method": "dreamer", "seed": 0, "dir": str(tmp_path)}
    assert load_run(record).evals["step"].tolist() == [0, 100, 200, 300]
    data = load_run({**record, "steps": 200, "eval_every": 100})
    assert data.evals["step"].tolist() == [0, 100, 200] and data.episodes["step"].max() == 200
    assert data.metrics["step"].tolist() == [100, 200]
    assert "1 evaluation(s) after the budget of 200 steps left out (up to step 300)" in capsys.readouterr().out
    # an evaluation a little past the budget is the budget's own (the peer's loop evaluates at
    # prefill + k * eval_every and stops at the first one at or past the budget)
    assert load_run({**record, "steps": 250, "eval_every": 100}).evals["step"].tolist() == [0, 100, 200, 300]
    assert load_run({**record, "steps": 190, "eval_every": 100}).evals["step"].tolist() == [0, 100, 200]
