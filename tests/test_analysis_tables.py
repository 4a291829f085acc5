"""Tables (Markdown, LaTeX, CSV, HTML) and the aggregate CSVs from the hand-made run logs
of tests/data/runs, whose final returns are known exactly (tests/data/make_runs.py)."""
import math
from pathlib import Path

import pandas as pd
import pytest

from analysis import labels, pipeline, stats, tables
from analysis.aggregate import discover_runs, load_runs
from tests.helpers import success_runs

DATA_RUNS = Path(__file__).resolve().parent / "data" / "runs"
TASKS = ["dmc/cartpole-swingup", "dmc/reacher-easy"]
ANALYSIS = {"final_fraction": 0.1, "bootstrap_reps": 200, "confidence": 0.95, "seed": 0}


@pytest.fixture(scope="module")
def summary():
    data = load_runs(discover_runs(DATA_RUNS))
    return stats.summarize(stats.final_scores(data.evals, 0.1), reps=200)


def make(summary, methods, reference=False):
    return tables.build_table(summary, title="T", methods=methods, tasks=TASKS,
                              reference_columns=reference, notes=["a note"])


def test_cells_bold_and_missing(summary):
    table = make(summary, ["dreamer", "sd-gt", "sd-approx@persam-1", "no-sg@persam-1"])
    md = tables.to_markdown(table)
    lines = md.splitlines()
    cartpole = next(line for line in lines if line.startswith("| Cartpole Swingup |"))
    # mean +- SEM with the paper's rounding; the best mean of the row in bold
    assert cartpole == "| Cartpole Swingup | 200 ± 58 | **800 ± 58** | 650 ± 29 | – |"
    reacher = next(line for line in lines if line.startswith("| Reacher Easy |"))
    assert "70.0 ± 11.5" in reacher and "**910 ± 6**" in reacher
    assert "| 400 |" in reacher                    # one seed: no SEM
    # the IQM table: one seed gives no interval
    iqm = md.split("IQM [95% CI]")[1]
    assert "**800 [" in iqm and "| – |" in iqm
    assert "- a note" in md


def test_reference_columns_are_the_papers(summary):
    table = make(summary, ["sd-approx@persam-1", "naive-l2@persam-1"], reference=True)
    md = tables.to_markdown(table)
    header = md.splitlines()[2]
    assert "SD^PerSAM_1 (paper)" in header and "Naive L2 (PerSAM_1) (paper)" in header
    cartpole = next(line for line in md.splitlines() if line.startswith("| Cartpole Swingup |"))
    # ours: 650 +- 29 beats 525 +- 25; paper: 730 +- 75 beats 719 +- 62 (bold per group)
    assert cartpole == "| Cartpole Swingup | **650 ± 29** | 525 ± 25 | **730 ± 75** | 719 ± 62 |"
    assert any("numbers the paper reports" in n for n in table.notes)


def test_latex_and_csv(summary):
    table = make(summary, ["dreamer", "sd-gt"], reference=True)
    tex = tables.to_latex(table)
    assert r"\textbf{800 $\pm$ 58}" in tex and r"SD$^{\textrm{GT}}$" in tex
    assert tex.count(r"\begin{tabular}") == 2 and tex.count("{") == tex.count("}")
    frame = tables.to_frame(table)
    row = frame[(frame.task == "dmc/cartpole-swingup") & (frame.method == "sd-gt")].iloc[0]
    assert row["mean"] == pytest.approx(800) and row["sem"] == pytest.approx(100 / math.sqrt(3))
    assert bool(row["best"]) and row["n_seeds"] == 3 and row["source"] == "ours"
    assert set(frame.source) == {"ours"}         # no paper numbers for dreamer / sd-gt


def test_make_table_writes_every_format(tmp_path):
    params = {"runs": discover_runs(DATA_RUNS), "spec": {"title": "Ablation", "reference": True},
              "methods": ["sd-approx@persam-1", "naive-l2@persam-1"], "tasks": TASKS,
              "profile": "test", "description": "hand-made logs",
              "budget": ["abl: 19,000 env steps per run"], "analysis": ANALYSIS}
    out = {ext: tmp_path / f"t.{ext}" for ext in ("md", "tex", "csv", "html")}
    pipeline.make_table(params, out)
    md = out["md"].read_text()
    assert md.startswith("# Ablation")
    assert "last 10% of evaluations" in md and "study profile test" in md
    assert "abl: 19,000 env steps per run" in md
    assert "<b>650 ± 29</b>" in out["html"].read_text()
    frame = pd.read_csv(out["csv"])
    assert len(frame) == 2 * 2 + 2 * 2            # tasks x (ours + paper columns)
    assert not list(tmp_path.glob(".*tmp*"))      # no temp files left behind


