"""Train the RePo baseline (method `repo` on the distracted env, `repo-star` on the clean
one) on the suite's DreamerV3 core: the flags, run folder, evaluation and resume of
`sd train` (sd/agent/baseline.py), with RePo's objective from repo.py in this folder.

    .venv/bin/python baselines/repo/train.py --task dmc/cheetah-run --method repo \
        --steps 1000000 --out runs/repo-cheetah [--set baseline.target_kl=3.0] [--config run.yaml]
"""
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))          # the suite's root (sd, analysis)

from sd.runtime import load_sibling  # noqa: E402

# What sd.agent.core_baselines.load_core_baseline reads (`sd bench agent --method repo`, tests).
# baselines/ is not a package: repo.py under a name no installed package has.
_repo = load_sibling(__file__, "repo", "baselines_repo_method")
NAME, Hyper, build = _repo.NAME, _repo.Hyper, _repo.build

if __name__ == "__main__":
    from sd.agent.baseline import main

    sys.exit(main(NAME, Hyper, build))
