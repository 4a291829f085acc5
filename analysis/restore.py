"""`sd restore --profile NAME SRC [SRC ...]`: a study's finished runs put back from their
committed small files (docs/results/<...>/<task>/<method>/seed<k>/: eval.jsonl,
metrics.jsonl, config.yaml, provenance.json), so that the pipeline draws its tables and
figures from them without training them again (`snakemake -j2 tables figures
--config profile=NAME` then finds each restored run's `done`).

A run is restored only when its folder shows it is the run the study asks for:
- its config.yaml equals the config the study would train (Study.train_config resolved as
  `sd train` resolves it), up to the keys a resume may change (sd.agent.config
  RESUMABLE_CHANGES) and the step budget: a longer run restores, since the analysis reads a
  run only up to the study's budget and the evaluations before it do not depend on it;
- its eval.jsonl parses and reaches the study's budget;
- for a run on a fitted mask model, that model is in the study's folder already, and is
  the fit the run was trained on (model.json's digest, RunConfig.mask_model_digest): the
  pipeline would otherwise fit it and retrain the run.
A baseline fills in its own hyperparameters (`baseline.*`, loss scales of its own terms) when
it trains, so for a baseline's run only the keys the study sets are compared there.

The small files are what is restored: no checkpoint, replay or qualitative frames, so a
restored run cannot be extended to a longer budget (`sd train` refuses it in one line), and
a qualitative figure of it says it has no frames.

Nothing is overwritten: a run folder that exists already (finished, or started) is left as
it is and reported. Each restored folder is written beside its place and renamed into it,
`done` included, so an interrupted restore leaves no half-made run. Its `done` says where
it came from (`restored_from`). Every study run and every source folder is accounted for
in the report: restored, already there, refused (why), or not found; source folders that
are none of the study's runs are listed.
"""
from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import yaml

from analysis import paths
from sd.agent import rundir
from sd.agent.config import RESUMABLE_CHANGES, config_differences, config_from_values, flatten, to_dict
from sd.atomic import atomic_write_text
from sd.errors import UserError

# keys a restored run may differ in from the study's config: what a resume may change, the
# step budget (read up to the study's), and the mask model's path (its digest is checked)
_IGNORED = RESUMABLE_CHANGES | {"mask_model", "mask_model_digest"}


@dataclass
class Outcome:
    run: str              # the study run's folder (relative to the root)
    state: str            # restored | would restore | already there | refused | not found
    detail: str = ""
    source: str = ""


def expected_config(study, run) -> dict:
    """The resolved config `sd train` would give this study run (a plain dict)."""
    values = study.train_config(run)
    return to_dict(config_from_values(values, values.get("size", "s")))


def config_mismatch(study, run, recorded: dict) -> str:
    """'key: recorded -> study; ...' for the keys where a run's recorded config is not the
    study's (ignoring _IGNORED; for a baseline, its own filled-in hyperparameters), '' when
    it is the study's."""
    expected = expected_config(study, run)
    keys = config_differences(recorded, expected, ignore=_IGNORED)
    if run.baseline:
        asked = set(flatten(study.train_config(run)))
        keys = [k for k in keys if k in asked
                or not (k.startswith("baseline.") or k == "agent.loss_scales")]
    a, b = flatten(recorded), flatten(expected)
    return "; ".join(f"{k}: {a.get(k, '<missing>')!r} -> {b.get(k, '<missing>')!r}" for k in keys[:6])


def check_source(study, run, src: Path, root: Path) -> str:
    """Why `src` cannot be restored as `run` ('' when it can)."""
    if not (src / rundir.CONFIG).exists():
        return f"no {rundir.CONFIG}: nothing shows it is this study's run"
    recorded = rundir.recorded_config(src)
    if recorded is None:
        return f"{rundir.CONFIG} does not parse"
    shown = config_mismatch(study, run, recorded)
    if shown:
        return f"another config than the study's ({shown})"
    try:
        evals = rundir.read_jsonl(src / rundir.EVALS, need=("step", "return_mean"))
    except (OSError, ValueError) as exc:
        return f"{rundir.EVALS}: {exc}"
    last = max((int(r["step"]) for r in evals), default=None)
    if last is None or last < run.settings.steps:
        return (f"its evaluations stop at {last:,} env steps, short of the study's "
                f"{run.settings.steps:,}" if last is not None else f"{rundir.EVALS} is empty")
    if run.mask_model_dir:
        from sd.masks.base import model_digest
        model = root / run.mask_model_dir
        if not (model / "model.json").exists():
            return (f"its mask model {run.mask_model_dir} is not fitted here: fit it first "
                    f"(snakemake -j2 {run.mask_model_dir}/model.json --config profile={study.profile}), "
                    f"else the pipeline would fit it and train the run again")
        have, had = model_digest(model), recorded.get("mask_model_digest")
        if had != have:
            return (f"trained on another fit of {run.mask_model_dir} (digest {had}, the fitted "
                    f"one here {have}): its masks are not this model's")
    return ""


