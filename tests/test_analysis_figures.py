"""Figures drawn from the hand-made run logs of tests/data/runs: the right panels, lines
and points, at the values the logs were made with; PNG + PDF written atomically."""
from pathlib import Path

import numpy as np
import pytest

from analysis import figures, labels, pipeline, reference
from analysis.aggregate import discover_runs, load_runs, training_iou

DATA_RUNS = Path(__file__).resolve().parent / "data" / "runs"
TASKS = ["dmc/cartpole-swingup", "dmc/reacher-easy"]
NOISE = ["sd-approx@corrupt-drop0.1", "sd-approx@corrupt-drop0.3",
         "naive-l2@corrupt-drop0.1", "naive-l2@corrupt-drop0.3", "sd-gt"]


@pytest.fixture(scope="module")
def data():
    return load_runs(discover_runs(DATA_RUNS))


def spec(kind, methods, tasks=TASKS):
    return figures.FigureSpec(kind=kind, title=kind, methods=methods, tasks=tasks,
                              run_dirs={(r["task"], r["method"], r["seed"]): r["dir"]
                                        for r in discover_runs(DATA_RUNS)})


def visible(fig):
    return [ax for ax in fig.axes if ax.get_visible()]


def legend_names(fig):
    return [t.get_text() for legend in fig.legends for t in legend.get_texts()]


def test_curves_one_panel_per_task_one_line_per_method(data):
    methods = ["dreamer", "sd-gt", "sd-approx@persam-1"]
    fig = figures.draw_curves(data, spec("curves", methods))
    axes = visible(fig)
    assert [ax.get_title() for ax in axes] == ["Cartpole Swingup", "Reacher Easy"]
    assert legend_names(fig) == [labels.method_label(m) for m in methods]
    # the mean curve of sd-gt on cartpole ends at the mean of 905, 805, 705 = 805
    ends = sorted(line.get_ydata()[-1] for line in axes[0].get_lines() if len(line.get_ydata()))
    assert pytest.approx(805.0) in ends


def test_iou_vs_return_places_means(data):
    fig = figures.draw_iou_vs_return(data, spec("iou-vs-return", ["sd-gt", "sd-approx@persam-1"]))
    ax = visible(fig)[0]
    points = {(round(float(line.get_xdata()[0]), 3), round(float(line.get_ydata()[0]), 3))
              for line in ax.get_lines() if len(line.get_xdata()) == 1}
    assert (1.0, 800.0) in points and (0.8, 650.0) in points


def test_noise_sweep_lines(data):
    fig = figures.draw_noise_sweep(data, spec("noise-sweep", NOISE, ["dmc/cartpole-swingup"]))
    ax = visible(fig)[0]
    lines = {tuple(np.round(np.asarray(line.get_ydata(), float), 3)) for line in ax.get_lines()
             if len(line.get_ydata()) == 2}
    assert (650.0, 600.0) in lines          # selective: finals 640/660, 580/620
    assert (580.0, 320.0) in lines          # naive: 560/600, 300/340
    assert "SD^GT (clean GT)" in legend_names(fig)
    assert "drop" in ax.get_xlabel()


def test_precision_recall_and_test_iou(data):
    methods = ["sd-approx@persam-1", "naive-l2@persam-1"]
    fig = figures.draw_precision_recall(data, spec("precision-recall", methods, ["dmc/cartpole-swingup"]))
    assert [ax.get_title() for ax in visible(fig)] == ["Cartpole Swingup: precision",
                                                        "Cartpole Swingup: recall"]
    assert "SD decoder (SD^PerSAM_1)" in legend_names(fig)
    fig = figures.draw_test_iou_vs_return(data, spec("test-iou-vs-return", methods))
    offsets = visible(fig)[0].collections[0].get_offsets()
    # final window = last 2 evaluations x 3 episodes x seeds; IoUs 0.75 / 0.8 / 0.85
    assert set(np.round(offsets[:, 0], 2)) == {0.75, 0.8, 0.85}


def test_training_iou(data):
    iou = training_iou(data).set_index(["task", "method", "seed"])["iou"]
    assert iou[("dmc/reacher-easy", "sd-gt", 2)] == 1.0
    assert iou[("dmc/cartpole-swingup", "naive-l2@corrupt-drop0.3", 0)] == pytest.approx(0.7)
    assert np.isnan(iou[("dmc/reacher-easy", "dreamer", 1)])


