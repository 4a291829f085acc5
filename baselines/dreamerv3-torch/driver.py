"""Train NM512/dreamerv3-torch (a second DreamerV3 v1 implementation, MIT) at this suite's
configuration and write its evaluations as a run folder of ours, so the same tables and
figure code read both. Its code stays in its own checkout; this script only drives it.

    git clone https://github.com/NM512/dreamerv3-torch DIR      # read at commit 6ef8646
    python baselines/dreamerv3-torch/driver.py --repo DIR --profile learn-check \\
        --task dmc/cheetah-run --seed 0 --out results/peer/dmc-cheetah-run/dreamerv3-torch/seed0
    python baselines/dreamerv3-torch/driver.py --repo DIR --size tiny --steps 2000 --prefill 1000 \\
        --eval-every 1000 --eval-episodes 1 --batch 4x16 --out /tmp/peer-smoke
    python baselines/dreamerv3-torch/driver.py --out RUN --convert-only   # re-read its logs only

The budget comes from a study profile's `run:` block (configs/study/NAME.yaml: size,
steps, prefill, train_ratio, eval_every, eval_episodes, ..., and `set:` overrides), from
explicit flags (which win over the profile), or from our defaults. It is resolved into our
RunConfig (sd.agent.config.make_config) and then mapped onto the peer's config keys
(`peer_overrides`, recorded in <out>/config.yaml with the mapping and every difference
noted). `--peer-set key=value` sets a peer key directly (e.g. `--peer-set pretrain=0`).

Run folder (<out>): config.yaml, provenance.json (peer commit), peer_logdir/ (the peer's
own logdir: metrics.jsonl, train_eps/, eval_eps/, latest.pt, tensorboard events),
peer.log (its stdout/stderr), eval.jsonl and metrics.jsonl (its evaluations and training
metrics under our names, analysis/peer_logs.py; rewritten atomically as they appear), and
`done` last (JSON summary), only once the final evaluation (step >= --steps) is logged.
Rerunning the same command resumes: the peer reloads <logdir>/latest.pt itself. SIGTERM
(or Ctrl-C) to this script stops the peer first and exits with one line and 143 (130);
the resume then starts from the peer's last save, not from the stop (below).

How the peer counts (file:line at commit 6ef8646):
- Env steps are frames: `steps`, `eval_every`, `log_every`, `time_limit` are given in
  frames and divided by action_repeat (dreamer.py:213-216); its logger step is
  action_repeat x policy steps (dreamer.py:82-83, 224, 281). So its metrics.jsonl "step"
  is in frames, the unit of our eval.jsonl, and needs no conversion.
- `prefill` is NOT divided: it is policy steps (dreamer.py:252, count_steps at 136-137
  counts policy steps; logger.step += prefill * action_repeat at 281). We pass
  ceil(our prefill frames / action_repeat), as our loop does (sd/agent/run.py: UpdateSchedule).
- Train ratio: one update every batch_size*batch_length/train_ratio policy steps
  (dreamer.py:34-35 with tools.Every, tools.py:842-855; steps counted at dreamer.py:82):
  updates per decision = train_ratio/(B*T), the same definition as ours, passed unchanged.
  Differences: the first training call does `pretrain` (default 100) updates at once
  (dreamer.py:36, 61-64; not repeated on resume, 299); ours has no such burst.
- Its budget includes the prefill (agent._step starts at the prefill, dreamer.py:41).
- Evaluation: before each block of eval_every policy steps, eval_episode_num episodes with
  the actor's mode (dreamer.py:97-99, 302-315), so at frames prefill + k*eval_every; ours
  evaluates at 0, eval_every, ... (at episode ends) with a sampled policy by default. The
  loop runs while step < steps + eval_every (dreamer.py:302), i.e. it trains eval_every
  more steps after the last evaluation; this script stops it once an evaluation at
  step >= steps is logged (nothing logged after it would change).
- Its logger (tools.py:77-85) appends {"step", ...scalars} to <logdir>/metrics.jsonl; an
  evaluation row holds eval_return (mean over the episodes), eval_length (policy steps, as
  our length_mean), eval_episodes (tools.py:226-243). Per-episode returns are not logged,
  but every eval episode is saved as eval_eps/<YYYYmmddTHHMMSS>-<uuid>-<len>.npz
  (tools.py:205, 295-306; wrappers.py:108-117); `eval_rows` (analysis/peer_logs.py) recovers the per-episode list
  from them when the window of eval_episodes files matches the logged mean, else
  `returns` is [return_mean].
- Resume: latest.pt in the logdir is loaded (dreamer.py:295-299), the step is recounted
  from the saved train episodes (dreamer.py:222), and it evaluates again at that step.
  latest.pt is written only after each eval_every block, so the episodes saved after it
  would count as steps done and sit in replay while the reloaded agent never trained on
  them: up to eval_every frames of updates lost per stop (its update schedule restarts at
  the recounted step, dreamer.py:34-35). Before a resume this script moves them aside to
  <logdir>/train_eps_after_ckpt/ (`set_aside_unsaved_episodes`), so the peer resumes at its
  checkpoint: the recount then misses only the episode in progress at the save (its frames
  are collected again; at most one episode's updates are made twice), and the re-evaluation
  at the recounted step replaces the evaluation rows from that step on (`eval_rows`). A run
  stopped before its first save is refused (check_resumable).
- Env: its own DMC wrapper (envs/dmc.py; clean DMC, no video backgrounds, camera 0 except
  quadruped), seeded seed+0 for both the train and the eval env (dreamer.py:152, 238-239);
  its replay sampler uses a fixed seed 0 (tools.py:323-324).

Packages: the peer's requirements (gym, ruamel.yaml, moviepy) are not needed. ruamel.yaml
is only used by dreamer.py's __main__ (we call dreamer.main directly); `gym` (only its
spaces and Wrapper) is provided from gymnasium when not installed; videos are only
TensorBoard logging, so Logger.video is a no-op and video_pred_log is off (no moviepy).
dreamer.py forces MUJOCO_GL=osmesa on import (dreamer.py:7); the caller's value (egl by
default) is put back before dm_control loads. To use the real packages instead:
`pip install gym==0.26.2 ruamel.yaml moviepy`.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import threading
import time
import types
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]     # the repository: sd and analysis (run as a script)
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from analysis.peer_logs import eval_rows as convert, metrics_rows  # noqa: E402,F401  (light: no torch)
from sd.agent import rundir  # noqa: E402
from sd.runtime import load_sibling  # noqa: E402

NAME = "dreamerv3-torch"                   # the folder's name: the prefix of its one-line ends
PEER = "NM512/dreamerv3-torch"
LOGDIR = "peer_logdir"
CHILD_CONFIG = "peer_config.json"
POLL_S = 5.0                               # seconds between looks at the peer's log
PRINT_S = 30.0                             # seconds between progress lines


# This folder's other files, loaded by path under names of their own (the folder is not on
# sys.path, and the peer's checkout goes first on it in the child).
config_map = load_sibling(__file__, "peer_config", "dreamerv3_torch_peer_config")   # ours -> the peer's keys
repair = load_sibling(__file__, "peer_logdir", "dreamerv3_torch_peer_logdir")       # its logdir before a resume
UsageError = config_map.UsageError          # = sd.errors.UserError


# ---------------------------------------------------------------------------- converter

def write_jsonl(path: Path, rows: list[dict]) -> None:
    from sd.atomic import atomic_write_text

    atomic_write_text(path, "".join(json.dumps(r) + "\n" for r in rows))


def write_eval(out: Path, rows: list[dict]) -> None:
    write_jsonl(out / rundir.EVALS, rows)


# -------------------------------------------------------------------------------- child

def _gym_from_gymnasium() -> types.ModuleType:
    """The part of gym the peer's DMC path uses: gym.spaces and gym.Wrapper (attribute
    access falls through to the wrapped env)."""
    import gymnasium

    gym = types.ModuleType("gym")
    gym.spaces = gymnasium.spaces

    class Wrapper:
        def __init__(self, env):
            self.env = env

        def __getattr__(self, name):
            if name.startswith("__") or "env" not in self.__dict__:
                raise AttributeError(name)
            return getattr(self.__dict__["env"], name)

        def step(self, action):
            return self.env.step(action)

        def reset(self):
            return self.env.reset()

        def close(self):
            close = getattr(self.env, "close", None)
            return close() if close else None

    gym.Wrapper = Wrapper
    return gym


def child(config_path: Path) -> int:
    """Run dreamer.main(config) in this process (started by `run` with the thread env)."""
    payload = json.loads(config_path.read_text())
    repo, config, threads = Path(payload["repo"]), payload["config"], payload["threads"]
    mujoco_gl = os.environ.get("MUJOCO_GL", "egl")
    from sd.runtime import configure_process
    configure_process()            # our allocator and OpenMP settings, as for our own runs
    import torch
    import warnings

    warnings.filterwarnings("ignore", category=FutureWarning)   # its torch.cuda.amp calls
    torch.set_num_threads(threads)
    try:
        import gym  # noqa: F401
    except ImportError:
        sys.modules["gym"] = _gym_from_gymnasium()
        sys.modules["gym.spaces"] = sys.modules["gym"].spaces
    try:
        import ruamel.yaml  # noqa: F401
    except ImportError:                              # only dreamer.py's __main__ uses it
        for name in ("ruamel", "ruamel.yaml"):
            sys.modules.setdefault(name, types.ModuleType(name))
    sys.path.insert(0, str(repo))
    import dreamer
    import tools

    os.environ["MUJOCO_GL"] = mujoco_gl              # dreamer.py:7 sets osmesa
    if mujoco_gl == "egl":
        os.environ["PYOPENGL_PLATFORM"] = "egl"
    tools.Logger.video = lambda self, name, value: None   # TensorBoard videos need moviepy
    namespace = argparse.Namespace(**{k: tools.args_type(v)(v) for k, v in config.items()})
    print(f"peer: dreamer.main at {repo}, torch threads {torch.get_num_threads()}", flush=True)
    dreamer.main(namespace)
    return 0


# --------------------------------------------------------------------------------- main

def _git(repo: Path, *args) -> str | None:
    try:
        res = subprocess.run(["git", *args], cwd=repo, capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return res.stdout.strip() if res.returncode == 0 else None


def _provenance(repo: Path, threads: int) -> dict:
    import torch

    return {"peer": PEER, "peer_repo": str(repo.resolve()), "peer_commit": _git(repo, "rev-parse", "HEAD"),
            "peer_dirty": bool(_git(repo, "status", "--porcelain", "--untracked-files=no")),
            "git_commit": _git(ROOT, "rev-parse", "HEAD"), "python": platform.python_version(),
            "torch": torch.__version__, "host": platform.node(), "threads": threads,
            "start_time": time.strftime("%Y-%m-%dT%H:%M:%S%z")}


_REFRESHED: dict[Path, tuple] = {}      # peer log -> ((size, mtime), its evaluation rows)


def _refresh(out: Path, logdir: Path) -> list[dict]:
    """eval.jsonl and metrics.jsonl of <out> from the peer's log, rewritten only when the log
    has changed since the last call (it is polled every POLL_S seconds) -> evaluation rows."""
    metrics = logdir / "metrics.jsonl"
    if not metrics.is_file():
        return []
    stat = metrics.stat()
    seen = _REFRESHED.get(metrics)
    if seen is not None and seen[0] == (stat.st_size, stat.st_mtime_ns):
        return seen[1]
    rows = convert(metrics, logdir / "eval_eps")
    write_eval(out, rows)
    write_jsonl(out / rundir.METRICS, metrics_rows(metrics))   # its training metrics, our names
    _REFRESHED[metrics] = ((stat.st_size, stat.st_mtime_ns), rows)
    return rows


def _last_step(logdir: Path) -> int | None:
    try:
        rows = rundir.read_jsonl(logdir / "metrics.jsonl", live=True)
    except (OSError, ValueError):
        return None
    return int(rows[-1]["step"]) if rows and "step" in rows[-1] else None


class _Terminated(Exception):
    """SIGTERM to the driver (a scheduler's stop, or a study's stop.sh)."""


def _raise_terminated(signum, frame):
    raise _Terminated(signum)


def _train(args, out: Path, logdir: Path, target: int) -> tuple[int, bool]:
    """Run the peer in a child process until it exits or has logged an evaluation at
    step >= target (then stop it) -> (its exit status, whether we stopped it). Ctrl-C or
    SIGTERM to this process stops the child first (SIGTERM; it keeps what it last saved)
    and then raises KeyboardInterrupt or _Terminated."""
    env = {**os.environ, "OMP_NUM_THREADS": str(args.threads), "MKL_NUM_THREADS": str(args.threads),
           "PYTHONUNBUFFERED": "1"}
    env.setdefault("MUJOCO_GL", "egl")
    start, stopped, printed = time.time(), False, 0.0
    with (out / "peer.log").open("a") as log:
        proc = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--child",
                                 str(out / CHILD_CONFIG)], env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True, bufsize=1)
        def pump():
            for line in proc.stdout:
                log.write(line)
                log.flush()
                if not args.quiet:
                    sys.stdout.write(line)
                    sys.stdout.flush()

        reader = threading.Thread(target=pump, daemon=True)
        reader.start()
        previous = signal.signal(signal.SIGTERM, _raise_terminated)
        try:
            while proc.poll() is None:
                time.sleep(POLL_S)
                rows = _refresh(out, logdir)
                if time.time() - printed >= PRINT_S:
                    printed = time.time()
                    step = _last_step(logdir)
                    last = f", last eval {rows[-1]['return_mean']:.1f} at {rows[-1]['step']}" if rows else ""
                    print(f"[peer] step {step if step is not None else 0}/{target} frames, "
                          f"{len(rows)} evals{last}, {time.time() - start:.0f} s", file=sys.stderr, flush=True)
                if rows and rows[-1]["step"] >= target and proc.poll() is None:
                    stopped = True          # its loop would train eval_every more steps
                    proc.send_signal(signal.SIGTERM)
                    try:
                        proc.wait(timeout=60)
                    except subprocess.TimeoutExpired:
                        proc.kill()
        except (KeyboardInterrupt, _Terminated):
            proc.send_signal(signal.SIGTERM)
            proc.wait()
            raise
        finally:
            signal.signal(signal.SIGTERM, previous)
        rc = proc.wait()
        reader.join(timeout=10)
    return rc, stopped


def run(args) -> int:
    import yaml
    from sd.atomic import atomic_write_json, atomic_write_text

    repo, out = args.repo, args.out
    if repo is None or not (repo / "dreamer.py").is_file() or not (repo / "configs.yaml").is_file():
        raise UsageError(f"--repo {repo or '(none given)'}: not a dreamerv3-torch checkout (needs dreamer.py and configs.yaml; "
                         f"git clone https://github.com/NM512/dreamerv3-torch DIR; in a study, "
                         f"export SD_PEER_DREAMERV3_TORCH=DIR)")
    if (out / rundir.DONE).is_file():
        print(f"{out}: already done ({out / 'done'}); delete it to train again")
        return 0
    repair.check_resumable((out / LOGDIR).resolve())
    cfg, default_cfg, source = config_map.resolve_ours(args)
    overrides, mapping, notes = config_map.peer_overrides(cfg, default_cfg, args.task)
    config_map.merge(overrides, config_map.parse_peer_sets(args.peer_set))
    if args.peer_set:
        mapping.append("--peer-set: " + ", ".join(args.peer_set))
    logdir = (out / LOGDIR).resolve()
    config = config_map.peer_config(repo, overrides, logdir)
    from sd.agent.config import to_dict

    record = {"peer": PEER, "task": args.task, "seed": args.seed, "threads": args.threads,
              "eval_policy": "mode",            # its evaluation acts with the actor's mode (dreamer.py:97-99)
              "peer_config": config, "peer_overrides": overrides, "mapping": mapping,
              "notes": notes, "ours": to_dict(cfg), "source": source}
    old = out / rundir.CONFIG
    if old.is_file() and (logdir / "latest.pt").is_file():
        before = (yaml.safe_load(old.read_text()) or {}).get("peer_config") or {}
        changed = sorted(k for k in set(config_map.flat(before)) | set(config_map.flat(config))
                         if k not in ("steps", "logdir") and config_map.flat(before).get(k) != config_map.flat(config).get(k))
        if changed:
            raise UsageError(f"{out} holds a peer run with other settings ({', '.join(changed)}); "
                             f"use another --out or delete it")
    out.mkdir(parents=True, exist_ok=True)
    print("peer config (ours -> dreamerv3-torch):")
    for line in mapping:
        print(f"  {line}")
    for line in notes:
        print(f"  note: {line}")
    atomic_write_text(out / rundir.CONFIG, yaml.safe_dump(record, sort_keys=False))
    prov = _provenance(repo, args.threads)
    old_prov = out / rundir.PROVENANCE
    if (logdir / "latest.pt").is_file() and old_prov.is_file():
        first = json.loads(old_prov.read_text())
        moved = repair.set_aside_unsaved_episodes(logdir, int(config["eval_every"]) // int(config["action_repeat"]))
        if repair.cut_half_written_line(logdir / "metrics.jsonl"):
            print(f"cut a half-written last line off {logdir / 'metrics.jsonl'}")
        prov = {**first, "resumes": first.get("resumes", []) + [{**prov, "episodes_set_aside": len(moved)}]}
        print(f"resuming from {logdir / 'latest.pt'}" + (
            f"; {len(moved)} train episodes saved after it set aside in {moved[0].parent}" if moved else ""))
    atomic_write_json(old_prov, prov)
    atomic_write_json(out / CHILD_CONFIG, {"repo": str(repo.resolve()), "config": config,
                                           "threads": args.threads})
    start, target = time.time(), cfg.steps
    rows = _refresh(out, logdir)
    if rows and rows[-1]["step"] >= target:     # evaluated to the end before a crash
        rc, stopped = None, False
        print(f"{logdir}: already evaluated at step {rows[-1]['step']} >= {target}; not training")
    else:
        try:
            rc, stopped = _train(args, out, logdir, target)
        except _Terminated as stop:
            _refresh(out, logdir)
            then = ("a rerun of the same command resumes from the last one" if (logdir / "latest.pt").is_file()
                    else f"it had not saved one yet, so a rerun is refused: delete {out} to start again")
            print(f"{NAME}: stopped by SIGTERM at frame {_last_step(logdir) or 0:,}; "
                  f"the peer saves latest.pt after each eval_every block ({config['eval_every']} "
                  f"frames), and {then}", file=sys.stderr)
            return 128 + stop.args[0]
    rows = _refresh(out, logdir)
    wall = time.time() - start
    finished = bool(rows) and rows[-1]["step"] >= target
    if not finished:
        print(f"peer run ended (exit {rc}) before an evaluation at step >= {target}; "
              f"see {out / 'peer.log'}; rerun to resume", file=sys.stderr)
        return rc if rc and rc > 0 else 1
    summary = {"peer": PEER, "peer_commit": prov.get("peer_commit"), "evaluations": len(rows),
               "final_step": rows[-1]["step"], "final_return": rows[-1]["return_mean"],
               "wall_s": wall, "peer_exit": rc, "stopped_after_final_eval": stopped}
    atomic_write_json(out / rundir.DONE, summary)       # last: the run is complete
    print(f"done: {len(rows)} evaluations, final return {rows[-1]['return_mean']:.1f} at step "
          f"{rows[-1]['step']}, {wall:.0f} s -> {out / 'eval.jsonl'}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repo", type=lambda v: Path(v) if v else None, help="checkout of NM512/dreamerv3-torch")
    p.add_argument("--out", type=Path, help="run folder to write")
    p.add_argument("--task", default="dmc/cheetah-run")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--profile", help="study profile (configs/study/NAME.yaml or a path) whose run: block sets the budget")
    p.add_argument("--size", help="size preset (sd.agent.config.SIZES)")
    p.add_argument("--steps", type=int, help="env steps (frames), prefill included")
    p.add_argument("--prefill", type=int, help="env steps (frames) of random actions")
    p.add_argument("--train-ratio", type=float, help="replayed steps per decision")
    p.add_argument("--batch", help="BxT replay batch, e.g. 16x64")
    p.add_argument("--eval-every", type=int, help="env steps (frames) between evaluations")
    p.add_argument("--eval-episodes", type=int)
    p.add_argument("--action-repeat", type=int)
    p.add_argument("--device", choices=("cpu", "cuda"))
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="our config key (as sd train --set)")
    p.add_argument("--peer-set", action="append", metavar="KEY=VALUE", help="a peer config key, e.g. pretrain=0")
    p.add_argument("--threads", type=int, default=1, help="torch/OpenMP threads of the peer")
    p.add_argument("--quiet", action="store_true", help="peer output to <out>/peer.log only")
    p.add_argument("--convert-only", action="store_true", help="only rewrite <out>/eval.jsonl and metrics.jsonl from peer_logdir")
    p.add_argument("--child", type=Path, help=argparse.SUPPRESS)
    return p


def main(argv=None) -> int:
    from sd.errors import exit_code

    args = build_parser().parse_args(argv)
    if args.child:
        return child(args.child)

    def body():
        if args.out is None:
            raise UsageError("--out is required")
        if args.convert_only:
            logdir = args.out / LOGDIR
            if not (logdir / "metrics.jsonl").is_file():
                raise UsageError(f"{logdir / 'metrics.jsonl'}: missing")
            rows = _refresh(args.out, logdir)
            print(f"{len(rows)} evaluations -> {args.out / 'eval.jsonl'}")
            return 0
        return run(args)

    return exit_code(NAME, body)


if __name__ == "__main__":
    sys.exit(main())