def test_aggregate_csvs(tmp_path):
    out = {name: tmp_path / f"{name}.csv" for name in ("evals", "episodes", "metrics", "runs")}
    pipeline.make_aggregate(discover_runs(DATA_RUNS), ANALYSIS, out)
    runs = pd.read_csv(out["runs"])
    assert len(runs) == 29
    iou = runs.set_index(["task", "method", "seed"])["train_iou"]
    assert iou[("dmc/cartpole-swingup", "sd-gt", 0)] == 1.0          # GT masks
    assert iou[("dmc/cartpole-swingup", "sd-approx@persam-1", 1)] == pytest.approx(0.8)
    assert math.isnan(iou[("dmc/cartpole-swingup", "dreamer", 0)])   # no mask at all
    assert len(pd.read_csv(out["evals"])) == 29 * 20


def test_offline_segformer_is_labelled_as_such_unless_pretrained():
    # issue 5: the offline substitute is never passed off as the paper's pretrained model
    assert labels.method_label("sd-approx@segformer-5") == "SD^SegFormer_5 (offline)"
    assert labels.method_label("naive-l2@segformer-10") == "Naive L2 (SegFormer_10, offline)"
    assert "(offline)" in labels.method_label_tex("sd-approx@segformer-5")
    assert labels.method_label("sd-approx@persam-1") == "SD^PerSAM_1"   # PerSAM needs weights
    # a study with masks.weights.segformer set says so explicitly; nothing global changes
    assert labels.method_label("sd-approx@segformer-5", pretrained=("segformer",)) == "SD^SegFormer_5"
    assert labels.method_label_tex("sd-approx@segformer-5", ("segformer",)).endswith("$")
    assert labels.method_label("sd-approx@segformer-5") == "SD^SegFormer_5 (offline)"
    assert labels.offline_note(["sd-approx@segformer-5"], ("segformer",)) is None


def table_job(tmp_path, spec: dict, methods, runs=None, tasks=TASKS, budget="b"):
    """make_table's params for the hand-made runs (or `runs`) and its four output paths."""
    params = {"runs": discover_runs(DATA_RUNS) if runs is None else runs, "spec": spec,
              "methods": methods, "tasks": tasks, "profile": "test", "description": "hand-made logs",
              "budget": [budget], "analysis": ANALYSIS}
    return params, {ext: tmp_path / f"t.{ext}" for ext in ("md", "tex", "csv", "html")}


def test_table_of_an_offline_method_explains_the_mark(tmp_path):
    params, out = table_job(tmp_path, {"title": "T"}, ["sd-gt", "sd-approx@segformer-5"])
    pipeline.make_table(params, out)
    md = out["md"].read_text()
    assert "SD^SegFormer_5 (offline)" in md and labels.OFFLINE_NOTE in md
    pipeline.make_table({**params, "pretrained": ["segformer"]}, out)
    assert "(offline)" not in out["md"].read_text()


def test_a_baseline_on_the_v3_core_is_explained_under_the_table(summary):
    # the labels of baselines/repo say "(V3 backbone)"; the table says what that means, and
    # a table without such a column does not
    with_baseline = tables.to_markdown(make(summary, ["dreamer", "repo", "repo-star"]))
    assert "RePo (V3 backbone)" in with_baseline.splitlines()[2]
    assert "- " + tables.BACKBONE_NOTE in with_baseline
    assert tables.BACKBONE_NOTE not in tables.to_markdown(make(summary, ["dreamer", "sd-gt"]))


def test_each_seeds_final_return_is_listed(tmp_path):
    """The block under the IQM table lists every seed's final return (make_runs.FINAL)."""
    params, out = table_job(tmp_path, {"title": "Seeds"}, ["dreamer", "naive-l2@persam-1"],
                            budget="19,000 env steps")
    pipeline.make_table(params, out)
    seeds = out["md"].read_text().split(tables.SEEDS_HEADING)[1]
    assert "| Cartpole Swingup | 0: 100, 1: 200, 2: 300 | 0: 500, 1: 550 |" in seeds
    assert "| Reacher Easy | 0: 50.0, 1: 70.0, 2: 90.0 | 0: 300, 1: 500, 2: 700 |" in seeds
    assert "0: 500, 1: 550" in out["tex"].read_text().split("final return (seed: return)")[1]
    assert "<td>0: 500, 1: 550</td>" in out["html"].read_text().split("final return (seed: return)")[1]
    frame = pd.read_csv(out["csv"])
    row = frame[(frame.task == "dmc/cartpole-swingup") & (frame.method == "naive-l2@persam-1")].iloc[0]
    assert row["seed_finals"] == "0: 500.0; 1: 550.0"


def test_reference_mask_puts_the_papers_persam_numbers_beside_another_mask_model(summary):
    """Our runs on another mask model (here corrupt-drop0.1 stands in for segformer-5) get
    the paper's columns of the same methods on PerSAM-1, labelled as such."""
    methods = ["sd-approx@corrupt-drop0.1", "naive-l2@corrupt-drop0.1"]
    assert tables.paper_method("sd-approx@segformer-5", "persam-1") == "sd-approx@persam-1"
    assert tables.paper_method("sd-gt", "persam-1") == "sd-gt"
    table = tables.build_table(summary, title="T", methods=methods, tasks=TASKS, reference_columns=True,
                               reference_mask="persam-1")
    assert [(c.method, c.source) for c in table.columns] == [
        *[(m, "ours") for m in methods], ("sd-approx@persam-1", "paper"), ("naive-l2@persam-1", "paper")]
    cartpole = next(line for line in tables.to_markdown(table).splitlines()
                    if line.startswith("| Cartpole Swingup |"))
    # ours: 650 +- 10 and 580 +- 20; the paper's PerSAM-1 numbers: 730 +- 75, 719 +- 62
    assert cartpole == "| Cartpole Swingup | **650 ± 10** | 580 ± 20 | **730 ± 75** | 719 ± 62 |"
    assert any("for the same methods on persam-1" in n for n in table.notes)
    plain = tables.build_table(summary, title="T", methods=methods, tasks=TASKS, reference_columns=True)
    assert all(c.source == "ours" for c in plain.columns)     # no paper numbers for corrupt-drop


