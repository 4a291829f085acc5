"""Final-performance tables in Markdown, LaTeX (booktabs), CSV and HTML.

One row per task, one column per method (in the order the study lists them), each cell
mean +- SEM over seeds of the runs' final returns, the best mean of each row in bold as in
the paper; a second table gives the IQM with its stratified-bootstrap CI. Tables with
`reference: true` add the paper's numbers as "(paper)" columns (bolded among themselves).
Under every table: how "final" is defined and what budget produced the numbers.
"""
from __future__ import annotations

import html
import math
from dataclasses import dataclass, field

import pandas as pd

from analysis import labels, reference
from analysis.stats import final_definition

MISSING = "–"


@dataclass(frozen=True)
class Column:
    method: str
    source: str                  # "ours" | "paper"
    pretrained: tuple = ()       # the study's mask models with pretrained weights (labels)

    @property
    def label(self) -> str:
        text = labels.method_label(self.method, self.pretrained)
        return f"{text} (paper)" if self.source == "paper" else text

    @property
    def label_tex(self) -> str:
        text = labels.method_label_tex(self.method, self.pretrained)
        return f"{text} (paper)" if self.source == "paper" else text


@dataclass
class Table:
    title: str
    tasks: list[str]
    columns: list[Column]
    cells: dict = field(default_factory=dict)   # (task, Column) -> dict of numbers
    notes: list[str] = field(default_factory=list)
    score: str = "return"                        # what the cells are: return | success (rate)

    def best(self, task: str, column: Column, stat: str = "mean") -> bool:
        """Whether `column` has the highest `stat` of its row among columns of its source."""
        value = self.cells.get((task, column), {}).get(stat, math.nan)
        if not _finite(value):
            return False
        peers = [self.cells.get((task, c), {}).get(stat, math.nan)
                 for c in self.columns if c.source == column.source]
        return value >= max(v for v in peers if _finite(v))


# Baselines whose labels carry this mark (baselines/<name>/baseline.yaml) run the published
# method's representation objective on this suite's DreamerV3 core, not on their original code.
BACKBONE_MARK = "(V3 backbone)"
BACKBONE_NOTE = ("(V3 backbone) = the published method's representation objective on this suite's "
                 "DreamerV3 core, not its original DreamerV1/V2-era code, so the comparison isolates the "
                 "objective; each deviation is in baselines/<name>/README.md.")


def paper_method(method: str, reference_mask: str | None) -> str:
    """The method whose paper numbers stand beside ours: itself, or with `reference_mask`
    the same method on that mask model (sd-approx@segformer-5 -> sd-approx@persam-1)."""
    from sd.methods import split_method
    base, mask = split_method(method)
    return f"{base}@{reference_mask}" if reference_mask and mask else method


def build_table(summary: pd.DataFrame, *, title: str, methods, tasks, reference_columns: bool,
                notes=(), pretrained=(), finals: pd.DataFrame | None = None,
                reference_mask: str | None = None, score: str = "return") -> Table:
    """summary: stats.summarize output (task, method, n_seeds, mean, sem, iqm, ...);
    pretrained: the study's mask models with pretrained weights (the rest are labelled
    offline, analysis.labels); finals (stats.final_scores: one row per run): each seed's
    final return, shown in a block of its own; reference_mask: see paper_method."""
    pretrained = tuple(sorted(pretrained))
    columns = [Column(m, "ours", pretrained) for m in methods]
    if reference_columns:
        papers = dict.fromkeys(paper_method(m, reference_mask) for m in methods)
        columns += [Column(m, "paper", pretrained) for m in papers if m in reference.paper_methods()]
    table = Table(title=title, tasks=list(tasks), columns=columns, notes=list(notes), score=score)
    by_key = {(r.task, r.method): r._asdict() for r in summary.itertuples(index=False)}
    seeds: dict = {}
    if finals is not None:
        for r in finals.sort_values("seed").itertuples(index=False):
            seeds.setdefault((r.task, r.method), []).append((int(r.seed), float(r.final)))
    for task in tasks:
        for col in columns:
            if col.source == "ours" and (task, col.method) in by_key:
                table.cells[(task, col)] = {**by_key[(task, col.method)],
                                            "seeds": seeds.get((task, col.method), [])}
            elif col.source == "paper" and (value := reference.paper_value(task, col.method)):
                table.cells[(task, col)] = {"mean": float(value[0]), "sem": float(value[1]),
                                            "n_seeds": 4}
    if reference_columns and any(c.source == "paper" for c in columns):
        table.notes.append(f"(paper) columns: the numbers the paper reports ({reference.PAPER_SETTING})"
                           + (f", for the same methods on {reference_mask}: their mask model is "
                              f"not ours" if reference_mask else "") + ".")
    if any(BACKBONE_MARK in c.label for c in columns):
        table.notes.append(BACKBONE_NOTE)
    return table


