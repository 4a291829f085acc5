"""The mask-quality table: how good each mask source of the study is, measured by
`sd masks eval` against the simulator's GT masks on held-out test-split frames. It says
what "SD^SegFormer_5" really learned from (e.g. the offline substitute without pretrained
weights) next to the return tables."""
from __future__ import annotations

import html

import pandas as pd

from analysis import labels
from sd import atomic

COLUMNS = ["task", "spec", "label", "name", "n_examples", "seed", "frames", "iou", "precision",
           "recall", "frame_iou_p10", "empty_pred_frac", "fit_seconds", "predict_ms_per_frame_batch1"]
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


def write(frame: pd.DataFrame, out: dict, *, profile: str) -> None:
    """out: md, csv, html -> paths."""
    rows = _rows(frame)
    md = ["# Mask sources vs ground truth", "",
          "| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    md += ["| " + " | ".join(r) + " |" for r in rows]
    md += ["", f"- {NOTE}", f"- Study profile {profile}."]
    atomic.atomic_write_text(out["md"], "\n".join(md) + "\n")
    atomic.atomic_write_csv(out["csv"], frame)
    head = "".join(f"<th>{html.escape(h)}</th>" for h in HEADER)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows)
    atomic.atomic_write_text(out["html"], (
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>Mask sources</title></head><body>"
        f"<h2>Mask sources vs ground truth</h2><table><thead><tr>{head}</tr></thead>"
        f"<tbody>{body}</tbody></table><p>{html.escape(NOTE)}</p></body></html>\n"))