def test_a_success_rate_table_from_meta_world_runs(tmp_path):
    records = success_runs(tmp_path / "runs", {"dreamer": [0.25, 0.75], "sd-gt": [1.0, 1.0]})
    data = load_runs(records)
    assert sorted(data.evals.success_rate.dropna().unique()) == [0.0, 0.25, 0.75, 1.0]
    assert data.episodes.success.notna().all()
    params, out = table_job(tmp_path, {"title": "Success", "score": "success"}, ["dreamer", "sd-gt"],
                            runs=records, tasks=["metaworld/coffee-button"], budget="9,000 env steps")
    pipeline.make_table(params, out)
    md = out["md"].read_text()
    # final = the last evaluation (10% of 10): dreamer (0.25 + 0.75) / 2 = 0.50 +- 0.25
    assert "| MW Coffee Button | 0.50 ± 0.25 | **1.00 ± 0.00** |" in md
    assert "Final success rate of a run" in md and "at any of its steps" in md
    assert "0: 0.25, 1: 0.75" in md.split(tables.seeds_heading("success"))[1]
    assert "IQM [95% CI] of the final success rate over seeds:" in md and "final return" not in md
    # the same runs scored by return: 900 for everyone
    pipeline.make_table({**params, "spec": {"title": "Return"}}, out)
    assert "| MW Coffee Button | **900 ± 0** | **900 ± 0** |" in out["md"].read_text()


def test_a_success_table_of_runs_without_success_is_one_line(tmp_path):
    from sd.errors import UserError
    params, out = table_job(tmp_path, {"title": "Success", "score": "success"}, ["dreamer"])
    with pytest.raises(UserError, match="score 'success', but none of its runs logs a success_rate"):
        pipeline.make_table(params, out)


def test_mask_quality_lists_each_parts_recall_and_skips_sources_measured_before_it(tmp_path):
    from analysis import mask_quality
    base = {"spec": "segformer-10", "label": "", "name": "segformer-10", "n_examples": 10, "seed": 0,
            "frames": 200, "iou": 0.85, "precision": 0.9, "recall": 0.93, "frame_iou_p10": 0.8,
            "empty_pred_frac": 0.0, "fit_seconds": 279.0}
    new = {**base, "task": "metaworld/coffee-button",
           "part_recall": '{"arm": {"share": 0.0712, "recall": 0.951}, "button": {"share": 0.0009, '
                          '"recall": 0.412}, "mug": {"share": 0.0, "recall": null}}'}
    old = {**base, "task": "metaworld/drawer-close"}                      # a CSV from before the column
    paths = []
    for i, row in enumerate((new, old)):
        paths.append(tmp_path / f"{i}.csv")
        pd.DataFrame([row]).to_csv(paths[-1], index=False)
    out = {ext: tmp_path / f"mq.{ext}" for ext in ("md", "csv", "html")}
    mask_quality.write(mask_quality.load(paths), out, profile="metaworld-easy")
    md = out["md"].read_text()
    head, parts = md.split("## Recall by part")
    assert "| MW Coffee Button |" in head and "| MW Drawer Close |" in head     # both in the main table
    rows = [line for line in parts.splitlines() if line.startswith("| MW")]
    assert rows == ["| MW Coffee Button | segformer-10 | arm | 7.12% | 0.951 |",
                    "| MW Coffee Button | segformer-10 | button | 0.09% | 0.412 |",
                    "| MW Coffee Button | segformer-10 | mug | 0.00% | – |"]
    assert "<h3>Recall by part</h3>" in out["html"].read_text()
    assert "rerun their evaluation): MW Drawer Close segformer-10." in parts   # named, not dropped
    # no source measured by part: no second table at all
    mask_quality.write(mask_quality.load(paths[1:]), out, profile="metaworld-easy")
    assert "Recall by part" not in out["md"].read_text()
    # a cell that is not the JSON `sd masks eval` writes: one line naming the source
    from sd.errors import UserError
    pd.DataFrame([{**new, "part_recall": '{"arm": 0.9}'}]).to_csv(paths[0], index=False)
    with pytest.raises(UserError, match=r"mask quality of metaworld/coffee-button segformer-10: "
                                        r"part_recall '\{\"arm\": 0.9\}' is not the"):
        mask_quality.load(paths[:1]).pipe(mask_quality.write, out, profile="metaworld-easy")