def restore_run(study, run, src: Path, dest: Path) -> None:
    """Copy the small files into a folder beside `dest`, add run.yaml and `done`, rename."""
    evals = rundir.read_jsonl(src / rundir.EVALS)
    tmp = dest.with_name(dest.name + ".restoring")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for name in rundir.SMALL_FILES:
        if (src / name).exists():
            shutil.copy2(src / name, tmp / name)
    atomic_write_text(tmp / rundir.RUN_YAML, yaml.safe_dump(study.train_config(run), sort_keys=False))
    last = max(evals, key=lambda r: int(r["step"]))
    summary = {"task": run.task, "method": run.method, "seed": run.seed,
               "steps": int(last["step"]), "evals": len(evals),
               "final_return_mean": last["return_mean"], "restored_from": str(src.resolve())}
    atomic_write_text(tmp / rundir.DONE, json.dumps(summary, indent=1))
    tmp.rename(dest)


def restore(study, sources: list[Path], root: Path = Path("."), dry_run: bool = False):
    """Every study run's outcome (config order), and the source folders that are none of the
    study's runs."""
    runs_root = Path(study.results) / "runs"
    outcomes, used = [], set()
    for run in study.runs.values():
        rel = Path(run.dir).relative_to(runs_root)
        found = [s / rel for s in sources if (s / rel / rundir.EVALS).exists()]
        used.update(found)
        dest = root / run.dir
        if not found:
            outcomes.append(Outcome(run.dir, "not found"))
            continue
        src = found[0]
        if dest.exists():
            state = "already there" if (dest / rundir.DONE).exists() else "refused"
            detail = ("" if state == "already there" else
                      "its folder holds a run that is not finished (a started or stopped run): "
                      "not overwritten")
            outcomes.append(Outcome(run.dir, state, detail, str(src)))
            continue
        why = check_source(study, run, src, root)
        if why:
            outcomes.append(Outcome(run.dir, "refused", why, str(src)))
            continue
        if not dry_run:
            restore_run(study, run, src, dest)
        outcomes.append(Outcome(run.dir, "would restore" if dry_run else "restored",
                                f"from {src}" + (f" (and {len(found) - 1} other source(s))" if len(found) > 1 else ""),
                                str(src)))
    strays = [str(folder) for s in sources for *_, folder in paths.run_dirs(s, rundir.EVALS)
              if folder not in used]
    return outcomes, strays


def format_report(outcomes, strays) -> str:
    order = ("restored", "would restore", "already there", "refused", "not found")
    lines = []
    for state in order:
        rows = [o for o in outcomes if o.state == state]
        if rows and state != "not found":
            lines += [f"{state}: {o.run}" + (f" -- {o.detail}" if o.detail else "") for o in rows]
    missing = [o.run for o in outcomes if o.state == "not found"]
    if missing:
        lines.append(f"not found in the sources ({len(missing)}): " + ", ".join(missing))
    if strays:
        lines.append(f"source folders that are none of the study's runs ({len(strays)}, left "
                     f"alone): " + ", ".join(strays))
    if any(o.state in ("restored", "would restore") for o in outcomes):
        lines.append("(a restored run holds no checkpoint, replay or qual/ frames: it cannot be "
                     "extended to a longer budget, and a qualitative figure of it says it has no frames)")
    counts = {s: sum(o.state == s for o in outcomes) for s in order}
    lines.append(", ".join(f"{n} {s}" for s, n in counts.items() if n) + f" of {len(outcomes)} runs")
    return "\n".join(lines)


def _restore(args) -> int:
    from analysis.study import load_study

    root = Path(args.root)
    if not root.is_dir():
        raise UserError(f"--root {args.root}: no such folder")
    for s in args.sources:
        if not Path(s).is_dir():
            raise UserError(f"{s}: no such folder (a folder of <task>/<method>/seed<k>/ run folders)")
    study = load_study({"profile": args.profile})
    outcomes, strays = restore(study, [Path(s) for s in args.sources], root, args.dry_run)
    print(format_report(outcomes, strays))
    return 0


def register(sub, bench) -> None:
    from analysis.study import DEFAULT_PROFILE

    p = sub.add_parser("restore", help="put a study's finished runs back from their committed "
                                       "small files (docs/results/), for the pipeline's tables "
                                       "and figures",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("sources", nargs="+", metavar="SRC",
                   help="folders of <task>/<method>/seed<k>/ run folders, e.g. "
                        "docs/results/cheetah-sd (the first that has a run is used)")
    p.add_argument("--profile", default=DEFAULT_PROFILE, help="a study profile (`sd list profiles`)")
    p.add_argument("--root", default=".", help="the folder the profile's results path is relative "
                                               "to: where Snakemake runs (default: here)")
    p.add_argument("--dry-run", action="store_true", help="report what would be restored; write nothing")
    p.set_defaults(func=_restore)
