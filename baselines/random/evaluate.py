"""Uniform random policy on a distracted task, evaluated like `sd train` evaluates (the
shared policy-baseline evaluation, sd/agent/policy_baseline.py).

    python baselines/random/evaluate.py --task dmc/cartpole-swingup --seed 0 \
        --steps 10000 --eval-every 1000 --eval-episodes 5 --out /tmp/random-run
"""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))   # the suite's root (sd)
from sd.agent.policy_baseline import main  # noqa: E402


def make_policy(action_space, rng):
    """Each action uniform in [-1, 1] (every task's action box), from the run's generator."""
    return lambda obs: rng.uniform(-1.0, 1.0, action_space.shape).astype(np.float32)


if __name__ == "__main__":
    sys.exit(main("random", make_policy, description=__doc__.splitlines()[0]))
