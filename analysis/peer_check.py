"""The same-configuration check of a new implementation against a second one (issue 11's
peer check): at every evaluation of ours after the first part of the budget, is our mean
test return within the peer's seed range, above it, or below it?

    ours(s)      mean over our seeds of the test return at our evaluation step s (a seed
                 whose return is not finite is left out, as on the peer's side)
    peer range   min .. max over the peer's seeds of its test return at s, each seed
                 linearly interpolated between its own evaluations (the two codes evaluate
                 at different steps); a seed that has not evaluated on both sides of s
                 does not count at s
    compared     our steps after x budget < s <= budget (budget: the study's steps; by
                 default our last evaluation step, which it is for finished runs)
    status(s)    above (ours > max) | within (min <= ours <= max) | below (ours < min)
                 | no peer (no peer seed covers s) | no data (ours not finite) | not reached
                 (a last row at the budget when our runs have not evaluated there yet)
    verdict      fail if any compared step is below; else pass if every compared step has
                 the peer; else incomplete (the peer has not evaluated that far yet)
    training     the same for the training episodes' return (metrics.jsonl train/return)
                 over the stretch since our previous evaluation, each seed's mean: both
                 implementations sample their actions there, whatever their evaluations do

Rendered as a table kind of the study config (`kind: peer-check`, methods [ours, peer])
in Markdown, LaTeX, CSV and HTML, and by scripts/snapshot_curves.py --peer-check for a
study still running.
"""
from __future__ import annotations

import html
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from analysis import labels
from sd.agent import rundir

DEFAULT_AFTER = 1 / 3        # the "every evaluation after the first third"
TRAIN_KEY = "train/return"   # the training episodes' return in metrics.jsonl (both sides)
COLUMNS = ["task", "step", "ours_mean", "ours_seeds", "peer_min", "peer_max", "peer_seeds", "status",
           "train_ours", "train_peer_min", "train_peer_max", "train_status"]


def _status(mean: float, values: list[float]) -> tuple[float, float, str]:
    """(peer min, peer max, status); a non-finite number (a diverged run, an evaluation with
    no episodes) is no evidence either way: "no data" for ours, left out of the peer's range."""
    values = [v for v in values if np.isfinite(v)]
    if not np.isfinite(mean):
        return np.nan, np.nan, "no data"
    if not values:
        return np.nan, np.nan, "no peer"
    lo, hi = min(values), max(values)
    return lo, hi, "above" if mean > hi else "below" if mean < lo else "within"


def _window_means(metrics: pd.DataFrame, lo: int, hi: int) -> list[float]:
    """Per seed, the mean training return of the rows logged in (lo, hi]; a seed whose log
    has not reached hi does not count."""
    out = []
    for _, g in metrics.groupby("seed"):
        if g.step.max() < hi:
            continue
        window = g[(g.step > lo) & (g.step <= hi)][TRAIN_KEY].dropna()
        if len(window):
            out.append(float(window.mean()))
    return out


def compare(evals: pd.DataFrame, ours: str, peer: str, tasks, after: float = DEFAULT_AFTER,
            budget: int | None = None, metrics: pd.DataFrame | None = None) -> pd.DataFrame:
    """evals (tidy: task, method, seed, step, return_mean) -> one row per compared step.
    With `metrics` (tidy, with train/return), also the training episodes' return over the
    stretch since our previous evaluation: ours (mean over seeds) against the peer's seeds
    (train_*): both sample their actions there, whatever their evaluations do."""
    rows = []
    for task in tasks:
        mine = evals[(evals.task == task) & (evals.method == ours)]
        if mine.empty:
            continue
        last = int(mine.step.max()) if budget is None else budget
        theirs = [(g.step.to_numpy(float), g.return_mean.to_numpy(float))
                  for _, g in evals[(evals.task == task) & (evals.method == peer)].sort_values("step").groupby("seed")]
        train = {}
        if metrics is not None and TRAIN_KEY in metrics:
            train = {m: metrics[(metrics.task == task) & (metrics.method == m)] for m in (ours, peer)}
        steps = sorted(int(s) for s in mine.step.unique())
        for prev, step in zip([-1] + steps[:-1], steps):
            if step <= after * last or step > last:
                continue
            at = mine[(mine.step == step) & np.isfinite(mine.return_mean)]    # finite seeds only
            values = [v for v in (float(np.interp(step, s, r)) for s, r in theirs if s[0] <= step <= s[-1])
                      if np.isfinite(v)]
            mean = float(at.return_mean.mean()) if len(at) else np.nan
            lo, hi, status = _status(mean, values)
            row = {"task": task, "step": step, "ours_mean": mean, "ours_seeds": len(at),
                   "peer_min": lo, "peer_max": hi, "peer_seeds": len(values), "status": status,
                   "train_ours": np.nan, "train_peer_min": np.nan, "train_peer_max": np.nan,
                   "train_status": "no data"}
            own = _window_means(train[ours], prev, step) if train else []
            if own:
                row["train_ours"] = float(np.mean(own))
                t_lo, t_hi, t_status = _status(row["train_ours"], _window_means(train[peer], prev, step))
                row.update(train_peer_min=t_lo, train_peer_max=t_hi, train_status=t_status)
            rows.append(row)
        if steps[-1] < last:            # ours has not evaluated at the budget yet
            rows.append({"task": task, "step": last, "ours_mean": np.nan, "ours_seeds": 0,
                         "peer_min": np.nan, "peer_max": np.nan, "peer_seeds": 0,
                         "status": "not reached", "train_ours": np.nan, "train_peer_min": np.nan,
                         "train_peer_max": np.nan, "train_status": "not reached"})
    return pd.DataFrame(rows, columns=COLUMNS)


