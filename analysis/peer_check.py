"""The same-configuration check of a new implementation against a second one (issue 11's
peer check): at every evaluation of ours after the first part of the budget, is our mean
test return within the peer's seed range, above it, or below it?

    ours(s)      mean over our seeds of the test return at our evaluation step s
    peer range   min .. max over the peer's seeds of its test return at s, each seed
                 linearly interpolated between its own evaluations (the two codes evaluate
                 at different steps); a seed that has not evaluated on both sides of s
                 does not count at s
    compared     our steps after x budget < s <= budget (budget: the study's steps; by
                 default our last evaluation step, which it is for finished runs)
    status(s)    above (ours > max) | within (min <= ours <= max) | below (ours < min)
                 | no peer (no peer seed covers s)
    verdict      fail if any compared step is below; else pass if every compared step has
                 the peer; else incomplete (the peer has not evaluated that far yet)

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

DEFAULT_AFTER = 1 / 3        # the "every evaluation after the first third"
COLUMNS = ["task", "step", "ours_mean", "ours_seeds", "peer_min", "peer_max", "peer_seeds", "status"]


def compare(evals: pd.DataFrame, ours: str, peer: str, tasks, after: float = DEFAULT_AFTER,
            budget: int | None = None) -> pd.DataFrame:
    """evals (tidy: task, method, seed, step, return_mean) -> one row per compared step."""
    rows = []
    for task in tasks:
        mine = evals[(evals.task == task) & (evals.method == ours)]
        if mine.empty:
            continue
        last = int(mine.step.max()) if budget is None else budget
        theirs = [(g.step.to_numpy(float), g.return_mean.to_numpy(float))
                  for _, g in evals[(evals.task == task) & (evals.method == peer)].sort_values("step").groupby("seed")]
        for step, at in mine.groupby("step"):
            if step <= after * last or step > last:
                continue
            values = [float(np.interp(step, s, r)) for s, r in theirs if s[0] <= step <= s[-1]]
            mean = float(at.return_mean.mean())
            lo, hi = (min(values), max(values)) if values else (np.nan, np.nan)
            status = ("no peer" if not values else "above" if mean > hi
                      else "below" if mean < lo else "within")
            rows.append({"task": task, "step": int(step), "ours_mean": mean, "ours_seeds": len(at),
                         "peer_min": lo, "peer_max": hi, "peer_seeds": len(values), "status": status})
    return pd.DataFrame(rows, columns=COLUMNS)


def verdict(rows: pd.DataFrame) -> str:
    """pass | fail | incomplete (see the module docstring) for one task's rows."""
    if (rows.status == "below").any():
        return "fail"
    if rows.empty or (rows.status == "no peer").any():
        return "incomplete"
    return "pass"


def eval_policy(run_dir) -> str:
    """How a run's evaluation acts: config.yaml's eval_policy (ours; the peer script records
    its peer's), or "unrecorded"."""
    try:
        config = yaml.safe_load((Path(run_dir) / "config.yaml").read_text()) or {}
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


def criterion_note(after: float) -> str:
    return (f"Peer check: at each of our evaluations after the first {after:.0%} of the budget, our "
            f"mean over seeds against the peer's seed range (min-max, each seed interpolated "
            f"linearly between its evaluations); pass when none is below the range.")


def _num(x: float) -> str:
    return "–" if not np.isfinite(x) else f"{x:.1f}"


def _grid(rows: pd.DataFrame, ours: str, peer: str):
    header = ["step", f"{labels.method_label(ours)} (mean, seeds)",
              f"{labels.method_label(peer)} (range, seeds)", "status"]
    body = [[f"{r.step:,}", f"{r.ours_mean:.1f} ({r.ours_seeds})",
             f"{_num(r.peer_min)}–{_num(r.peer_max)} ({r.peer_seeds})" if r.peer_seeds else "–",
             r.status] for r in rows.itertuples(index=False)]
    return header, body


def to_markdown(rows: pd.DataFrame, *, title: str, ours: str, peer: str, tasks, notes=()) -> str:
    out = [f"# {title}", ""]
    for task in tasks:
        part = rows[rows.task == task]
        header, body = _grid(part, ours, peer)
        out += [f"## {labels.task_label(task)}: {verdict(part)}", "",
                "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        out += ["| " + " | ".join(line) + " |" for line in body] + [""]
    return "\n".join(out + [f"- {n}" for n in notes]) + "\n"


def to_latex(rows: pd.DataFrame, *, title: str, ours: str, peer: str, tasks, notes=()) -> str:
    out = [f"% {title}"]
    for task in tasks:
        part = rows[rows.task == task]
        header, body = _grid(part, ours, peer)
        header[1:3] = [f"{labels.method_label_tex(ours)} (mean, seeds)", f"{labels.method_label_tex(peer)} (range, seeds)"]
        out += [r"\begin{tabular}{rrrl}", r"\toprule",
                rf"\multicolumn{{4}}{{l}}{{{labels.tex_escape(labels.task_label(task))}: {verdict(part)}}} \\",
                r"\midrule", " & ".join(header) + r" \\", r"\midrule"]
        out += [" & ".join(labels.tex_escape(c).replace("–", "--") for c in line) + r" \\" for line in body]
        out += [r"\bottomrule", r"\end{tabular}", ""]
    return "\n".join(out + [f"% {n}" for n in notes]) + "\n"


def to_html(rows: pd.DataFrame, *, title: str, ours: str, peer: str, tasks, notes=()) -> str:
    out = [f"<h1>{html.escape(title)}</h1>"]
    for task in tasks:
        part = rows[rows.task == task]
        header, body = _grid(part, ours, peer)
        out.append(f"<h2>{html.escape(labels.task_label(task))}: {verdict(part)}</h2><table>")
        out.append("<tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in header) + "</tr>")
        out += ["<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in line) + "</tr>" for line in body]
        out.append("</table>")
    out += ["<ul>"] + [f"<li>{html.escape(n)}</li>" for n in notes] + ["</ul>"]
    return "\n".join(out) + "\n"


def summary(rows: pd.DataFrame, tasks) -> dict:
    """{task: {"verdict", "compared", "below", "no_peer"}}, for scripts and the log."""
    return {t: {"verdict": verdict(p := rows[rows.task == t]), "compared": int(len(p)),
                "below": int((p.status == "below").sum()), "no_peer": int((p.status == "no peer").sum())}
            for t in tasks}