def test_corruption_level():
    assert figures.corruption_level("naive-l2@corrupt-drop0.3") == ("drop", 0.3)
    assert figures.corruption_level("sd-approx@persam-1") is None
    assert figures.corruption_level("sd-approx@corrupt-drop0.2+erode1") is None


@pytest.mark.parametrize("kind, methods", [
    ("curves", ["dreamer", "sd-gt"]), ("train-vs-test", ["dreamer", "sd-gt"]), ("qualitative", ["sd-gt", "sd-approx@persam-1"]),
    ("noise-sweep", NOISE)])
def test_make_figure_writes_png_and_pdf(tmp_path, kind, methods):
    params = {"runs": discover_runs(DATA_RUNS), "spec": {"kind": kind, "title": f"A {kind}"},
              "methods": methods, "tasks": TASKS, "profile": "test", "description": "",
              "budget": ["x: 19,000 env steps per run"], "analysis": {"final_fraction": 0.1}}
    pipeline.make_figure(params, str(tmp_path / kind))
    png, pdf = tmp_path / f"{kind}.png", tmp_path / f"{kind}.pdf"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and pdf.read_bytes()[:5] == b"%PDF-"
    import matplotlib.image
    height, width = matplotlib.image.imread(png).shape[:2]
    assert height > 200 and width > 300
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"{kind}.pdf", f"{kind}.png"]


def test_qualitative_shows_the_latest_frame_of_each_run(data):
    fig = figures.draw_qualitative(data, spec("qualitative", ["sd-gt", "sd-approx@persam-1"]))
    titles = [ax.get_title() for ax in fig.axes]
    assert titles[0] == "Cartpole Swingup - SD^GT (seed 0, step00019000)"
    assert len(titles) == 4


def test_curves_draw_the_official_reference_up_to_past_our_last_step(data):
    """reference: dreamerv3 adds the official DreamerV3 scores (5 seeds, binned every 30k
    env steps): the mean line and the min-max band, cut at the first bin past our last
    evaluation (19,000 steps here -> only the 30k bin)."""
    import json

    table = json.loads((reference.REFERENCE_DIR / "dreamerv3_dmcvision.json").read_text())
    seeds = table["tasks"]["dmc/cartpole-swingup"]
    assert len(seeds) == 5
    first = [curve["returns"][0] for curve in seeds.values()]
    assert [curve["steps"][0] for curve in seeds.values()] == [30000] * 5
    fig_spec = spec("curves", ["dreamer"], ["dmc/cartpole-swingup"])
    fig_spec.reference = "dreamerv3"
    fig = figures.draw_curves(data, fig_spec)
    ax = visible(fig)[0]
    ref = [line for line in ax.get_lines() if line.get_label().startswith("DreamerV3 official")]
    assert len(ref) == 1
    assert list(ref[0].get_xdata()) == [30000]
    assert ref[0].get_ydata()[0] == pytest.approx(np.mean(first))
    assert any(name.startswith("DreamerV3 official") for name in legend_names(fig))
    # a task the reference does not have gets no reference line
    fig_spec = spec("curves", ["dreamer"], ["dmc/cartpole-swingup"])
    assert reference.reference_curves("dreamerv3", "metaworld/door-open").empty


