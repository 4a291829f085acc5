"""Where the pipeline puts things. The one place that maps names to paths.

Task names contain a `/` (`dmc/cartpole-swingup`); on disk the first `/` becomes `-`
(`dmc-cartpole-swingup`). Domains (`dmc`, `metaworld`) contain no `-`, so the mapping
inverts by splitting at the first `-`. Method names (`sd-approx@persam-1`,
`naive-l2@corrupt-drop0.3`) are filesystem-safe and used as they are.

    results/runs/<task-slug>/<method>/seed<k>/            one training run (sd train --out;
                                                          its files: sd/agent/rundir.py)
    results/masks/<task-slug>/examples-<N>/seed<k>/       collected mask examples
    results/masks/<task-slug>/<model>-<N>/seed<k>/        a fitted mask model (model.json)
    results/logs/...                                      Snakemake job logs
    results/aggregate/*.csv                               tidy tables of all runs
    results/tables/<name>.{md,tex,csv,html}               tables
    results/figures/<name>.{png,pdf}                      figures
"""
from __future__ import annotations

from pathlib import Path

RESULTS = "results"


def task_slug(task: str) -> str:
    """`dmc/cartpole-swingup` -> `dmc-cartpole-swingup`."""
    domain, sep, name = task.partition("/")
    if not sep or "-" in domain:
        raise ValueError(f"task names are DOMAIN/NAME with no '-' in DOMAIN, got {task!r}")
    return f"{domain}-{name}"


def task_from_slug(slug: str) -> str:
    """Inverse of task_slug."""
    domain, sep, name = slug.partition("-")
    if not sep:
        raise ValueError(f"not a task slug: {slug!r}")
    return f"{domain}/{name}"


def run_dir(task: str, method: str, seed: int, results: str = RESULTS) -> str:
    return f"{results}/runs/{task_slug(task)}/{method}/seed{seed}"


def examples_dir(task: str, n: int, seed: int, results: str = RESULTS) -> str:
    return f"{results}/masks/{task_slug(task)}/examples-{n}/seed{seed}"


def mask_model_dir(task: str, model: str, n: int, seed: int, results: str = RESULTS) -> str:
    return f"{results}/masks/{task_slug(task)}/{model}-{n}/seed{seed}"


def is_run_dir_name(name: str) -> bool:
    """seed<k>: the last part of a run folder (a `seed0-old` copy beside it is not one)."""
    return name.startswith("seed") and name[4:].isdigit()


def run_dirs(root, filename: str):
    """(task, method, seed, folder) of every run folder root/<slug>/<method>/seed<k>/ that
    holds `filename`, sorted; folders beside them that are not seed<k> are skipped."""
    for found in sorted(Path(root).glob(f"*/*/seed*/{filename}")):
        if is_run_dir_name(found.parent.name):
            yield (*parse_run_dir(found.parent), found.parent)


def parse_run_dir(path) -> tuple[str, str, int]:
    """`.../runs/<slug>/<method>/seed<k>` -> (task, method, seed)."""
    path = Path(path)
    seed = path.name
    if not is_run_dir_name(seed):
        raise ValueError(f"not a run directory (no seed<k> at the end): {path}")
    return task_from_slug(path.parent.parent.name), path.parent.name, int(seed[4:])
