"""Final performance and its uncertainty, defined once.

    final return of a run = mean of its evaluation returns (return_mean, itself the mean
                            over that evaluation's episodes) over its last
                            max(1, ceil(final_fraction * n_evals)) evaluations
    per (task, method)    = mean +- SEM over seeds (SEM = sample std / sqrt(n), n >= 2),
                            and the interquartile mean (IQM) with a stratified-bootstrap
                            confidence interval over seeds (rliable), n >= 2

`FINAL_DEFINITION` is the sentence every table prints under itself.
"""
from __future__ import annotations

import contextlib
import math

import numpy as np
import pandas as pd

from analysis.aggregate import ID_COLUMNS


# what a table or curves figure can score a run by (its `score:`) -> the evals column
SCORES = {"return": "return_mean", "success": "success_rate"}
SUCCESS_DEFINITION = ("an episode succeeds when the env reports success at any of its steps "
                      "(Meta-World's convention)")


def final_definition(fraction: float, score: str = "return") -> str:
    what = ("test return" if score == "return"
            else f"test success rate ({SUCCESS_DEFINITION})")
    return (f"Final {'return' if score == 'return' else 'success rate'} of a run = mean {what} "
            f"over its last {fraction:.0%} of evaluations (at least one); mean ± SEM over seeds; "
            f"IQM with stratified-bootstrap CI over seeds (rliable) where there are >= 2 seeds.")


def n_final(n_evals: int, fraction: float) -> int:
    """How many trailing evaluations count as "final"."""
    # the epsilon keeps 0.1 * 30 = 3.0000000000000004 from becoming 4
    return max(1, math.ceil(fraction * n_evals - 1e-9)) if n_evals else 0


def final_scores(evals: pd.DataFrame, fraction: float, score: str = "return_mean") -> pd.DataFrame:
    """evals (tidy) -> one row per run: final, n_evals, n_final, final_from_step, last_step.
    `score`: the evals column averaged (return_mean; success_rate for Meta-World)."""
    rows = []
    for (task, method, seed), run in evals.groupby(ID_COLUMNS, sort=False):
        run = run.sort_values("step")
        k = n_final(len(run), fraction)
        tail = run.tail(k)
        rows.append({"task": task, "method": method, "seed": int(seed),
                     "final": float(tail[score].mean()), "n_evals": len(run),
                     "n_final": k, "final_from_step": int(tail["step"].iloc[0]),
                     "last_step": int(run["step"].iloc[-1])})
    return pd.DataFrame(rows, columns=[*ID_COLUMNS, "final", "n_evals", "n_final",
                                       "final_from_step", "last_step"])


def mean_sem(values) -> tuple[float, float]:
    values = np.asarray(values, dtype=float)
    if len(values) == 0:
        return math.nan, math.nan
    mean = float(values.mean())
    sem = float(values.std(ddof=1) / math.sqrt(len(values))) if len(values) >= 2 else math.nan
    return mean, sem


def summarize(finals: pd.DataFrame, *, reps: int = 2000, confidence: float = 0.95,
              seed: int = 0) -> pd.DataFrame:
    """finals (one row per run) -> one row per (task, method): n_seeds, mean, sem, iqm,
    iqm_low, iqm_high (NaN where a statistic needs more seeds)."""
    rows = []
    for (task, method), group in finals.groupby(["task", "method"], sort=False):
        scores = group["final"].to_numpy(dtype=float)
        mean, sem = mean_sem(scores)
        iqm, low, high = iqm_interval(scores, reps=reps, confidence=confidence, seed=seed)
        rows.append({"task": task, "method": method, "n_seeds": len(scores), "mean": mean,
                     "sem": sem, "iqm": iqm, "iqm_low": low, "iqm_high": high})
    return pd.DataFrame(rows, columns=["task", "method", "n_seeds", "mean", "sem", "iqm",
                                       "iqm_low", "iqm_high"])


def iqm_interval(scores, *, reps: int, confidence: float, seed: int) -> tuple[float, float, float]:
    """IQM of one task's per-seed scores and its stratified-bootstrap CI (rliable's
    `get_interval_estimates`, percentile method). NaNs for fewer than 2 seeds."""
    scores = np.asarray(scores, dtype=float)
    if len(scores) < 2:
        return math.nan, math.nan, math.nan
    rly, metrics = _rliable()
    aggregate = lambda x: np.array([metrics.aggregate_iqm(x)])  # noqa: E731
    with _seeded_global_rng(seed):
        points, intervals = rly.get_interval_estimates(
            {"m": scores[:, None]},           # (num_runs, num_tasks=1)
            aggregate, reps=reps, confidence_interval_size=confidence)
    return float(points["m"][0]), float(intervals["m"][0, 0]), float(intervals["m"][1, 0])


@contextlib.contextmanager
def _seeded_global_rng(seed: int):
    # rliable's StratifiedBootstrap draws its resampling indices from numpy's *global*
    # RNG (not the random_state it is given), so seed it for reproducible tables and put
    # the caller's state back afterwards.
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def _rliable():
    """Import rliable. rliable 1.2.0 needs `arch`; arch 7.2.0 (the pinned one) calls
    pandas' private `deprecate_kwarg` with its pandas-2 signature at import time, which
    pandas 3 changed (a leading warning-class argument), so the import fails. arch 8 fixes
    that but dropped the `random_state` rliable passes. So: adapt the one decorator call
    for the duration of the import, then put pandas back as it was."""
    import pandas.util._decorators as decorators

    original = decorators.deprecate_kwarg

    def pandas2_signature(old_arg_name, new_arg_name, mapping=None, stacklevel=2):
        return original(FutureWarning, old_arg_name, new_arg_name, mapping, stacklevel)

    decorators.deprecate_kwarg = pandas2_signature
    try:
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            from rliable import library, metrics
    finally:
        decorators.deprecate_kwarg = original
    return library, metrics
