"""`sd status --profile NAME`: where a study stands, run by run, from its run folders alone
(no torch, no Snakemake): finished, running, stopped or not started; env steps so far, the
last evaluation, the training speed and the time left at that speed; the fitted mask
models; and the run-hours the rest of the study needs at the speeds measured so far (one
run per Snakemake job: core-hours when `train_threads` is 1).

A study that spans sessions resumes each run from its checkpoint; this is what to look at
before starting the next session's share (`snakemake -j2 ... --config profile=NAME`).

A run's train.log holds every attempt, between a dated start line and (jobs started by
this version of the rules) an end line with the command's exit status. Where the last
attempt ended, it says how: "stopped" for the run's own stop message (`sd: stopped by
SIGTERM at env step ...`), a second Ctrl-C, or a kill by a signal without a word; "failed"
for an error line (`sd: error: ...`), a traceback (its exception line is then shown) or
another non-zero status. Otherwise "running" means the run's logs (metrics.jsonl,
eval.jsonl, train.log) were written in the last `--stale` seconds (a run writes a metrics
row every `log_every` env steps, ~1.5 min in the CPU studies), and a run that is not
finished and not running is "stopped" (killed with its job: a lost machine, SIGKILL to the
group). A stopped run resumes from its last checkpoint (every `ckpt_every` env steps),
which may be a little behind its last logged step; a failed one reruns the same way once
its cause is mended. "To extend": finished below the study's budget (a raised `steps`), which the
next run resumes. "Damaged": a log with a line that does not parse before its last.
"""
from __future__ import annotations

import json
import re
import signal
import statistics
import time
from pathlib import Path

from analysis import paths
from sd.agent import rundir      # light: no torch at import

STALE_S = 600.0
LOGS = (*rundir.LOG_FILES, rundir.TRAIN_LOG)         # what a run writes as it goes
# common.smk's train_shell starts each attempt with a dated line and ends it with one holding
# the command's exit status; logs of jobs from before that end line have none.
ATTEMPT = re.compile(r"== \d{4}-\d\d-\d\dT[^\r\n]*: snakemake job[^\r\n]*")  # anywhere: a killed bar has no newline
EXITED = re.compile(r"^== \S+: exit (\d+)$")
PROG = r"^[\w./-]+(?: [\w.-]+)*: "                  # "sd", "sd train", "baselines/repo/train.py"
STOPPED = re.compile(PROG + r"stopped by SIG\w+ ")   # sd.errors.RunStopped, through exit_code
INTERRUPTED = re.compile(PROG + r"interrupted$")     # a second Ctrl-C, through exit_code
ERROR = re.compile(PROG + r"error: ")                # sd.errors.UserError (and argparse), through exit_code
EXCEPTION = re.compile(r"^[A-Za-z_][\w.]*(: |$)")     # "ValueError: ...", "KeyboardInterrupt"
TRACEBACK = "Traceback (most recent call last):"
BAR = re.compile(r"\d+%\|")                          # a tqdm progress bar's refresh
STOP_SIGNALS = {signal.SIGHUP, signal.SIGINT, signal.SIGKILL, signal.SIGTERM}  # ways to stop a job
TAIL_BYTES = 64 * 1024                               # a traceback's last attempt fits; progress bars are cut


def _rows(path: Path) -> list[dict] | None:
    """A log's rows ([] when absent), None when it is damaged (a bad line before the last)."""
    try:
        return rundir.read_jsonl(path, live=True) if path.exists() else []
    except ValueError:
        return None


def _restored(done: Path) -> bool:
    """Whether a run's `done` was written by `sd restore` (it names its source); False when
    there is none or it does not parse."""
    try:
        return "restored_from" in json.loads(done.read_text())
    except (OSError, ValueError, TypeError):
        return False


def _signal_of(status: int) -> signal.Signals | None:
    """The signal a shell's exit status 128 + N says ended the command, if any."""
    try:
        return signal.Signals(status - 128) if status > 128 else None
    except ValueError:
        return None


def _exception_line(lines: list[str]) -> tuple[str | None, bool]:
    """The last traceback's exception line ("SomeError: why": the first unindented line
    after its frames) and whether only indented lines (a message's continuation) follow it."""
    heads = [i for i, ln in enumerate(lines) if ln.strip() == TRACEBACK]
    if not heads:
        return None, False
    rest = lines[heads[-1] + 1:]
    k = next((k for k, ln in enumerate(rest) if ln.strip() and not ln[:1].isspace()), None)
    if k is None or not EXCEPTION.match(rest[k]):
        return None, False
    return rest[k].strip(), all(not ln.strip() or ln[:1].isspace() for ln in rest[k + 1:])


