"""Time TD-MPC2's update and acting on this machine (synthetic 64x64 frame stacks; the
numbers do not depend on pixel content):

    .venv/bin/python baselines/tdmpc2/bench.py [--sizes tiny,5m] [--threads 1] [--envs 1]
        [--updates 5] [--actions 10] [--json out.json]

Per size: updates/s (batch_size of the preset), milliseconds per action for MPPI planning
(training acting, one env; and --envs envs in lockstep as evaluation runs them) and for
the policy prior alone. Reports wall and process CPU time and the load average, since a
shared machine inflates wall time.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))


def _timed(fn, n: int, warmup: int) -> dict:
    for _ in range(warmup):
        fn()
    wall, cpu = time.perf_counter(), time.process_time()
    for _ in range(n):
        fn()
    return {"wall_ms": 1000 * (time.perf_counter() - wall) / n, "cpu_ms": 1000 * (time.process_time() - cpu) / n}


def bench(size: str, threads: int, envs: int, updates: int, actions: int, action_dim: int,
          warmup: int = 2) -> dict:
    import numpy as np
    import torch

    from sd.runtime import load_sibling

    T = load_sibling(__file__, "tdmpc2")              # this folder's tdmpc2.py

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    h = T.resolve({"model_size": size}, size)
    agent = T.TDMPC2Agent(h, action_dim, discount=0.99)
    rng = np.random.default_rng(0)
    H, B, Fs = h.horizon, h.batch_size, h.frame_stack
    batch = {"obs": rng.integers(0, 256, (H + 1, B, 3 * Fs, 64, 64), dtype=np.uint8),
             "action": rng.uniform(-1, 1, (H, B, action_dim)).astype(np.float32),
             "reward": rng.uniform(0, 1, (H, B)).astype(np.float32), "terminal": np.zeros((H, B), bool)}
    out = {"size": size, "parameters": T.parameter_count(agent), "batch_size": B, "threads": threads,
           "action_dim": action_dim}
    if updates > 0:
        up = _timed(lambda: agent.update(batch), updates, 1)
        out["update"] = {**up, "updates_per_s_wall": 1000 / up["wall_ms"],
                         "updates_per_s_cpu": 1000 / up["cpu_ms"]}

    def acting(n_envs: int, how: str, mode: str):
        setattr(agent.h, "act", how)
        setattr(agent.h, "eval_act", how)
        obs = {"image": rng.integers(0, 256, (n_envs, 64, 64, 3), dtype=np.uint8)}
        state = tuple(t.expand(n_envs, -1).clone() for t in agent.initial_state())
        gens = [torch.Generator().manual_seed(i) for i in range(n_envs)]
        box = {"state": state, "first": True}

        def step():
            _, box["state"] = agent.act_batch(obs, box["state"], np.full(n_envs, box["first"]), mode, gens)
            box["first"] = False
        return _timed(step, actions, warmup)
    out["plan_1env"] = acting(1, "plan", "train")
    if envs > 1:
        out[f"plan_{envs}envs_per_step"] = acting(envs, "plan", "eval")
    out["policy_1env"] = acting(1, "policy", "train")
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default="tiny,5m")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--envs", type=int, default=5, help="lockstep evaluation envs (default 5)")
    p.add_argument("--updates", type=int, default=5, help="timed updates (0: none)")
    p.add_argument("--warmup", type=int, default=2, help="untimed acting steps first")
    p.add_argument("--actions", type=int, default=10)
    p.add_argument("--action-dim", type=int, default=6, help="6 = cheetah/walker; 1 = cartpole")
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    from sd.runtime import configure_process
    configure_process()
    results = {"load_before": os.getloadavg(), "runs": []}
    for size in args.sizes.split(","):
        r = bench(size, args.threads, args.envs, args.updates, args.actions, args.action_dim,
                  args.warmup)
        results["runs"].append(r)
        print(json.dumps(r), flush=True)
    results["load_after"] = os.getloadavg()
    print(json.dumps({"load_before": results["load_before"], "load_after": results["load_after"]}))
    if args.json:
        from sd.atomic import atomic_write_text
        atomic_write_text(args.json, json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
