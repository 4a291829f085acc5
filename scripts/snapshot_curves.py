"""Curves of a study's runs while they are still running: the same figure code as the
pipeline's `curves` figures (analysis.figures), drawn from every run folder that has an
eval.jsonl, finished (`done`) or not. For long studies that span sessions: commit the
picture and the copies of each run's small files (--copy-evals: its evaluations, metrics
rows and config), never checkpoints or replay. A run folder lives only as long as the
machine it is on; the copies are what is left of a study when that machine is gone.

    python scripts/snapshot_curves.py --runs results/learn-check/runs --task dmc/cheetah-run \\
        --methods dreamer-star,random --reference dreamerv3 \\
        --out docs/results/learn-check/curves-in-progress --copy-evals docs/results/learn-check

--kind train-vs-test draws the pipeline's `train-vs-test` figure instead: each method's
training-episode return (training videos) beside its test return (held-out videos).

With --table it also writes <out>-table.md, the pipeline's final-performance table (the
`final` tables: analysis.tables) of the same runs so far, each run's last evaluation step
under it. With --peer-check OURS,PEER it writes <out>-peer-check.md, the same-configuration
check of the pipeline's `kind: peer-check` tables (analysis/peer_check.py), so far.
--budget N reads every run only up to env step N, as a study reads its runs up to its steps.
"""
from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from analysis import figures, labels, paths, reference  # noqa: E402
from analysis.aggregate import load_runs  # noqa: E402
from sd.agent import rundir  # noqa: E402
import pandas as pd  # noqa: E402




def run_records(root: Path) -> list[dict]:
    """Every run folder under root (<task>/<method>/seed<k>/) with an eval.jsonl."""
    return [{"task": task, "method": method, "seed": seed, "dir": str(folder),
             "done": (folder / rundir.DONE).exists()}
            for task, method, seed, folder in paths.run_dirs(root, rundir.EVALS)]


def run_config(run: Path) -> dict:
    """A run's config.yaml, or {} where it has none (the peer's converted logs) or it is unreadable."""
    import yaml

    try:
        config = yaml.safe_load((run / rundir.CONFIG).read_text())
    except (OSError, yaml.YAMLError):
        return {}
    return config if isinstance(config, dict) else {}


def eval_every(run: Path) -> int | None:
    """A run's evaluation interval: its config.yaml's eval_every, else the most common gap
    between its evaluations (the peer's converted logs, copies without a config). With it a
    budget keeps, as the pipeline does, a run's first evaluation at or past the budget: a
    peer evaluated off our grid needs that one to be interpolated at the budget."""
    try:
        if every := int(run_config(run).get("eval_every") or 0):
            return every
    except (TypeError, ValueError):
        pass
    steps = sorted({row["step"] for row in rundir.read_jsonl(run / rundir.EVALS)})
    gaps = [b - a for a, b in zip(steps, steps[1:])]
    return max(set(gaps), key=gaps.count) if gaps else None


def run_state(records: list[dict], evals, budget: int | None) -> str:
    """Where the runs stand, for the footnote: the ones whose evaluations (`evals`, as
    load_runs read them) stop short of the budget (without one: of their config's steps),
    each with its last evaluation and whether it finished (`done`; a copy of a finished run
    has none, so a copy that reached its steps counts as there). Otherwise "every run to N"."""
    last = evals.groupby(["task", "method", "seed"])["step"].max().to_dict()
    short = []
    for r in records:
        step = int(last.get((r["task"], r["method"], r["seed"]), 0))
        try:
            target = budget or int(run_config(Path(r["dir"])).get("steps") or 0) or None
        except (TypeError, ValueError):
            target = None
        if (target and step >= target) or (target is None and r["done"]):
            continue
        short.append(f"{r['method']} seed {r['seed']} to {step:,}" + (" (finished)" if r["done"] else ""))
    if not short:
        return f"every run to {budget:,} env steps" if budget else "every run to its steps"
    return ("short of " + (f"{budget:,} env steps" if budget else "their steps") + ": "
            + ", ".join(short))