def last_attempt_end(train_log: Path) -> tuple[str | None, str | None]:
    """How the last attempt in a run's train.log ended: ("stopped", line) for the run's own
    stop message, a second Ctrl-C, or a kill by a signal with no word; ("failed", line) for an
    error line, a traceback's exception line, or another non-zero exit status; (None, None)
    for a run still going, an attempt that exited 0 (its `done` decides), or a log that
    cannot tell. Where train_shell wrote the attempt's exit status, that decides whether it
    ended; in an older log without one, only its last line can. Only the log's tail is read:
    progress bars (a carriage return per refresh) make it long."""
    try:
        with train_log.open("rb") as f:
            f.seek(max(f.seek(0, 2) - TAIL_BYTES, 0))
            tail = f.read().decode("utf-8", "replace")
    except OSError:
        return None, None
    starts = list(ATTEMPT.finditer(tail))
    attempt = tail[starts[-1].end():] if starts else tail      # this attempt alone (or the tail's part of it)
    lines = [ln.rstrip() for ln in re.split(r"[\r\n]", attempt) if ln.strip()]
    exits = [k for k, ln in enumerate(lines) if EXITED.match(ln)]
    if exits:                                          # ended, with its status
        status = int(EXITED.match(lines[exits[-1]]).group(1))
        said = [ln for ln in lines[:exits[-1]] if not BAR.search(ln)]     # indented as printed
        if status == 0:
            return None, None
        for ln in map(str.strip, reversed(said)):
            if STOPPED.match(ln) or INTERRUPTED.match(ln):
                return "stopped", ln
            if ERROR.match(ln):
                return "failed", ln
        exc, _ = _exception_line(said)
        if exc:
            return "failed", exc
        sig = _signal_of(status)
        line = f"exit status {status}" + (f" ({sig.name})" if sig else "")
        # killed by a stop signal without a word: resumes like a stop; else a crash (SIGSEGV, ...) or an error
        return ("stopped" if sig in STOP_SIGNALS else "failed"), line
    if not lines:
        return None, None
    last = lines[-1].strip()
    if STOPPED.match(last) or INTERRUPTED.match(last):
        return "stopped", last
    if ERROR.match(last):
        return "failed", last
    exc, only_continued = _exception_line(lines)
    if exc and only_continued:
        return "failed", exc                           # a traceback's end last: "SomeError: why" (+ its message)
    return None, None                                  # a bar or a log line last: it went on after any


def run_status(run, root: Path, now: float, stale_s: float = STALE_S) -> dict:
    """One run's state from its folder (root: the folder the study's results path is
    relative to): finished, to extend (a `done` below the study's budget: a raised budget
    resumes it), running, stopped, failed (the last attempt ended in an error: `error`
    holds its line), damaged (a log that does not parse) or not started."""
    folder = root / run.dir
    steps = run.settings.steps
    metrics, evals = _rows(folder / rundir.METRICS), _rows(folder / rundir.EVALS)
    damaged = metrics is None or evals is None
    metrics, evals = metrics or [], evals or []
    logged = [r["step"] for r in (metrics[-1:] + evals[-1:]) if "step" in r]
    step = int(max(logged)) if logged else 0
    speeds = [r["fps"] for r in metrics if r.get("fps")]    # a row without one: e.g. a peer's episode row
    written = [p.stat().st_mtime for p in (folder / name for name in LOGS) if p.exists()]
    ended, line = last_attempt_end(folder / rundir.TRAIN_LOG)
    if damaged:
        state = "damaged"
    elif (folder / rundir.DONE).exists():
        state = "finished" if step >= steps else "to extend"
    elif ended:
        state = ended                                  # said so in train.log: no need to wait --stale
    elif written and now - max(written) <= stale_s:
        state = "running"
    elif written:
        state = "stopped"                              # rows or only a train.log: a start that stopped
    else:
        state = "not started"
    fps = speeds[-1] if speeds else None
    left = 0 if state == "finished" else max(steps - step, 0)
    return {"experiments": list(run.experiments), "task": run.task, "method": run.method,
            "seed": run.seed, "dir": run.dir, "state": state,
            "error": line if state == "failed" else None,
            "restored": _restored(folder / rundir.DONE), "step": step, "steps": steps,
            "left": left, "last_eval": ({"step": evals[-1]["step"], "return": evals[-1]["return_mean"]}
                                        if evals else None),
            "env_steps_per_s": fps, "eta_s": 0.0 if not left else left / fps if fps else None}


STATES = ("finished", "to extend", "running", "stopped", "failed", "damaged", "not started")


