"""A baseline that is only a policy (random, a constant action, a scripted controller),
evaluated as `sd train` evaluates: at env steps 0, K, 2K, ... <= --steps, each time
--eval-episodes episodes on the distracted test split. It writes the run-folder contract
(baselines/README.md): config.yaml, provenance.json, eval.jsonl, then `done`. Torch-free.

Such a folder's script is a few lines (baselines/random/evaluate.py):

    def make_policy(action_space, rng):          # -> policy(obs) -> action
        return lambda obs: rng.uniform(-1.0, 1.0, action_space.shape).astype(np.float32)

    if __name__ == "__main__":
        sys.exit(main("random", make_policy))

`rng` is the run's np.random.Generator (seeded with --seed), shared by every episode.
"""
from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np


def episode(env, policy, limit: int) -> tuple[float, int, bool | None]:
    """One episode -> (return, length in agent steps, success), cut at `limit` agent steps
    as `sd train --set episode_limit=N` does (0: the task's own length). Success, as the
    agent's evaluation counts it: Meta-World reported success at any step; None elsewhere."""
    obs, info = env.reset()
    success = None if info.get("success") is None else bool(info["success"])
    total, steps, done = 0.0, 0, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        if info.get("success") is not None:
            success = bool(success) or bool(info["success"])
        total += float(reward)
        steps += 1
        done = terminated or truncated or (limit and steps >= limit)
    return total, steps, success


def parser(name: str, description: str | None = None) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=f"baselines/{name}/evaluate.py",
                                description=description or f"evaluate the {name} policy baseline")
    p.add_argument("--task", required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--steps", type=int, required=True, help="the run's env-step budget")
    p.add_argument("--eval-every", type=int, required=True)
    p.add_argument("--eval-episodes", type=int, required=True)
    p.add_argument("--render-quality", default="default")
    p.add_argument("--episode-limit", type=int, default=0,
                   help="agent steps per episode (as sd train's episode_limit); 0 = the task's own")
    p.add_argument("--videos", default=None, metavar="DIR",
                   help="background videos (a folder; sd train's --videos); default: the builtin clips")
    p.add_argument("--out", required=True)
    return p


def main(name: str, make_policy: Callable, argv=None, description: str | None = None) -> int:
    """Parse the flags, evaluate `make_policy(action_space, rng)` on the task's distracted
    test split at every evaluation step, and write the run folder."""
    args = parser(name, description).parse_args(argv)

    import sd.envs
    from sd.agent import rundir
    from sd.atomic import atomic_write_text as atomic_write   # 0644, no temp file left on error
    from sd.errors import UserError

    try:
        # Test videos and a seed offset, as evaluation of a trained agent uses.
        env = sd.envs.make(args.task, distracted=True, split="test", seed=10_000 + args.seed,
                           render_quality=args.render_quality, videos=args.videos, with_mask=False)
    except UserError as exc:
        print(f"{name} baseline: error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    policy = make_policy(env.action_space, np.random.default_rng(args.seed))
    atomic_write(out / rundir.CONFIG, _yaml({"baseline": name, **vars(args)}))
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                            cwd=Path(__file__).resolve().parent).stdout.strip() or None
    rundir.record_provenance(out, {
        "git_commit": commit, "python": platform.python_version(), "device": "cpu",
        "numpy": np.__version__, "start_time": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
    rows, start = [], time.time()
    for step in range(0, args.steps + 1, args.eval_every):
        results = [episode(env, policy, args.episode_limit) for _ in range(args.eval_episodes)]
        returns = [r for r, _, _ in results]
        rows.append({"step": step, "return_mean": float(np.mean(returns)), "returns": returns,
                     "length_mean": float(np.mean([n for _, n, _ in results])),
                     "iou_mean": None, "ious": None})
        successes = [s for _, _, s in results]
        if all(s is not None for s in successes):           # Meta-World
            rows[-1].update(success_rate=float(np.mean(successes)), successes=successes)
        success = f", success {rows[-1]['success_rate']:.1f}" if "success_rate" in rows[-1] else ""
        print(f"step {step}: return {rows[-1]['return_mean']:.1f}{success}", file=sys.stderr, flush=True)
        # after each evaluation, so that `sd status` sees the run going (and how far)
        atomic_write(out / rundir.EVALS, "".join(json.dumps(r) + "\n" for r in rows))
    env.close()
    summary = {"baseline": name, "evaluations": len(rows), "wall_s": time.time() - start,
               "final_return": rows[-1]["return_mean"]}
    atomic_write(out / rundir.DONE, json.dumps(summary, indent=1))  # last: the run is complete
    return 0


def _yaml(data: dict) -> str:
    import yaml
    return yaml.safe_dump(data)
