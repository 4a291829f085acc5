"""The paper's figures, drawn from the tidy run tables (seaborn on matplotlib's Agg).

Every `draw_<kind>` takes the tidy data of the figure's runs and a `FigureSpec` and
returns a matplotlib Figure; `render` saves it as PNG and PDF atomically. Kinds (the
`kind:` of a figure in the study config):

    curves              test return vs env steps, mean over seeds, SEM band; a panel per task
    train-vs-test       the same with the training episodes' return beside it (dashed): the
                        gap between the training videos and the held-out test videos
    iou-vs-return       training mask IoU (mask_FM vs GT; 1 for GT masks) vs final return
    precision-recall    precision and recall vs GT over training of the mask model (FM)
                        and of the SD RGB decoder, for [selective, naive] methods
    test-iou-vs-return  per-episode test IoU vs episode return over the final evaluations
    qualitative         the latest qualitative rows (qual/*.png) of each run
    noise-sweep         final return vs corruption level of corrupted-GT masks
"""
from __future__ import annotations

import math
import textwrap
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import seaborn as sns  # noqa: E402

from analysis import labels, reference, stats  # noqa: E402
from sd import atomic  # noqa: E402
from sd.methods import split_method, twin_base  # noqa: E402
from analysis.aggregate import Tidy, training_iou  # noqa: E402 (training_iou: iou-vs-return)

FORMATS = (".png", ".pdf")
PANEL = (3.6, 2.7)         # inches per panel
DPI = 150


@dataclass
class FigureSpec:
    kind: str
    title: str
    methods: list[str]                  # legend order
    tasks: list[str]                    # panel order
    final_fraction: float = 0.1
    footnote: str = ""                  # budget line(s), printed small under the figure
    run_dirs: dict | None = None        # (task, method, seed) -> run dir (qualitative)
    reference: str | list | tuple | None = None   # published curves drawn beside ours (curves):
                                        # a name of analysis.reference.REFERENCES or a list
    pretrained: tuple = ()              # mask models with pretrained weights (labels; the
                                        # rest of analysis.labels.OFFLINE_CAPABLE are offline)
    score: str = "return"               # curves: what is drawn, a key of stats.SCORES

    def label(self, method: str) -> str:
        return labels.method_label(method, self.pretrained)


def render(data: Tidy, spec: FigureSpec, out_stem) -> list[Path]:
    """Draw `spec.kind` and write out_stem.png and out_stem.pdf."""
    fig = DRAW[spec.kind](data, spec)
    if spec.footnote:
        # below the panels (bbox_inches="tight" grows the canvas to include it)
        width_chars = int(fig.get_figwidth() * 20)
        fig.text(0.01, -0.01, textwrap.fill(spec.footnote, width_chars), fontsize=6,
                 color="0.35", va="top", ha="left")
    outputs = []
    for ext in FORMATS:
        path = Path(f"{out_stem}{ext}")
        atomic.atomic_save_figure(fig, path, dpi=DPI, bbox_inches="tight")
        outputs.append(path)
    plt.close(fig)
    return outputs


# --- helpers ------------------------------------------------------------------------------

# Base colours past tab10's ten (the paper's DMC figures have 12 base methods): Dark2 hues
# unlike any of tab10's, then black.
_MORE_COLOURS = ("#1b9e77", "#e6ab02", "#7570b3", "#a6761d", "#66a61e", "#000000")


def _palette(spec: FigureSpec) -> dict:
    """A colour per method: tab10's colours (then _MORE_COLOURS) in the order the methods
    come, and a method's clean-env twin NAME-star, when NAME is in the figure too, a lighter
    shade of NAME's, so each pair reads as one method on two envs. Distinct up to 16 base
    methods."""
    from matplotlib.colors import to_rgb

    colours = list(sns.color_palette("tab10", n_colors=10)) + [to_rgb(c) for c in _MORE_COLOURS]
    methods = set(spec.methods)

    def twin_of(m: str) -> str | None:
        base = twin_base(m)
        return base if base in methods else None

    bases = list(dict.fromkeys(twin_of(m) or m for m in spec.methods))
    palette = {}
    for m in spec.methods:
        colour = colours[bases.index(twin_of(m) or m) % len(colours)]
        if twin_of(m):
            colour = tuple(1 - 0.6 * (1 - c) for c in colour)     # 40% of the way to white
        palette[spec.label(m)] = colour
    return palette


