"""Uniform random policy on a distracted task, evaluated like `sd train` evaluates: at env
steps 0, K, 2K, ... <= --steps, each time --eval-episodes episodes on the test videos.
Writes the run-folder contract: config.yaml, provenance.json, eval.jsonl, then `done`.

    python baselines/random/evaluate.py --task dmc/cartpole-swingup --seed 0 \
        --steps 10000 --eval-every 1000 --eval-episodes 5 --out /tmp/random-run
"""
from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml


def episode(env, rng, limit: int) -> tuple[float, int]:
    """One episode -> (return, length in agent steps), cut at `limit` agent steps as
    `sd train --set episode_limit=N` does."""
    env.reset()
    total, steps, done = 0.0, 0, False
    while not done:
        action = rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32)
        _, reward, terminated, truncated, _ = env.step(action)
        total += float(reward)
        steps += 1
        done = terminated or truncated or (limit and steps >= limit)
    return total, steps


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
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
    args = p.parse_args(argv)

    import sd.envs
    from sd.agent import rundir
    from sd.atomic import atomic_write_text as atomic_write   # 0644, no temp file left on error
    from sd.errors import UserError

    try:
        # Test videos and a seed offset, as evaluation of a trained agent uses.
        env = sd.envs.make(args.task, distracted=True, split="test", seed=10_000 + args.seed,
                           render_quality=args.render_quality, videos=args.videos, with_mask=False)
    except UserError as exc:
        print(f"random baseline: error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    atomic_write(out / rundir.CONFIG, yaml.safe_dump({"baseline": "random", **vars(args)}))
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                            cwd=Path(__file__).resolve().parent).stdout.strip() or None
    atomic_write(out / rundir.PROVENANCE, json.dumps({
        "git_commit": commit, "python": platform.python_version(), "device": "cpu",
        "numpy": np.__version__, "start_time": time.strftime("%Y-%m-%dT%H:%M:%S%z")}, indent=1))
    rows, start = [], time.time()
    for step in range(0, args.steps + 1, args.eval_every):
        results = [episode(env, rng, args.episode_limit) for _ in range(args.eval_episodes)]
        returns = [r for r, _ in results]
        rows.append({"step": step, "return_mean": float(np.mean(returns)), "returns": returns,
                     "length_mean": float(np.mean([n for _, n in results])),
                     "iou_mean": None, "ious": None})
        print(f"step {step}: return {rows[-1]['return_mean']:.1f}", file=sys.stderr, flush=True)
    env.close()
    atomic_write(out / rundir.EVALS, "".join(json.dumps(r) + "\n" for r in rows))
    summary = {"baseline": "random", "evaluations": len(rows), "wall_s": time.time() - start,
               "final_return": rows[-1]["return_mean"]}
    atomic_write(out / rundir.DONE, json.dumps(summary, indent=1))  # last: the run is complete
    return 0


if __name__ == "__main__":
    sys.exit(main())
