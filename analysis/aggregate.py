"""Run directories -> tidy pandas tables.

A run directory (written by `sd train` or a baseline rule) holds `eval.jsonl` (one row per
evaluation: step, return_mean, returns [per episode], length_mean, iou_mean, ious [per
episode or null]; on Meta-World also success_rate, successes [per episode]) and `metrics.jsonl` (one row per logging interval: step, loss/*,
mask/*, fps, ...). This module reads them into three tidy tables, each with the run's
`task`, `method`, `seed` in front:

    evals     one row per (run, evaluation)              step, return_mean, length_mean, iou_mean,
                                                         success_rate (NaN without), episodes
    episodes  one row per (run, evaluation, episode)     step, episode, return, iou, success
    metrics   one row per (run, metrics row)             step, and every numeric metric column

and, per run, its mask model's training IoU (training_iou: the aggregate's runs.csv and the
iou-vs-return figure read it).

A resumed run can log an evaluation step twice (evaluations after its last checkpoint
are redone); the last row of a step wins. A record with `steps` (the study's budget) and
`eval_every` reads no row from `steps + eval_every` on: a folder copied from a longer
study, or a finished run extended later, holds evaluations the study did not ask for, and
"final" must mean final at the budget. The budget's own evaluation is kept even when it
falls a little past `steps`: the peer's loop (baselines/dreamerv3-torch/driver.py) evaluates
at prefill + k * eval_every and stops at the first evaluation at or past the budget.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from analysis import labels, paths
from sd.agent import rundir
from sd.agent.rundir import RunLogError

ID_COLUMNS = ["task", "method", "seed"]
EVAL_COLUMNS = ["step", "return_mean", "length_mean", "iou_mean", "success_rate", "episodes"]
EPISODE_COLUMNS = ["step", "episode", "return", "iou", "success"]


@dataclass
class Tidy:
    evals: pd.DataFrame
    episodes: pd.DataFrame
    metrics: pd.DataFrame


def _last_per_step(rows: list[dict]) -> list[dict]:
    by_step = {}
    for row in rows:
        by_step[int(row["step"])] = row
    return [by_step[s] for s in sorted(by_step)]


def _within_budget(rows: list[dict], record: dict, path=None) -> list[dict]:
    steps, every = record.get("steps"), record.get("eval_every")
    if steps is None:
        return rows
    end = steps + (every or 1)                     # the first step past the budget's evaluation
    kept = [row for row in rows if int(row["step"]) < end]
    if path is not None and len(kept) < len(rows):
        print(f"{path}: {len(rows) - len(kept)} evaluation(s) after the budget of {steps:,} "
              f"steps left out (up to step {int(rows[-1]['step']):,})")
    return kept


def load_run(record: dict) -> Tidy:
    """record: {task, method, seed, dir[, steps, eval_every]} (as StudyRun.record()
    gives); rows past the budget are left out, with a line on stdout (the rule's log)."""
    run = Path(record["dir"])
    ids = {k: record[k] for k in ID_COLUMNS}
    eval_path = run / rundir.EVALS
    if not eval_path.is_file():
        raise RunLogError(f"{eval_path}: missing (every run must write its evaluations there)")
    eval_rows = _within_budget(_last_per_step(rundir.read_jsonl(eval_path, need=("step",))), record, eval_path)
    evals, episodes = [], []
    for row in eval_rows:
        returns = row.get("returns") or []
        ious = row.get("ious") or [None] * len(returns)
        if len(ious) != len(returns):
            raise RunLogError(f"{eval_path}: step {row['step']}: {len(returns)} returns but {len(ious)} ious")
        successes = row.get("successes") or [None] * len(returns)
        if len(successes) != len(returns):
            raise RunLogError(f"{eval_path}: step {row['step']}: {len(returns)} returns but "
                              f"{len(successes)} successes")
        ret_mean = row.get("return_mean", np.mean(returns) if returns else np.nan)
        evals.append({**ids, "step": int(row["step"]), "return_mean": float(ret_mean),
                      "length_mean": _num(row.get("length_mean")),
                      "iou_mean": _num(row.get("iou_mean")),
                      "success_rate": _num(row.get("success_rate")), "episodes": len(returns)})
        for i, (ret, iou, success) in enumerate(zip(returns, ious, successes)):
            episodes.append({**ids, "step": int(row["step"]), "episode": i,
                             "return": float(ret), "iou": _num(iou), "success": _num(success)})
    metrics = []
    metrics_path = run / rundir.METRICS
    if metrics_path.is_file():   # baselines may log no training metrics
        for row in _within_budget(_last_per_step(rundir.read_jsonl(metrics_path, need=("step",))), record):
            metrics.append({**ids, **{k: v for k, v in row.items()
                                      if isinstance(v, (int, float)) and not isinstance(v, bool)}})
    return Tidy(_frame(evals, EVAL_COLUMNS), _frame(episodes, EPISODE_COLUMNS),
                _frame(metrics, ["step"]))


def load_runs(records) -> Tidy:
    """Concatenate load_run over records; an empty selection gives empty tables."""
    parts = [load_run(r) for r in records]
    if not parts:
        return Tidy(_frame([], EVAL_COLUMNS), _frame([], EPISODE_COLUMNS), _frame([], ["step"]))
    return Tidy(*(pd.concat([getattr(p, name) for p in parts], ignore_index=True)
                  for name in ("evals", "episodes", "metrics")))


def discover_runs(root) -> list[dict]:
    """Records of every finished run under `root` (a results/runs folder): */*/seed*/done."""
    return [{"task": task, "method": method, "seed": seed, "dir": str(folder)}
            for task, method, seed, folder in paths.run_dirs(root, rundir.DONE)]


def _num(value) -> float:
    return float("nan") if value is None else float(value)


def _frame(rows: list[dict], columns: list[str]) -> pd.DataFrame:
    frame = pd.DataFrame(rows, columns=None if rows else ID_COLUMNS + columns)
    if not rows:
        return frame
    return frame.astype({"seed": int, "step": int})


def training_iou(data: Tidy) -> pd.DataFrame:
    """Per run: mean over training of mask/iou_fm (the mask the run learned from vs GT);
    1.0 for runs on GT masks, NaN for runs without masks."""
    rows = []
    runs = data.evals[["task", "method", "seed"]].drop_duplicates()
    metrics = data.metrics
    for task, method, seed in runs.itertuples(index=False):
        source = labels.mask_source(method)
        if source == "gt":
            iou = 1.0
        elif "mask/iou_fm" in metrics:
            sel = metrics[(metrics.task == task) & (metrics.method == method) & (metrics.seed == seed)]
            iou = float(sel["mask/iou_fm"].mean()) if sel["mask/iou_fm"].notna().any() else math.nan
        else:
            iou = math.nan
        rows.append({"task": task, "method": method, "seed": seed, "iou": iou})
    return pd.DataFrame(rows, columns=["task", "method", "seed", "iou"])