def verdict(rows: pd.DataFrame, column: str = "status") -> str:
    """pass | fail | incomplete (see the module docstring) for one task's rows; column
    train_status: the same for the training returns."""
    if (rows[column] == "below").any():
        return "fail"
    if rows.empty or rows[column].isin(["no peer", "no data", "not reached"]).any():
        return "incomplete"
    return "pass"


def eval_policy(run_dir) -> str:
    """How a run's evaluation acts: config.yaml's eval_policy (ours; the peer script records
    its peer's), or "unrecorded"."""
    try:
        config = yaml.safe_load((Path(run_dir) / rundir.CONFIG).read_text()) or {}
    except (OSError, yaml.YAMLError):
        return "unrecorded"
    return str(config.get("eval_policy", "unrecorded"))


def policy_note(runs, ours: str, peer: str) -> str:
    """One line: each side's evaluation policy, read from its run folders."""
    def policies(method):
        found = sorted({eval_policy(r["dir"]) for r in runs if r["method"] == method})
        return "/".join(found) or "no runs"
    return (f"Evaluation policy: {labels.method_label(ours)} {policies(ours)}, "
            f"{labels.method_label(peer)} {policies(peer)} (a sampled policy scores below its mode "
            f"on most DMC tasks; compare the training returns too).")


def criterion_note(after: float, budget: int | None = None) -> str:
    span = f"the budget ({budget:,} env steps)" if budget else "the budget (our last evaluation)"
    return (f"Peer check: at each of our evaluations after the first {after:.0%} of {span}, our "
            f"mean over seeds against the peer's seed range (min-max, each seed interpolated "
            f"linearly between its evaluations); pass when none is below the range and the peer "
            f"has evaluated at every one of them (else incomplete).")


def notes(runs, ours: str, peer: str, after: float, budget: int | None, *rest: str) -> list[str]:
    """The lines under a peer-check table (the pipeline's and snapshot_curves')."""
    return [criterion_note(after, budget), policy_note(runs, ours, peer), *rest]


def _num(x: float) -> str:
    return "–" if not np.isfinite(x) else f"{x:.1f}"


def _grid(rows: pd.DataFrame, ours: str, peer: str, label=labels.method_label):
    header = ["step", f"{label(ours)} (mean, seeds)", f"{label(peer)} (range, seeds)", "status",
              "training return since the previous evaluation: ours / peer range", "status"]
    body = [[f"{r.step:,}", f"{_num(r.ours_mean)} ({r.ours_seeds})",
             f"{_num(r.peer_min)}–{_num(r.peer_max)} ({r.peer_seeds})" if r.peer_seeds else "–",
             r.status, f"{_num(r.train_ours)} / " + (f"{_num(r.train_peer_min)}–{_num(r.train_peer_max)}"
                                                     if np.isfinite(r.train_peer_min) else "–"),
             r.train_status] for r in rows.itertuples(index=False)]
    return header, body


def _sections(rows: pd.DataFrame, ours: str, peer: str, tasks, label=labels.method_label):
    """Per task, what every format renders: (headline with the verdicts, header, body)."""
    for task in tasks:
        part = rows[rows.task == task]
        headline = (f"{labels.task_label(task)}: {verdict(part)} (training returns: "
                    f"{verdict(part, 'train_status')})")
        yield (headline, *_grid(part, ours, peer, label))


def to_markdown(rows: pd.DataFrame, *, title: str, ours: str, peer: str, tasks, notes=()) -> str:
    out = [f"# {title}", ""]
    for headline, header, body in _sections(rows, ours, peer, tasks):
        out += [f"## {headline}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        out += ["| " + " | ".join(line) + " |" for line in body] + [""]
    return "\n".join(out + [f"- {n}" for n in notes]) + "\n"


def to_latex(rows: pd.DataFrame, *, title: str, ours: str, peer: str, tasks, notes=()) -> str:
    out = [f"% {title}"]
    for headline, header, body in _sections(rows, ours, peer, tasks, labels.method_label_tex):
        header[4] = "training: ours / peer"
        out += [r"\begin{tabular}{rrrlrl}", r"\toprule",
                rf"\multicolumn{{6}}{{l}}{{{labels.tex_escape(headline)}}} \\",
                r"\midrule", " & ".join(header) + r" \\", r"\midrule"]
        out += [" & ".join(labels.tex_escape(c).replace("–", "--") for c in line) + r" \\" for line in body]
        out += [r"\bottomrule", r"\end{tabular}", ""]
    return "\n".join(out + [f"% {n}" for n in notes]) + "\n"


def to_html(rows: pd.DataFrame, *, title: str, ours: str, peer: str, tasks, notes=()) -> str:
    out = [f"<h1>{html.escape(title)}</h1>"]
    for headline, header, body in _sections(rows, ours, peer, tasks):
        out.append(f"<h2>{html.escape(headline)}</h2><table>")
        out.append("<tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in header) + "</tr>")
        out += ["<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in line) + "</tr>" for line in body]
        out.append("</table>")
    out += ["<ul>"] + [f"<li>{html.escape(n)}</li>" for n in notes] + ["</ul>"]
    return "\n".join(out) + "\n"


def summary(rows: pd.DataFrame, tasks) -> dict:
    """{task: {"verdict", "training" (the training returns' verdict), "compared", "below",
    "no_peer"}}, for scripts and the log."""
    return {t: {"verdict": verdict(p := rows[rows.task == t]), "training": verdict(p, "train_status"),
                "compared": int(len(p)),
                "below": int((p.status == "below").sum()), "no_peer": int((p.status == "no peer").sum())}
            for t in tasks}