def _with_labels(frame: pd.DataFrame, spec: FigureSpec) -> pd.DataFrame:
    frame = frame[frame["method"].isin(spec.methods) & frame["task"].isin(spec.tasks)].copy()
    frame["Method"] = frame["method"].map(spec.label)
    frame["Task"] = frame["task"].map(labels.task_label)
    return frame


def _panels(n: int, *, ncols: int = 3, sharey=False):
    ncols = max(1, min(ncols, n))
    nrows = math.ceil(n / ncols) if n else 1
    scale = 1.6 if n == 1 else 1.0      # a lone panel beside a legend of ~10 methods: larger
    fig, axes = plt.subplots(nrows, ncols, figsize=(PANEL[0] * ncols * scale, PANEL[1] * nrows * scale),
                             squeeze=False, sharey=sharey)
    flat = list(axes.flat)
    for ax in flat[n:]:
        ax.set_visible(False)
    return fig, flat


def _no_data(ax, what: str) -> None:
    ax.text(0.5, 0.5, f"no {what} in these runs", ha="center", va="center",
            transform=ax.transAxes, color="0.4")
    ax.set_xticks([])
    ax.set_yticks([])


def _legend(fig, axes) -> None:
    handles, names = {}, []
    for ax in axes:
        for h, name in zip(*ax.get_legend_handles_labels()):
            if name not in handles:
                handles[name] = h
                names.append(name)
        if ax.get_legend():
            ax.get_legend().remove()
    if names:
        # right of the panels: stays readable with the nine methods of the DMC study
        fig.legend([handles[n] for n in names], names, loc="center left",
                   bbox_to_anchor=(1.0, 0.5), frameon=False, fontsize=9)


def _finish(fig, axes, spec: FigureSpec):
    fig.suptitle(spec.title, fontsize=11)
    fig.tight_layout()
    _legend(fig, axes)
    return fig


def _run_means(frame: pd.DataFrame, value: str) -> pd.DataFrame:
    """Per (task, method): mean and SEM over runs of `value`."""
    rows = []
    for (task, method), group in frame.groupby(["task", "method"], sort=False):
        mean, sem = stats.mean_sem(group[value].dropna())
        rows.append({"task": task, "method": method, "mean": mean, "sem": sem})
    return pd.DataFrame(rows, columns=["task", "method", "mean", "sem"])


# --- kinds --------------------------------------------------------------------------------

def _return_curves(frame: pd.DataFrame, spec: FigureSpec, *, ylabel: str, style=None,
                   style_order=None, references: bool = False, y: str = "return_mean"):
    """A panel per task: `y` (return_mean) vs env steps, a curve per method (mean over seeds,
    SEM band); `style` names a column that splits each method's curve by line style."""
    frame = _with_labels(frame, spec)
    palette = _palette(spec)
    fig, axes = _panels(len(spec.tasks))
    for ax, task in zip(axes, spec.tasks):
        sel = frame[frame.task == task]
        if sel.empty:
            _no_data(ax, "evaluations")
        else:
            hue_order = [spec.label(m) for m in spec.methods if m in set(sel.method)]
            sns.lineplot(data=sel, x="step", y=y, hue="Method", hue_order=hue_order,
                         style=style, style_order=style_order, palette=palette,
                         errorbar="se", ax=ax, linewidth=1.5)
            ax.set_xlabel("env steps")
            ax.set_ylabel(ylabel)
            for name in reference.reference_names(spec.reference) if references else ():
                _reference_curves(ax, name, task, float(sel.step.max()))
        ax.set_title(labels.task_label(task), fontsize=10)
    return _finish(fig, axes, spec)