def standard_notes(*, fraction: float, profile: str, description: str, budget, n_seeds,
                   score: str = "return") -> list[str]:
    """The lines printed under every table: final definition, budget, profile."""
    seeds = sorted(set(n_seeds))
    cells = ("Cells: mean ± SEM over " + "/".join(map(str, seeds)) + " seeds"
             + (" (cells with fewer seeds than the study lists are missing runs)" if len(seeds) > 1 else "")
             + "; best mean per row in bold; – = no runs.")
    return [final_definition(fraction, score), cells,
            f"Budget (study profile {profile}): " + "; ".join(budget) + ".", description]


# --- formatting ---------------------------------------------------------------------------

def _finite(x) -> bool:
    return x is not None and isinstance(x, (int, float)) and math.isfinite(x)


def _decimals(x: float) -> int:
    """Paper style for returns in the hundreds (730 ± 75); more digits for small scores."""
    ax = abs(x)
    return 0 if ax >= 100 else 1 if ax >= 10 else 2


def fmt_mean_sem(cell: dict | None, pm: str = "±") -> str:
    if not cell or not _finite(cell.get("mean")):
        return MISSING
    d = _decimals(cell["mean"])
    text = f"{cell['mean']:.{d}f}"
    if _finite(cell.get("sem")):
        text += f" {pm} {cell['sem']:.{d}f}"
    return text


def fmt_seeds(cell: dict | None) -> str:
    """Each seed's final return, 'seed 0: 26.0, seed 1: 99.0' (paper-style rounding)."""
    if not cell or not cell.get("seeds"):
        return MISSING
    return ", ".join(f"{seed}: {value:.{_decimals(value)}f}" for seed, value in cell["seeds"])


def fmt_iqm(cell: dict | None) -> str:
    if not cell or not _finite(cell.get("iqm")):
        return MISSING
    d = _decimals(cell["iqm"])
    return f"{cell['iqm']:.{d}f} [{cell['iqm_low']:.{d}f}, {cell['iqm_high']:.{d}f}]"


def _grid(table: Table, stat: str, fmt, bold, escape=lambda t: t) -> list[list[str]]:
    """Body rows: [task label, cell, cell, ...], `escape` applied to every text and
    `bold(text)` to the best cells."""
    cols = table.columns if stat == "mean" else _iqm_columns(table)
    if stat == "seeds":
        bold = lambda t: t  # noqa: E731
    rows = []
    for task in table.tasks:
        row = [escape(labels.task_label(task))]
        for col in cols:
            text = escape(fmt(table.cells.get((task, col))))
            row.append(bold(text) if text != escape(MISSING) and table.best(task, col, stat) else text)
        rows.append(row)
    return rows


def _iqm_columns(table: Table) -> list[Column]:
    return [c for c in table.columns if c.source == "ours"]


def _score_name(score: str) -> str:
    return "return" if score == "return" else "success rate"


def seeds_heading(score: str = "return") -> str:
    """The heading of the block of each seed's final score."""
    return f"Each seed's final {_score_name(score)} (seed: {_score_name(score)}):"


def iqm_heading(score: str = "return") -> str:
    return f"IQM [95% CI] of the final {_score_name(score)} over seeds:"


SEEDS_HEADING = seeds_heading()


def _has_seeds(table: Table) -> bool:
    return any(cell.get("seeds") for cell in table.cells.values())


# --- renderers ----------------------------------------------------------------------------

def to_markdown(table: Table) -> str:
    def md(header, rows):
        lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        return "\n".join(lines)

    bold = lambda t: f"**{t}**"  # noqa: E731
    out = [f"# {table.title}", "",
           md(["Task", *[c.label for c in table.columns]], _grid(table, "mean", fmt_mean_sem, bold)),
           "", iqm_heading(table.score), "",
           md(["Task", *[c.label for c in _iqm_columns(table)]], _grid(table, "iqm", fmt_iqm, bold)),
           ""]
    if _has_seeds(table):
        out += [seeds_heading(table.score), "",
                md(["Task", *[c.label for c in _iqm_columns(table)]], _grid(table, "seeds", fmt_seeds, bold)),
                ""]
    out += [f"- {note}" for note in table.notes]
    return "\n".join(out) + "\n"


