"""The mask-quality table: how good each mask source of the study is, measured by
`sd masks eval` against the simulator's GT masks on held-out test-split frames. It says
what "SD^SegFormer_5" really learned from (e.g. the offline substitute without pretrained
weights) next to the return tables. A second table gives each task-relevant part's recall
and its share of the pixels: the pooled numbers are those of the large parts, and a small
object (coffee-button's button) can be missed without moving them."""
from __future__ import annotations

import html
import json

import pandas as pd

from analysis import labels
from sd import atomic
from sd.errors import UserError

COLUMNS = ["task", "spec", "label", "name", "n_examples", "seed", "frames", "iou", "precision",
           "recall", "frame_iou_p10", "empty_pred_frac", "part_recall", "fit_seconds",
           "predict_ms_per_frame_batch1"]
HEADER = ["Task", "Mask source", "What it is", "IoU", "Precision", "Recall",
          "Frame IoU p10", "Frames", "Fit s"]


def load(csv_paths) -> pd.DataFrame:
    frames = [pd.read_csv(p) for p in csv_paths]
    if not frames:
        return pd.DataFrame(columns=COLUMNS)
    frame = pd.concat(frames, ignore_index=True)
    return frame[[c for c in COLUMNS if c in frame.columns]]


def _rows(frame: pd.DataFrame) -> list[list[str]]:
    def num(x, fmt):
        return "–" if pd.isna(x) else format(x, fmt)

    return [[labels.task_label(r["task"]), r["spec"], str(r.get("name", "")),
             num(r["iou"], ".3f"), num(r["precision"], ".3f"), num(r["recall"], ".3f"),
             num(r.get("frame_iou_p10"), ".3f"), num(r["frames"], ".0f"),
             num(r.get("fit_seconds"), ".0f")] for _, r in frame.iterrows()]


NOTE = ("Pooled over all pixels of held-out test-split frames (unseen videos and states) vs the "
        "simulator's GT mask; frame IoU p10 = 10th percentile of per-frame IoU.")
PART_HEADER = ["Task", "Mask source", "Part", "Share of pixels", "Recall"]
PART_NOTE = ("Recall by part: the fraction of each task-relevant part's GT pixels the mask "
             "keeps, on the same frames; share = the part's pixels over all pixels of those frames.")


def _part_cell(r) -> dict | None:
    """A source's {part: {share, recall}} from its `part_recall` cell; None when the source
    was evaluated before the column existed (an older CSV, an empty cell)."""
    cell = r.get("part_recall")
    if not isinstance(cell, str) or not cell.strip():
        return None
    try:
        parts = json.loads(cell)
        return {str(k): (float(v["share"]), None if v["recall"] is None else float(v["recall"]))
                for k, v in parts.items()}
    except (ValueError, TypeError, KeyError, AttributeError):
        raise UserError(f"mask quality of {r['task']} {r['spec']}: part_recall {cell[:80]!r} is not "
                        "the {part: {share, recall}} JSON that `sd masks eval` writes (rerun its "
                        "evaluation)") from None


def _part_rows(frame: pd.DataFrame) -> tuple[list[list[str]], list[str]]:
    """One row per (source, part), in each task's part order, and the sources without the
    column (named under the table, not dropped in silence)."""
    rows, without = [], []
    for _, r in frame.iterrows():
        parts = _part_cell(r)
        if parts is None:
            without.append(f"{labels.task_label(r['task'])} {r['spec']}")
            continue
        for part, (share, recall) in parts.items():
            rows.append([labels.task_label(r["task"]), r["spec"], part, f"{100 * share:.2f}%",
                         "–" if recall is None else f"{recall:.3f}"])
    return rows, without


def _part_note(without: list[str]) -> str:
    return PART_NOTE + (" Not by part (evaluated before this column existed; rerun their "
                        f"evaluation): {', '.join(without)}." if without else "")


def _md_table(header, rows) -> list[str]:
    return (["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
            + ["| " + " | ".join(r) + " |" for r in rows])


def _html_table(header, rows) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def write(frame: pd.DataFrame, out: dict, *, profile: str) -> None:
    """out: md, csv, html -> paths."""
    rows, (parts, without) = _rows(frame), _part_rows(frame)
    note = _part_note(without)
    md = ["# Mask sources vs ground truth", "", *_md_table(HEADER, rows),
          "", f"- {NOTE}", f"- Study profile {profile}."]
    if parts:
        md += ["", "## Recall by part", "", *_md_table(PART_HEADER, parts), "", f"- {note}"]
    atomic.atomic_write_text(out["md"], "\n".join(md) + "\n")
    atomic.atomic_write_csv(out["csv"], frame)
    by_part = (f"<h3>Recall by part</h3>{_html_table(PART_HEADER, parts)}<p>{html.escape(note)}</p>"
               if parts else "")
    atomic.atomic_write_text(out["html"], (
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>Mask sources</title></head><body>"
        f"<h2>Mask sources vs ground truth</h2>{_html_table(HEADER, rows)}<p>{html.escape(NOTE)}</p>"
        f"{by_part}</body></html>\n"))
