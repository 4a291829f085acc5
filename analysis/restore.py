"""`sd restore --profile NAME SRC [SRC ...]`: a study's finished runs put back from their
committed small files (docs/results/<...>/<task>/<method>/seed<k>/: eval.jsonl,
metrics.jsonl, config.yaml, provenance.json), so that the pipeline draws its tables and
figures from them without training them again (`snakemake -j2 tables figures
--config profile=NAME` then finds each restored run's `done`).

A run is restored only when its folder shows it is the run the study asks for:
- its config.yaml equals the config the study would train (Study.train_config resolved as
  `sd train` resolves it; for a baseline on the DreamerV3 core, with the hyperparameters
  and loss scales its `build` fills in), up to the keys a resume may change (sd.agent.config
  RESUMABLE_CHANGES) and the step budget: a longer run restores, since the analysis reads a
  run only up to the study's budget and the evaluations before it do not depend on it (and
  `sd train` reuses such a folder: rundir.check_reusable). A baseline with a config layout of
  its own (TD-MPC2, a policy such as random) is compared on the keys the study sets that it
  records, its task and seed always;
- its eval.jsonl parses and reaches the study's budget;
- for a run on a fitted mask model, that model is in the study's folder already, and is
  the fit the run was trained on (model.json's digest, RunConfig.mask_model_digest): the
  pipeline would otherwise fit it and retrain the run. A new fit is another model (its
  model.json records the fit's time), so such a run restores only beside its own fit.
Where several sources hold a run, the first that passes is restored.

The small files are what is restored: no checkpoint, replay or qualitative frames. So a
qualitative figure of a restored run says it has no frames. And Snakemake has no record of
how a restored folder was made, so a later change of the study's settings does not rerun it
(`sd status` shows a raised budget as "to extend"): delete the folder to train it.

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

# keys a restored run may differ in from the study's config: what a resume may change and
# the step budget (a longer run: read up to the study's; `sd train` reuses it too,
# rundir.check_reusable). A fitted mask model's path is checked by its digest instead.
_IGNORED = RESUMABLE_CHANGES | {"mask_model_digest"}


@dataclass
class Outcome:
    run: str              # the study run's folder (relative to the root)
    state: str            # restored | would restore | already there | refused | not found
    detail: str = ""
    source: str = ""


def expected_config(study, run, values: dict | None = None) -> dict | None:
    """The resolved config `sd train` would record for this study run, as a plain dict: the
    suite's own methods, and a baseline on its core with the hyperparameters and loss scales
    its `build` fills in. None for a baseline with its own training or none (TD-MPC2, a
    policy): its config.yaml has its own layout. `values`: the run's study config
    (Study.train_config), when the caller has it already."""
    values = study.train_config(run) if values is None else values
    cfg = config_from_values(values, values.get("size", "s"))
    if run.baseline:
        from sd.baselines import core_names
        owner = study.baseline_methods()[run.method]
        if owner.name not in core_names(study.baselines_dir):
            return None
        from sd.agent.core_baselines import build_core_baseline, load_core_baseline
        name, hyper_cls, build = load_core_baseline(owner.name, study.baselines_dir)
        build_core_baseline(name, hyper_cls, build, cfg)       # fills cfg.baseline, loss scales
    return to_dict(cfg)


def config_mismatch(study, run, recorded: dict) -> str:
    """'key: recorded -> study; ...' for the keys where a run's recorded config is not the
    study's, '' when it is the study's. A full config is compared key by key (ignoring
    _IGNORED, and the mask model's path when the run has a fitted one: its digest is checked);
    a baseline with its own config layout on the keys the study sets that it records (a
    policy records no train_ratio, say), the task and seed always."""
    values = study.train_config(run)
    expected = expected_config(study, run, values)
    ignore = _IGNORED | ({"mask_model"} if run.mask_model_dir else set())
    if expected is not None:
        keys = config_differences(recorded, expected, ignore=ignore)
    else:
        expected = flatten(values)
        have = flatten(recorded)
        keys = [k for k in expected if k not in ignore and (k in have or k in ("task", "seed"))
                and have.get(k, "<missing>") != expected[k]]
    a, b = flatten(recorded), flatten(expected)
    return "; ".join(f"{k}: {a.get(k, '<missing>')!r} -> {b.get(k, '<missing>')!r}" for k in keys[:6])


def _read_evals(src: Path) -> list[dict] | str:
    """A source's eval.jsonl rows, or why they cannot be read (a `step` must be a whole
    number)."""
    try:
        rows = rundir.read_jsonl(src / rundir.EVALS, need=("step", "return_mean"))
    except (OSError, ValueError) as exc:
        return f"{rundir.EVALS}: {exc}"
    if not all(isinstance(r["step"], int) and not isinstance(r["step"], bool) for r in rows):
        return f"{rundir.EVALS}: a `step` that is not a whole number"
    return rows


def check_source(study, run, src: Path, root: Path) -> tuple[str, list[dict]]:
    """(why `src` cannot be restored as `run`, '' when it can; its evaluation rows when it
    can, for restore_run)."""
    if not (src / rundir.CONFIG).exists():
        return f"no {rundir.CONFIG}: nothing shows it is this study's run", []
    recorded = rundir.recorded_config(src)
    if recorded is None:
        return f"{rundir.CONFIG} does not parse", []
    shown = config_mismatch(study, run, recorded)
    if shown:
        return f"another config than the study's ({shown})", []
    evals = _read_evals(src)
    if isinstance(evals, str):
        return evals, []
    if not evals:
        return f"{rundir.EVALS} is empty", []
    last = max(r["step"] for r in evals)
    if last < run.settings.steps:
        return (f"its evaluations stop at {last:,} env steps, short of the study's "
                f"{run.settings.steps:,}"), []
    if run.mask_model_dir:
        from sd.masks.base import model_digest
        model = root / run.mask_model_dir
        had = recorded.get("mask_model_digest")
        if not (model / "model.json").exists():
            return (f"its mask model {run.mask_model_dir} (the fit with model.json digest {had}) "
                    f"is not here: a run on a fitted mask model restores only beside the fit it "
                    f"was trained on (a new fit is another model: its model.json records the "
                    f"fit's time), else the pipeline would fit one and train the run again"), []
        have = model_digest(model)
        if had != have:
            return (f"trained on another fit of {run.mask_model_dir} (digest {had}, the fitted "
                    f"one here {have}): its masks are not this model's"), []
    return "", evals


def restore_run(study, run, src: Path, dest: Path, evals: list[dict]) -> None:
    """Copy the small files into a folder beside `dest`, add run.yaml and `done` (from
    `evals`, the source's rows as check_source read them), rename."""
    tmp = dest.with_name(dest.name + ".restoring")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for name in rundir.SMALL_FILES:
        if (src / name).exists():
            shutil.copy2(src / name, tmp / name)
    atomic_write_text(tmp / rundir.RUN_YAML, yaml.safe_dump(study.train_config(run), sort_keys=False))
    last = max(evals, key=lambda r: r["step"])
    summary = {"task": run.task, "method": run.method, "seed": run.seed,
               "steps": int(last["step"]), "evals": len(evals),
               "final_return_mean": last["return_mean"], "restored_from": str(src.resolve())}
    atomic_write_text(tmp / rundir.DONE, json.dumps(summary, indent=1))
    if dest.exists():                    # made meanwhile (a pipeline started on it): keep it
        shutil.rmtree(tmp)
        raise UserError(f"{dest} appeared while it was being restored; left as it is")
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
        if dest.exists():
            state = "already there" if (dest / rundir.DONE).exists() else "refused"
            detail = ("" if state == "already there" else
                      "its folder holds a run that is not finished (a started or stopped run): "
                      "not overwritten")
            outcomes.append(Outcome(run.dir, state, detail, str(found[0])))
            continue
        refusals = []
        for src in found:                # the first source that passes is restored
            why, evals = check_source(study, run, src, root)
            if not why:
                break
            refusals.append(f"{src}: {why}")
        else:
            outcomes.append(Outcome(run.dir, "refused", "; ".join(refusals), str(found[0])))
            continue
        if not dry_run:
            restore_run(study, run, src, dest, evals)
        outcomes.append(Outcome(run.dir, "would restore" if dry_run else "restored",
                                f"from {src}" + (f" (refused: {'; '.join(refusals)})" if refusals else ""),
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
        lines.append("(a restored run holds no checkpoint, replay or qual/ frames, and Snakemake "
                     "does not rerun it when the study changes: delete its folder to train it)")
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
                        "docs/results/cheetah-sd (of those that hold a run, the first that passes the checks is used)")
    p.add_argument("--profile", default=DEFAULT_PROFILE, help="a study profile (`sd list profiles`)")
    p.add_argument("--root", default=".", help="the folder the profile's results path is relative "
                                               "to: where Snakemake runs (default: here)")
    p.add_argument("--dry-run", action="store_true", help="report what would be restored; write nothing")
    p.set_defaults(func=_restore)