def draw_curves(data: Tidy, spec: FigureSpec):
    if spec.score == "success":     # Meta-World: no published success curves to draw beside
        return _return_curves(data.evals, spec, ylabel="test success rate", y="success_rate")
    return _return_curves(data.evals, spec, ylabel="test return", references=True)


def train_returns_at_evals(data: Tidy) -> pd.DataFrame:
    """Per run and evaluation step: the mean return of the training episodes that ended
    since the run's previous evaluation. metrics.jsonl's `train/return` is the mean over the
    episodes that ended in its row, `train/episodes` their number (logged since session 13;
    rows of older runs and of the peer's converted logs count as one episode each). The
    evaluation at step 0 has none. These episodes were played by the policies of the whole
    interval, the evaluation's by the policy at its end, so the training curve lags the
    test one by up to one interval."""
    columns = ["task", "method", "seed", "step", "return_mean"]
    metrics = data.metrics
    if metrics.empty or "train/return" not in metrics:
        return pd.DataFrame(columns=columns)
    rows = []
    for (task, method, seed), evals in data.evals.groupby(["task", "method", "seed"], sort=False):
        run = metrics[(metrics.task == task) & (metrics.method == method) & (metrics.seed == seed)
                      & metrics["train/return"].notna()].sort_values("step")
        counts = run["train/episodes"] if "train/episodes" in run else None
        weights = counts if counts is not None and counts.notna().all() else pd.Series(1.0, index=run.index)
        previous = -math.inf
        for step in sorted(evals.step.unique()):
            window = (run.step > previous) & (run.step <= step)
            if window.any() and weights[window].sum() > 0:
                value = float(np.average(run.loc[window, "train/return"], weights=weights[window]))
                rows.append({"task": task, "method": method, "seed": seed, "step": step,
                             "return_mean": value})
            previous = step
    return pd.DataFrame(rows, columns=columns)


def draw_train_vs_test(data: Tidy, spec: FigureSpec):
    """Per task: each method's test return (solid; held-out videos in a distracted env) and
    its training episodes' return (dashed; the training videos), mean over seeds with SEM
    bands. A method that learns its training backgrounds rather than the task shows a
    dashed curve above its solid one; on the clean env (NAME-star) the two differ only by
    the lag of train_returns_at_evals."""
    test = data.evals[["task", "method", "seed", "step", "return_mean"]].assign(episodes="test")
    train = train_returns_at_evals(data).assign(episodes="training")
    return _return_curves(pd.concat([test, train], ignore_index=True), spec, ylabel="return",
                          style="episodes", style_order=["test", "training"])


def _reference_curves(ax, name: str, task: str, last_step: float) -> None:
    """Mean and min-max band of the reference's seeds, up to its first point past our last
    evaluation (references are binned coarsely: DreamerV3's scores every 30k env steps,
    TD-MPC2's every 200k)."""
    curves = reference.reference_curves(name, task)
    if curves.empty:
        return
    steps = np.sort(curves.step.unique())
    past = steps[steps >= last_step]
    # the first bin past our last evaluation, unless it would stretch the axis past twice
    # our range (TD-MPC2's 200k bins beside an 80k study): then the bins up to it only
    stop = past[0] if len(past) and past[0] <= 2 * last_step else last_step
    sel = curves[curves.step <= stop].groupby("step")["return"]
    if not len(sel):
        return
    lo, hi, mean = sel.min(), sel.max(), sel.mean()
    _, label, colour = reference.REFERENCES[name]
    ax.fill_between(mean.index, lo.values, hi.values, color=colour, alpha=0.15, linewidth=0)
    ax.plot(mean.index, mean.values, color=colour, linestyle="--", linewidth=1.2,
            marker="o", markersize=3, label=label)