def study_status(study, root: Path = Path("."), now: float | None = None,
                 stale_s: float = STALE_S) -> dict:
    """Every run of the study (config order) and every mask model it fits, with totals."""
    now = time.time() if now is None else now
    runs = [run_status(r, root, now, stale_s) for r in study.runs.values()]
    masks = []
    for task, model, n, seed in study.mask_fits():
        folder = paths.mask_model_dir(task, model, n, seed, study.results)
        masks.append({"task": task, "model": f"{model}-{n}", "seed": seed, "dir": folder,
                      "fitted": (root / folder / "model.json").exists()})
    # time left: each unfinished run at its own measured speed, a run without one at the
    # median speed of the same method's runs that have one (evaluation time not counted);
    # a method that logs no speed (the random baseline) is left out and counted
    by_method: dict[str, list[float]] = {}
    for r in runs:
        if r["env_steps_per_s"]:
            by_method.setdefault(r["method"], []).append(r["env_steps_per_s"])
    run_s, unknown = 0.0, 0
    for r in runs:
        rate = r["env_steps_per_s"] or (statistics.median(by_method[r["method"]])
                                        if r["method"] in by_method else None)
        if r["left"] and rate:
            run_s += r["left"] / rate
        elif r["left"]:
            unknown += 1
    counts = {s: sum(r["state"] == s for r in runs) for s in STATES}
    return {"profile": study.profile, "results": str(root / study.results), "runs": runs,
            "mask_models": masks, "counts": counts, "run_hours_left": run_s / 3600,
            "runs_without_speed": unknown}


def _hours(seconds: float | None) -> str:
    if seconds is None:
        return "?"
    minutes = round(seconds / 60)
    return f"{minutes // 60}:{minutes % 60:02d}"


def format_status(status: dict, jobs: int = 2) -> str:
    header = ("experiment", "task", "method", "seed", "state", "env steps", "last eval", "env steps/s", "left")
    lines = []
    for r in status["runs"]:
        ev = r["last_eval"]
        state = r["state"] + (" (restored)" if r.get("restored") else "")   # `sd restore`: no checkpoint
        lines.append((",".join(r["experiments"]), r["task"], r["method"], str(r["seed"]), state,
                      f"{r['step']:,} / {r['steps']:,}",
                      f"{ev['return']:.1f} @ {ev['step']:,}" if ev else "-",
                      f"{r['env_steps_per_s']:.1f}" if r["env_steps_per_s"] else "-",
                      _hours(r["eta_s"]) if r["left"] else "-"))
    widths = [max(len(row[i]) for row in [header, *lines]) for i in range(len(header))]
    out = [f"study {status['profile']} ({status['results']})",
           "  ".join(h.ljust(w) for h, w in zip(header, widths))]
    out += ["  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in lines]
    c = status["counts"]
    out.append(f"{len(status['runs'])} runs: {c['finished']} finished, {c['running']} running, "
               f"{c['stopped']} stopped (each resumes from its checkpoint), {c['not started']} not started"
               + (f", {c['to extend']} to extend (finished below the budget)" if c["to extend"] else "")
               + (f", {c['failed']} failed (below)" if c["failed"] else "")
               + (f", {c['damaged']} damaged (a log that does not parse)" if c["damaged"] else ""))
    out += [f"failed: {r['dir']}: {r['error']}" for r in status["runs"] if r["state"] == "failed"]
    if status["mask_models"]:
        fitted = sum(m["fitted"] for m in status["mask_models"])
        out.append(f"mask models: {fitted} of {len(status['mask_models'])} fitted"
                   + "".join(f"; missing {m['dir']}" for m in status["mask_models"] if not m["fitted"]))
    left = status["run_hours_left"]
    if left:
        note = (f" ({status['runs_without_speed']} run(s) with no speed measured for their method "
                f"not counted)" if status["runs_without_speed"] else "")
        out.append(f"left: ~{left:.1f} run-hours of training at the speeds measured so far, "
                   f"~{left / jobs:.1f} h on -j{jobs} (evaluations not counted){note}")
    elif status["runs_without_speed"]:
        out.append(f"left: {status['runs_without_speed']} run(s), no speed measured yet")
    return "\n".join(out)


def _status(args) -> int:
    from analysis.study import load_study
    from sd.atomic import atomic_write_text
    from sd.errors import UserError

    if not Path(args.root).is_dir():     # a typo would read as "nothing started yet"
        raise UserError(f"--root {args.root}: no such folder")
    study = load_study({"profile": args.profile})
    status = study_status(study, Path(args.root), stale_s=args.stale)
    print(format_status(status, args.jobs))
    if args.json:
        atomic_write_text(Path(args.json), json.dumps(status, indent=1))
    return 0


def register(sub, bench) -> None:
    from analysis.study import DEFAULT_PROFILE

    p = sub.add_parser("status", help="where a study stands: each run finished, running, stopped, "
                                      "failed or not started, its last evaluation and time left",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("--profile", default=DEFAULT_PROFILE, help="a study profile (`sd list profiles`)")
    p.add_argument("--root", default=".", help="the folder the profile's results path is relative "
                                               "to: where Snakemake ran (default: here)")
    p.add_argument("--stale", type=float, default=STALE_S,
                   help="seconds without a log write after which a run counts as stopped")
    p.add_argument("--jobs", type=int, default=2, help="parallel runs for the time estimate")
    p.add_argument("--json", default=None, help="also write the status as JSON here")
    p.set_defaults(func=_status)