def test_curves_draw_several_references_each_within_twice_our_range(data):
    """reference: [dreamerv3, tdmpc2-pixels]: both drawn, each in its own colour. TD-MPC2's
    file counts agent steps (action repeat 2): here x is frames, 200k per 100k-step bin. Beside
    our 19k steps its first bin past them (200k) would stretch the axis 10x, so only its step
    0 is drawn; the DreamerV3 bin at 30k (< 2 x 19k) is. Beside a run to 120k, TD-MPC2's 0 and
    200k bins are drawn."""
    import dataclasses
    import json

    table = json.loads((reference.REFERENCE_DIR / "tdmpc2_pixels_dmc.json").read_text())
    cheetah = table["tasks"]["dmc/cheetah-run"]
    assert sorted(cheetah) == ["seed1", "seed2", "seed3"]
    assert cheetah["seed1"]["steps"][:3] == [0, 200_000, 400_000] and cheetah["seed1"]["returns"][1] == 300.5
    assert reference.reference_curves("tdmpc2-pixels", "dmc/cartpole-swingup").empty   # not in its set
    assert reference.reference_names(None) == () and reference.reference_names("dreamerv3") == ("dreamerv3",)

    fig_spec = spec("curves", ["dreamer"], ["dmc/cartpole-swingup"])
    fig_spec.reference = ["dreamerv3", "tdmpc2-pixels"]
    ax = visible(figures.draw_curves(data, fig_spec))[0]
    names = [line.get_label() for line in ax.get_lines()]
    assert sum(n.startswith("DreamerV3 official") for n in names) == 1
    assert not any(n.startswith("TD-MPC2 official") for n in names)     # no cartpole-swingup curves

    data_cheetah = dataclasses.replace(data, evals=data.evals.assign(task="dmc/cheetah-run"))
    fig_spec = spec("curves", ["dreamer"], ["dmc/cheetah-run"])
    fig_spec.reference = ["dreamerv3", "tdmpc2-pixels"]
    ax = visible(figures.draw_curves(data_cheetah, fig_spec))[0]
    lines = {line.get_label(): line for line in ax.get_lines()}
    tdmpc2 = next(line for label, line in lines.items() if label.startswith("TD-MPC2 official"))
    dreamer = next(line for label, line in lines.items() if label.startswith("DreamerV3 official"))
    assert list(tdmpc2.get_xdata()) == [0] and list(dreamer.get_xdata()) == [30000]

    longer = dataclasses.replace(data_cheetah, evals=data_cheetah.evals.assign(
        step=data_cheetah.evals.step * 120_000 // data_cheetah.evals.step.max()))
    ax = visible(figures.draw_curves(longer, fig_spec))[0]
    lines = {line.get_label(): line for line in ax.get_lines()}
    tdmpc2 = next(line for label, line in lines.items() if label.startswith("TD-MPC2 official"))
    dreamer = next(line for label, line in lines.items() if label.startswith("DreamerV3 official"))
    assert list(tdmpc2.get_xdata()) == [0, 200_000]
    assert list(tdmpc2.get_ydata()) == pytest.approx([(4.2 + 4.7 + 7.3) / 3, (300.5 + 242.7 + 315.9) / 3])
    assert list(dreamer.get_xdata()) == [30000, 60000, 90000, 120000] and tdmpc2.get_color() != dreamer.get_color()


def test_the_schema_names_every_reference():
    import yaml

    schema = yaml.safe_load((Path(__file__).resolve().parent.parent / "workflow" / "schemas"
                             / "study.schema.yaml").read_text())
    assert sorted(schema["$defs"]["reference_name"]["enum"]) == sorted(reference.REFERENCES)
    for file, label, colour in reference.REFERENCES.values():
        meta = __import__("json").loads((reference.REFERENCE_DIR / file).read_text())
        assert meta["source"] and "x = env steps" in meta["what"]


def _train_test_data(counted=True):
    """Two seeds of one distracted run: evaluations at 0, 1000, 2000; training episodes
    logged at 500 (1 episode, return 10), 1000 (2 more, mean 20), 1500 (none ended), 2000
    (1, 40) for seed 0, and twice those returns for seed 1. `episodes` counts episodes
    started (as the runs log it), `train/episodes` those that ended in the row; without it
    (counted=False: older logs) each row counts as one episode."""
    import pandas as pd

    from analysis.aggregate import Tidy

    evals, metrics = [], []
    for seed, scale in ((0, 1.0), (1, 2.0)):
        ids = {"task": "dmc/cheetah-run", "method": "dreamer", "seed": seed}
        evals += [{**ids, "step": s, "return_mean": r * scale}
                  for s, r in ((0, 5.0), (1000, 6.0), (2000, 7.0))]
        for step, started, ended, ret in ((500, 2, 1, 10.0), (1000, 4, 2, 20.0), (1500, 5, 0, None),
                                          (2000, 5, 1, 40.0)):
            row = {**ids, "step": step, "episodes": started}
            if ret is not None:
                row["train/return"] = ret * scale
                if counted:
                    row["train/episodes"] = ended
            metrics.append(row)
    return Tidy(pd.DataFrame(evals), pd.DataFrame(), pd.DataFrame(metrics))


def test_train_returns_at_evals_weights_the_episodes_of_each_interval():
    got = figures.train_returns_at_evals(_train_test_data()).set_index(["seed", "step"]).return_mean
    # nothing before the evaluation at 0; (10 x 1 + 20 x 2) / 3 up to 1000; then 40 alone
    assert got.to_dict() == pytest.approx({(0, 1000): 50 / 3, (0, 2000): 40.0,
                                           (1, 1000): 100 / 3, (1, 2000): 80.0})
    # older logs without train/episodes: one episode per row with a return
    old = figures.train_returns_at_evals(_train_test_data(counted=False)).set_index(["seed", "step"])
    assert old.return_mean.to_dict() == pytest.approx({(0, 1000): 15.0, (0, 2000): 40.0,
                                                       (1, 1000): 30.0, (1, 2000): 80.0})
    no_train = _train_test_data()
    no_train.metrics.drop(columns=["train/return", "train/episodes"], inplace=True)
    assert figures.train_returns_at_evals(no_train).empty


def test_train_vs_test_draws_a_solid_test_and_a_dashed_training_curve():
    fig = figures.draw_train_vs_test(_train_test_data(), spec("train-vs-test", ["dreamer"], ["dmc/cheetah-run"]))
    ax = visible(fig)[0]
    curves = {line.get_linestyle(): list(np.round(line.get_ydata(), 3))
              for line in ax.get_lines() if len(line.get_ydata()) > 1}
    assert curves["-"] == [7.5, 9.0, 10.5]                    # test: the mean over the 2 seeds
    assert curves["--"] == [25.0, 60.0]                       # training: (50/3 + 100/3) / 2, (40 + 80) / 2
    assert {"Dreamer", "test", "training"} <= set(legend_names(fig))


def test_palette_gives_every_method_its_own_colour_and_a_star_twin_the_lighter_shade():
    methods = ["dreamer", "sd-gt", "dreamer-star", "dreamerpro", "dreamerpro-star", "repo", "repo-star",
               "tia", "tia-star", "tdmpc2", "tdmpc2-star", "random"]      # 12 methods, 7 bases
    spec = figures.FigureSpec(kind="curves", title="t", methods=methods, tasks=["dmc/cheetah-run"])
    palette = figures._palette(spec)
    colours = [palette[spec.label(m)] for m in methods]
    assert len(set(colours)) == len(methods)                           # tab10 cycled would repeat
    tab10 = figures.sns.color_palette("tab10", n_colors=10)
    assert [palette[spec.label(m)] for m in ("dreamer", "sd-gt", "dreamerpro")] == tab10[:3]
    for base in ("dreamer", "dreamerpro", "tdmpc2"):                    # twin: same hue, lighter
        dark, light = np.array(palette[spec.label(base)]), np.array(palette[spec.label(base + "-star")])
        assert light.sum() > dark.sum() and np.argmax(light) == np.argmax(dark)
    # a clean-env method without its distracted twin in the figure keeps the full colour
    alone = figures.FigureSpec(kind="curves", title="t", methods=["dreamer-star", "dreamerv3-torch", "random"],
                               tasks=["dmc/cheetah-run"])
    assert figures._palette(alone)[alone.label("dreamer-star")] == tab10[0]


@pytest.mark.parametrize("profile", sorted(p.stem for p in (Path(__file__).resolve().parent.parent
                                                            / "configs" / "study").glob("*.yaml")))
def test_every_figure_of_every_profile_gives_its_methods_distinct_colours(profile):
    from analysis.study import load_study

    study = load_study({"profile": profile})
    for name, spec in study.figures.items():
        methods = study.output_methods(spec)
        fig = figures.FigureSpec(kind=spec.kind, title=name, methods=methods, tasks=["dmc/cheetah-run"])
        colours = list(figures._palette(fig).values())
        assert len(set(colours)) == len(colours) == len(set(map(fig.label, methods))), (profile, name)


def test_curves_of_success_rate(tmp_path):
    """`score: success` draws each method's mean test success rate (Meta-World)."""
    from tests.helpers import success_runs
    data = load_runs(success_runs(tmp_path, {"dreamer": [0.25, 0.75], "sd-gt": [1.0, 1.0]}))
    fig = figures.draw_curves(data, figures.FigureSpec(
        kind="curves", title="t", methods=["dreamer", "sd-gt"], tasks=["metaworld/coffee-button"],
        score="success"))
    ax = visible(fig)[0]
    assert ax.get_ylabel() == "test success rate"
    ends = sorted(line.get_ydata()[-1] for line in ax.get_lines() if len(line.get_ydata()))
    assert ends == [pytest.approx(0.5), pytest.approx(1.0)]