def draw_iou_vs_return(data: Tidy, spec: FigureSpec):
    finals = stats.final_scores(data.evals, spec.final_fraction)
    runs = finals.merge(training_iou(data), on=["task", "method", "seed"])
    runs = _with_labels(runs, spec)
    palette = _palette(spec)
    fig, axes = _panels(len(spec.tasks))
    for ax, task in zip(axes, spec.tasks):
        sel = runs[(runs.task == task) & runs.iou.notna()]
        if sel.empty:
            _no_data(ax, "mask IoU")
        for method in spec.methods:
            pts = sel[sel.method == method]
            if pts.empty:
                continue
            colour = palette[spec.label(method)]
            ax.scatter(pts.iou, pts.final, color=colour, alpha=0.35, s=14)
            x, xe = stats.mean_sem(pts.iou)
            y, ye = stats.mean_sem(pts.final)
            ax.errorbar(x, y, xerr=None if math.isnan(xe) else xe, yerr=None if math.isnan(ye) else ye,
                        fmt="o", color=colour, capsize=3, label=spec.label(method))
        ax.set_title(labels.task_label(task), fontsize=10)
        ax.set_xlabel("training IoU (mask vs GT)")
        ax.set_ylabel("final test return")
    return _finish(fig, axes, spec)


def draw_precision_recall(data: Tidy, spec: FigureSpec):
    """Rows: tasks; columns: precision, recall. Dashed: the mask model's masks (FM);
    solid: the SD RGB decoder's prediction binarised, per method."""
    metrics = _with_labels(data.metrics, spec)
    palette = _palette(spec)
    ncols = 2
    fig, axes = plt.subplots(len(spec.tasks), ncols, figsize=(PANEL[0] * ncols, PANEL[1] * len(spec.tasks)),
                             squeeze=False)
    for row, task in zip(axes, spec.tasks):
        for ax, stat in zip(row, ("precision", "recall")):
            sel = metrics[metrics.task == task]
            drawn = False
            for method in spec.methods:
                runs = sel[sel.method == method]
                label = spec.label(method)
                for source, style, name in (("fm", "--", "mask model"), ("dec", "-", "SD decoder")):
                    col = f"mask/{stat}_{source}"
                    if col not in runs or runs[col].isna().all():
                        continue
                    sns.lineplot(data=runs, x="step", y=col, errorbar="se", ax=ax,
                                 color=palette[label], linestyle=style, label=f"{name} ({label})")
                    drawn = True
            if not drawn:
                _no_data(ax, f"{stat} metrics")
            ax.set_title(f"{labels.task_label(task)}: {stat}", fontsize=10)
            ax.set_xlabel("env steps")
            ax.set_ylabel(f"{stat} vs GT")
    flat = list(axes.flat)
    return _finish(fig, flat, spec)


def draw_test_iou_vs_return(data: Tidy, spec: FigureSpec):
    """Episodes of each run's final evaluations (the same window as the tables)."""
    finals = stats.final_scores(data.evals, spec.final_fraction)
    episodes = data.episodes.merge(finals[["task", "method", "seed", "final_from_step"]],
                                   on=["task", "method", "seed"])
    episodes = episodes[episodes.step >= episodes.final_from_step]
    episodes = _with_labels(episodes, spec)
    palette = _palette(spec)
    fig, axes = _panels(len(spec.tasks))
    for ax, task in zip(axes, spec.tasks):
        sel = episodes[(episodes.task == task) & episodes.iou.notna()]
        if sel.empty:
            _no_data(ax, "per-episode test IoU")
        else:
            hue_order = [spec.label(m) for m in spec.methods if m in set(sel.method)]
            sns.scatterplot(data=sel, x="iou", y="return", hue="Method", hue_order=hue_order,
                            palette=palette, ax=ax, s=16, alpha=0.7, linewidth=0)
            ax.set_xlabel("episodic IoU (mask model vs GT)")
            ax.set_ylabel("episode return")
        ax.set_title(labels.task_label(task), fontsize=10)
    return _finish(fig, axes, spec)