def write_table(data, methods, args, spec, suffix: str) -> Path:
    """<out>-table.md: the final test return per method (mean ± SEM over its seeds), as the
    pipeline's `final` tables, with where each run stands under it."""
    from analysis import stats, tables
    from sd.atomic import atomic_write_text

    fraction = spec.final_fraction                  # the figures' and the pipeline's default
    finals = stats.final_scores(data.evals, fraction, stats.SCORES[spec.score])
    summary = stats.summarize(finals)
    reached = "; ".join(f"{r.method} seed {r.seed}: to {r.last_step:,} ({r.n_evals} evaluations)"
                        for r in finals.itertuples(index=False))
    notes = [stats.final_definition(fraction, spec.score), "Cells: mean ± SEM over the seeds that have runs; "
             "best mean per row in bold; methods with no runs are left out.",
             f"Each run's last evaluation step: {reached}.", spec.footnote + "."]
    table = tables.build_table(summary, title=args.title or f"Final test {'return' if spec.score == 'return' else 'success rate'}, {args.task}{suffix}",
                               methods=[m for m in methods if m in set(finals["method"])],
                               tasks=[args.task], reference_columns=False, notes=notes,
                               pretrained=spec.pretrained, finals=finals, score=spec.score)
    path = Path(f"{args.out}-table.md")
    atomic_write_text(path, tables.to_markdown(table))
    return path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=Path, required=True, help="a study's runs/ folder")
    p.add_argument("--task", required=True, help="task of the panel, e.g. dmc/cheetah-run")
    p.add_argument("--methods", required=True, help="comma-separated, in legend order")
    p.add_argument("--reference", default=None, metavar="NAME[,NAME]",
                   help=f"published curves beside ours (curves): {', '.join(sorted(reference.REFERENCES))}")
    p.add_argument("--kind", choices=("curves", "train-vs-test"), default="curves",
                   help="the figure kind (analysis/figures.py; default curves)")
    p.add_argument("--score", choices=("return", "success"), default="return",
                   help="what the curves and the table show: test return, or (Meta-World) test success rate")
    p.add_argument("--title", default=None)
    p.add_argument("--out", required=True, help="output stem (.png and .pdf are written)")
    p.add_argument("--copy-evals", type=Path, default=None,
                   help="also copy each run's small files (" + ", ".join(rundir.SMALL_FILES)
                        + ") under this folder (same layout)")
    p.add_argument("--peer-check", default=None, metavar="OURS,PEER",
                   help="also write <out>-peer-check.md: OURS against PEER's seed range")
    p.add_argument("--table", action="store_true",
                   help="also write <out>-table.md: the final-performance table of these runs")
    p.add_argument("--budget", type=int, default=None,
                   help="read each run only up to this env step, as a study reads its runs up to its "
                        "steps (also the peer check's budget; default: every evaluation)")
    p.add_argument("--pretrained", default="", metavar="MODEL[,MODEL]",
                   help="mask models whose pretrained weights the runs used, as the study's "
                        "masks.weights says; a run of "
                        f"{', '.join(labels.OFFLINE_CAPABLE)} not listed is labelled (offline)")
    args = p.parse_args(argv)
    methods = args.methods.split(",")
    pretrained = tuple(m for m in args.pretrained.split(",") if m)
    if bad := [m for m in pretrained if m not in labels.OFFLINE_CAPABLE]:
        p.error(f"--pretrained {bad[0]}: not a mask model with optional weights; valid: "
                f"{', '.join(labels.OFFLINE_CAPABLE)}")
    references = args.reference.split(",") if args.reference else []
    bad = [r for r in references if r not in reference.REFERENCES]
    if bad:
        p.error(f"--reference {bad[0]}: not a reference; valid: {', '.join(sorted(reference.REFERENCES))}")
    pair = args.peer_check.split(",") if args.peer_check else None
    if pair is not None and (len(pair) != 2 or pair[0] == pair[1] or not set(pair) <= set(methods)):
        p.error(f"--peer-check {args.peer_check}: two different methods of --methods ({args.methods}), as OURS,PEER")
    if args.budget is not None and args.budget <= 0:
        p.error(f"--budget {args.budget}: must be a positive number of env steps")
    records = [{**r, **({"steps": args.budget, "eval_every": eval_every(Path(r["dir"]))} if args.budget else {})}
               for r in run_records(args.runs) if r["method"] in methods and r["task"] == args.task]
    if not records:
        print(f"no runs of {args.task} / {', '.join(methods)} with an eval.jsonl under {args.runs}",
              file=sys.stderr)
        return 2
    missing = [m for m in methods if not any(r["method"] == m for r in records)]
    if missing:        # a misspelt method, or runs not started yet: drawn without, said so
        print(f"warning: no runs of {', '.join(missing)} ({args.task}) with an eval.jsonl under "
              f"{args.runs}; the figure leaves {'it' if len(missing) == 1 else 'them'} out", file=sys.stderr)
    data = load_runs(records)
    if args.score == "success" and data.evals.get("success_rate", pd.Series(dtype=float)).isna().all():
        print(f"--score success: the runs of {args.task} log no success rate (Meta-World runs do)",
              file=sys.stderr)
        return 2
    state = run_state(records, data.evals, args.budget)
    # the default titles say "in progress" only while some run stops short (run_state)
    suffix = "" if state.startswith("every run") else " (runs in progress)"
    spec = figures.FigureSpec(kind=args.kind, title=args.title or f"{args.task}{suffix}",
                              methods=methods, tasks=[args.task], reference=references, score=args.score,
                              pretrained=pretrained,
                              footnote=f"snapshot of {args.runs}"
                                       + (f", read up to {args.budget:,} env steps" if args.budget else "")
                                       + f"; {state}")
    for path in figures.render(data, spec, args.out):
        print(path)
    if pair is not None:
        from analysis import peer_check
        from sd.atomic import atomic_write_text

        ours, peer = pair
        rows = peer_check.compare(data.evals, ours, peer, [args.task], budget=args.budget, metrics=data.metrics)
        text = peer_check.to_markdown(
            rows, title=f"Peer check, {args.task}{suffix}", ours=ours, peer=peer,
            tasks=[args.task], notes=peer_check.notes(records, ours, peer, peer_check.DEFAULT_AFTER,
                                                      args.budget, f"snapshot of {args.runs}: {state}"))
        path = Path(f"{args.out}-peer-check.md")
        atomic_write_text(path, text)
        print(path)
    if args.table:
        print(write_table(data, methods, args, spec, suffix))
    if args.copy_evals:
        for r in records:
            dst = args.copy_evals / Path(r["dir"]).relative_to(args.runs)
            dst.mkdir(parents=True, exist_ok=True)
            for name in rundir.SMALL_FILES:
                if (Path(r["dir"]) / name).exists():
                    shutil.copy(Path(r["dir"]) / name, dst / name)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
