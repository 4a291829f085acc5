"""The run folder's contract: the files a training run writes in
results/<profile>/runs/<task>/<method>/seed<k>/ (`sd train` and every baseline's command),
how its logs are read, and which config may resume or reuse a folder. Writers, the
pipeline's rules, `sd status` and the analysis all ask this module (torch-free), so a name
is spelt once.

    run.yaml         the settings the pipeline asked for (workflow/rules/common.smk)
    config.yaml      the resolved config: the RunConfig, plus method_spec, env and derived
    provenance.json  machine, code and library versions; one entry per resume
    metrics.jsonl    a training row every log_every env steps
    eval.jsonl       a row per evaluation
    train.log        what every attempt printed (a dated line starts each)
    tb/ qual/ ckpt/  TensorBoard scalars, qualitative PNGs, the resume checkpoint and replay
    done             written last and atomically: the run is complete (its JSON summary)
"""
from __future__ import annotations

import json
from pathlib import Path

import yaml

from sd.agent.config import RESUMABLE_CHANGES, config_differences, flatten, to_dict
from sd.atomic import atomic_write_text
from sd.errors import UserError

RUN_YAML = "run.yaml"
CONFIG = "config.yaml"
PROVENANCE = "provenance.json"
METRICS = "metrics.jsonl"
EVALS = "eval.jsonl"
TRAIN_LOG = "train.log"
TB_DIR, QUAL_DIR, CKPT_DIR = "tb", "qual", "ckpt"
LATEST_CKPT = "latest.pt"        # in CKPT_DIR: what a resume loads
DONE = "done"
LOG_FILES = (METRICS, EVALS)     # JSONL logs, cut back to a checkpoint's offsets on resume
SMALL_FILES = (EVALS, METRICS, CONFIG, PROVENANCE)   # what docs/results/ keeps of a run
RESOLVED_KEYS = ("method_spec", "env", "derived")    # what config.yaml adds to the RunConfig


class RunLogError(ValueError):
    """A run's log is malformed (names the file and line)."""


def read_jsonl(path, *, live: bool = False, need: tuple[str, ...] = ()) -> list[dict]:
    """The rows of a JSONL log, each a JSON object holding the keys in `need`. `live`: a log
    that may still be appended to (ours while a run goes on, or a peer's), whose last line
    is left out when it does not parse (half written). Any other bad line is a RunLogError
    naming the file and line."""
    path = Path(path)
    lines = path.read_text().split("\n")
    rows = []
    for lineno, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as exc:
            if live and all(not rest.strip() for rest in lines[lineno:]):
                break                             # the last line, half written
            raise RunLogError(f"{path}:{lineno}: not JSON ({exc.msg})") from None
        if not isinstance(row, dict) or any(key not in row for key in need):
            what = "an object" + (f" with {', '.join(map(repr, need))}" if need else "")
            raise RunLogError(f"{path}:{lineno}: expected {what}")
        rows.append(row)
    return rows


def recorded_config(out: Path) -> dict | None:
    """The RunConfig part of a folder's config.yaml; None when there is none to read (no
    file, or one that does not parse: an older layout, or a half-made folder)."""
    try:
        old = yaml.safe_load((Path(out) / CONFIG).read_text())
    except (OSError, yaml.YAMLError):
        return None
    if not isinstance(old, dict):
        return None
    return {k: v for k, v in old.items() if k not in RESOLVED_KEYS}


def config_changes(old: dict, new: dict, ignore=RESUMABLE_CHANGES) -> str:
    """'key: old -> new; ...' for the (first 8) keys that differ between two configs (as
    dicts), leaving out those in `ignore`; '' when none differ."""
    diffs = config_differences(old, new, ignore=ignore)
    a, b = flatten(old), flatten(new)
    return "; ".join(f"{k}: {a.get(k)!r} -> {b.get(k)!r}" for k in diffs[:8])


def check_resumable(ckpt_path: Path, ckpt_config: dict, cfg) -> None:
    """A checkpoint resumes only the config that wrote it, up to RESUMABLE_CHANGES (the
    budget, device, threads, ...: they change no result): anything else is a UserError
    naming the differing keys."""
    shown = config_changes(ckpt_config, to_dict(cfg))
    if shown:
        raise UserError(f"checkpoint {ckpt_path} is from another config ({shown}); "
                        f"use another --out or delete {Path(ckpt_path).parent.parent} to start over")


def extendable(out: Path, cfg, done_steps: int) -> bool:
    """A finished run that kept its checkpoint (keep_checkpoint), asked for more steps than
    it ran with an otherwise equal config: it continues from that checkpoint."""
    out = Path(out)
    if not (out / CKPT_DIR / LATEST_CKPT).exists() or cfg.steps <= done_steps:
        return False
    old = recorded_config(out)
    return old is not None and not config_changes(old, to_dict(cfg))


def check_reusable(out: Path, cfg) -> None:
    """A finished run is reused only by the config that made it: asking a folder that holds
    a finished 3,000-step run for 24,000 steps (or another size, method, ...) is a UserError,
    never a silent reuse of the old numbers. A longer run is reused at a shorter budget: its
    evaluations up to that budget are the numbers a run of it would give (nothing before an
    evaluation depends on the budget), and the analysis reads a run only up to its study's
    budget (a learn-check run copied into a shorter study; `sd restore`)."""
    old = recorded_config(out)
    if old is None:
        return                                   # an older layout: nothing to compare
    longer = isinstance(old.get("steps"), int) and old["steps"] >= cfg.steps
    shown = config_changes(old, to_dict(cfg), ignore=RESUMABLE_CHANGES - ({"steps"} if not longer else set()))
    if shown:
        raise UserError(f"{out} holds a finished run of another config ({shown}); "
                        f"use another --out or delete {out} to run it again")


def write_config(out: Path, resolved: dict) -> None:
    """config.yaml: the resolved config (the RunConfig as a dict, plus RESOLVED_KEYS)."""
    atomic_write_text(Path(out) / CONFIG, yaml.safe_dump(resolved, sort_keys=False))


def record_provenance(out: Path, prov: dict, resumed_from: int | None = None) -> None:
    """provenance.json: the first attempt's facts, and `resumes` with each later attempt's
    own facts and the env step it resumed from (`resumed_from`; None: a fresh start)."""
    path = Path(out) / PROVENANCE
    if resumed_from is not None and path.exists():
        first = json.loads(path.read_text())
        prov = {**first, "resumes": first.get("resumes", []) + [{**prov, "from_step": resumed_from}]}
    atomic_write_text(path, json.dumps(prov, indent=1))


def qualitative_png(out: Path, step: int) -> Path:
    """Where the qualitative picture of the evaluation at env step `step` goes."""
    return Path(out) / QUAL_DIR / f"step{step:08d}.png"


def drop_qualitative(out: Path, after: int) -> None:
    """Remove the qualitative PNGs of evaluations after env step `after` (all of them for a
    fresh run: after=-1): a folder started over, or resumed from an earlier checkpoint,
    shows only pictures of the run it holds, as its logs are cut back to it."""
    for png in (Path(out) / QUAL_DIR).glob("step*.png"):
        if png.stem[4:].isdigit() and int(png.stem[4:]) > after:
            png.unlink()