def draw_qualitative(data: Tidy, spec: FigureSpec):
    """One image per (task, method): the latest qual/*.png of its lowest seed."""
    images = []
    for task in spec.tasks:
        for method in spec.methods:
            seeds = sorted(s for (t, m, s) in (spec.run_dirs or {}) if t == task and m == method)
            for seed in seeds:
                pngs = sorted(Path(spec.run_dirs[(task, method, seed)]).glob("qual/*.png"))
                if pngs:
                    images.append((f"{labels.task_label(task)} - {spec.label(method)} "
                                   f"(seed {seed}, {pngs[-1].stem})", plt.imread(pngs[-1])))
                    break
    if not images:
        fig, ax = plt.subplots(figsize=(6, 1.5))
        _no_data(ax, "qualitative frames (qual/*.png)")
        fig.suptitle(spec.title, fontsize=11)
        return fig
    # Drawn at the dump's own pixel size (row labels are small bitmap text that any
    # downscaling makes unreadable), capped at 16 inches wide.
    width = min(16.0, max(img.shape[1] for _, img in images) / DPI)
    heights = [width * img.shape[0] / img.shape[1] + 0.35 for _, img in images]
    fig, axes = plt.subplots(len(images), 1, figsize=(width, sum(heights) + 0.4), squeeze=False,
                             gridspec_kw={"height_ratios": heights})
    for ax, (title, img) in zip(axes[:, 0], images):
        ax.imshow(img, interpolation="nearest")
        ax.set_title(title, fontsize=9)
        ax.axis("off")
    fig.suptitle(spec.title, fontsize=11)
    fig.tight_layout()
    return fig


def corruption_level(method: str) -> tuple[str, float] | None:
    """`naive-l2@corrupt-drop0.3` -> ("drop", 0.3); None for other methods or multi-op specs."""
    spec = split_method(method)[1] or ""
    if not spec.startswith("corrupt-"):
        return None
    from sd.masks import parse_spec
    ops = parse_spec(spec).corruptions
    return (ops[0][0], float(ops[0][1])) if len(ops) == 1 else None


def draw_noise_sweep(data: Tidy, spec: FigureSpec):
    """x: corruption level; one line per base method (selective = sd-approx, naive =
    naive-l2, ...); runs on GT masks drawn as a dashed reference line."""
    finals = _with_labels(stats.final_scores(data.evals, spec.final_fraction), spec)
    rows = []
    for method in spec.methods:
        level = corruption_level(method)
        if level:
            base, _ = split_method(method)
            rows.append({"method": method, "base": base, "op": level[0], "level": level[1]})
    sweep = pd.DataFrame(rows, columns=["method", "base", "op", "level"])
    bases = list(dict.fromkeys(sweep.base))
    palette = dict(zip(bases, sns.color_palette("tab10", n_colors=max(10, len(bases)))))
    fig, axes = _panels(len(spec.tasks))
    for ax, task in zip(axes, spec.tasks):
        sel = finals[finals.task == task].merge(sweep, on="method")
        if sel.empty:
            _no_data(ax, "corrupted-mask runs")
        for base in bases:
            means = _run_means(sel[sel.base == base], "final").merge(sweep, on="method")
            means = means.sort_values("level")
            if means.empty:
                continue
            name = {"sd-approx": "selective L2 (SD)", "naive-l2": "naive L2"}.get(base, spec.label(base))
            ax.errorbar(means.level, means["mean"], yerr=means["sem"].fillna(0), marker="o",
                        capsize=3, color=palette[base], label=name)
        for method in spec.methods:
            if labels.mask_source(method) == "gt":
                y, _ = stats.mean_sem(finals[(finals.task == task) & (finals.method == method)].final)
                if not math.isnan(y):
                    ax.axhline(y, linestyle="--", color="0.4", linewidth=1,
                               label=f"{spec.label(method)} (clean GT)")
        ops = sorted(set(sweep.op))
        ax.set_xlabel(f"corruption level ({', '.join(ops)})" if ops else "corruption level")
        ax.set_ylabel("final test return")
        ax.set_title(labels.task_label(task), fontsize=10)
    return _finish(fig, axes, spec)


DRAW = {
    "curves": draw_curves,
    "train-vs-test": draw_train_vs_test,
    "iou-vs-return": draw_iou_vs_return,
    "precision-recall": draw_precision_recall,
    "test-iou-vs-return": draw_test_iou_vs_return,
    "qualitative": draw_qualitative,
    "noise-sweep": draw_noise_sweep,
}