def to_latex(table: Table) -> str:
    """A `table` float with two booktabs tabulars (needs \\usepackage{booktabs})."""
    def tex(header, rows):
        spec = "l" + "c" * (len(header) - 1)
        lines = [rf"\begin{{tabular}}{{@{{}}{spec}@{{}}}}", r"\toprule",
                 " & ".join(header) + r" \\", r"\midrule"]
        lines += [" & ".join(r) + r" \\" for r in rows]
        lines += [r"\bottomrule", r"\end{tabular}"]
        return "\n".join(lines)

    bold = lambda t: rf"\textbf{{{t}}}"  # noqa: E731
    mean_fmt = lambda c: fmt_mean_sem(c, pm=r"$\pm$")  # noqa: E731
    esc = labels.tex_escape
    mean_rows = [[esc(r[0]), *r[1:]] for r in _grid(table, "mean", mean_fmt, bold)]
    iqm_rows = [[esc(r[0]), *r[1:]] for r in _grid(table, "iqm", fmt_iqm, bold)]
    seeds = []
    if _has_seeds(table):
        seed_rows = [[esc(r[0]), *r[1:]] for r in _grid(table, "seeds", fmt_seeds, bold)]
        seeds = [r"\par\medskip", rf"{esc(seeds_heading(table.score))}\par\smallskip",
                 tex(["Task", *[c.label_tex for c in _iqm_columns(table)]], seed_rows)]
    notes = r" \\ ".join(esc(n).replace("±", r"$\pm$").replace(">=", r"$\geq$") for n in table.notes)
    return "\n".join([
        r"\begin{table}[t]", r"\centering", rf"\caption{{{esc(table.title)}}}",
        tex(["Task", *[c.label_tex for c in table.columns]], mean_rows),
        r"\par\medskip", esc(iqm_heading(table.score)).rstrip(":") + r"\par\smallskip",
        tex(["Task", *[c.label_tex for c in _iqm_columns(table)]], iqm_rows), *seeds,
        r"\par\smallskip", rf"{{\footnotesize {notes}\par}}", r"\end{table}", ""])


def to_frame(table: Table) -> pd.DataFrame:
    """Tidy CSV: one row per (task, column) with every number and whether it is bold."""
    rows = []
    for task in table.tasks:
        for col in table.columns:
            cell = table.cells.get((task, col), {})
            rows.append({"task": task, "method": col.method, "source": col.source,
                         "label": col.label, "n_seeds": cell.get("n_seeds", 0),
                         "mean": cell.get("mean", math.nan), "sem": cell.get("sem", math.nan),
                         "iqm": cell.get("iqm", math.nan), "iqm_low": cell.get("iqm_low", math.nan),
                         "iqm_high": cell.get("iqm_high", math.nan),
                         "best": table.best(task, col),
                         "seed_finals": "; ".join(f"{seed}: {value!r}" for seed, value in cell.get("seeds", []))})
    return pd.DataFrame(rows)


def to_html(table: Table) -> str:
    """A small standalone page (the Snakemake report shows it)."""
    def grid(header, rows):
        head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
        body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
        return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"

    bold = lambda t: f"<b>{t}</b>"  # noqa: E731
    mean_rows = _grid(table, "mean", fmt_mean_sem, bold, escape=html.escape)
    iqm_rows = _grid(table, "iqm", fmt_iqm, bold, escape=html.escape)
    seeds = ""
    if _has_seeds(table):
        seeds = (f"<p>{html.escape(seeds_heading(table.score))}</p>"
                 + grid(["Task", *[c.label for c in _iqm_columns(table)]],
                        _grid(table, "seeds", fmt_seeds, bold, escape=html.escape)))
    notes = "".join(f"<li>{html.escape(n)}</li>" for n in table.notes)
    style = ("body{font-family:sans-serif}table{border-collapse:collapse;margin:1em 0}"
             "th,td{border-bottom:1px solid #ccc;padding:4px 10px;text-align:center}"
             "td:first-child,th:first-child{text-align:left}")
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(table.title)}"
            f"</title><style>{style}</style></head><body><h2>{html.escape(table.title)}</h2>"
            + grid(["Task", *[c.label for c in table.columns]], mean_rows)
            + f"<p>{html.escape(iqm_heading(table.score))}</p>"
            + grid(["Task", *[c.label for c in _iqm_columns(table)]], iqm_rows) + seeds
            + f"<ul>{notes}</ul></body></html>\n")
