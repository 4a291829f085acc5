"""What simple scripted policies score on a Meta-World task: a yardstick for a learned policy
whose return sits below the untrained one's (issue 34's coffee-button pilot). No rendering,
no agent: the simulator alone (the suite's Meta-World construction, sd.envs.sims), one
episode = the task's env steps, reward summed per env step (what the suite's action repeat
sums too), each policy on the same `--episodes` resets.

Policies (action = hand dx, dy, dz, gripper; the gripper closes for positive values):
  uniform            uniform in [-1, 1]^4 (the suite's prefill; the untrained actor is close)
  uniform-open       uniform xyz, gripper -1 (held open)
  uniform-closed     uniform xyz, gripper +1
  still-open         no motion, gripper open
  still-closed       no motion, gripper closed
  saturated          each episode one random corner of the xyz cube, full speed, gripper open
                     (what an actor whose action means sit at +-1 does: the arm runs to a
                     workspace limit)

    python scripts/scripted_policy_returns.py --task metaworld/coffee-button --episodes 10
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sd.errors import UserError  # noqa: E402


def policies(rng: np.random.Generator, action_dim: int) -> dict:
    """name -> (begin-episode hook returning per-episode state, action(state) function)."""
    def uniform_with(grip):
        return lambda s: np.r_[rng.uniform(-1, 1, action_dim - 1), grip if grip is not None
                               else rng.uniform(-1, 1)]
    return {
        "uniform": (lambda: None, uniform_with(None)),
        "uniform-open": (lambda: None, uniform_with(-1.0)),
        "uniform-closed": (lambda: None, uniform_with(1.0)),
        "still-open": (lambda: None, lambda s: np.r_[np.zeros(action_dim - 1), -1.0]),
        "still-closed": (lambda: None, lambda s: np.r_[np.zeros(action_dim - 1), 1.0]),
        "saturated": (lambda: rng.choice([-1.0, 1.0], action_dim - 1),
                      lambda s: np.r_[s, -1.0]),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="metaworld/coffee-button")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    from sd.envs.sims import make_simulator
    from sd.envs.tasks import get_task
    try:
        spec = get_task(args.task)
        if spec.suite != "metaworld":
            raise UserError(f"--task {args.task}: a Meta-World task is needed (its actions are "
                            f"hand motion + gripper)")
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    sim = make_simulator(spec, args.seed, 64)
    rng = np.random.default_rng(args.seed)
    print(f"{args.task}: dense return over {spec.episode_env_steps} env steps, {args.episodes} episodes "
          f"(the same resets for every policy); mean [min, max], success rate")
    for name, (begin, act) in policies(rng, sim.action_dim).items():
        sim.reseed(args.seed)
        returns, successes = [], []
        for _ in range(args.episodes):
            sim.reset()
            state, total, success = begin(), 0.0, False
            for _ in range(spec.episode_env_steps):
                step = sim.step(np.clip(act(state), -1.0, 1.0))
                total += step.reward
                success = success or bool(step.success)
            returns.append(total)
            successes.append(success)
        print(f"  {name:15s} {np.mean(returns):7.1f} [{min(returns):6.1f}, {max(returns):6.1f}]  "
              f"success {np.mean(successes):.1f}")
    sim.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
