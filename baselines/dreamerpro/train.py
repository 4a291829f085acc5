"""Train the DreamerPro baseline on the suite's DreamerV3 core (baselines/dreamerpro/README.md).

    python baselines/dreamerpro/train.py --task dmc/cheetah-run --steps 1000000 --out DIR
        [--method dreamerpro | dreamerpro-star] [--set baseline.KEY=VALUE] [--config run.yaml]

Every flag of `sd train` works the same; the hyperparameters are `dreamerpro.Hyper`.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))   # the suite (sd)

from sd.agent.baseline import main             # noqa: E402
from sd.runtime import load_sibling            # noqa: E402

_dreamerpro = load_sibling(__file__, "dreamerpro")   # this folder's dreamerpro.py
NAME, Hyper, build = _dreamerpro.NAME, _dreamerpro.Hyper, _dreamerpro.build


def run(argv=None) -> int:
    return main(NAME, Hyper, build, argv)


if __name__ == "__main__":
    sys.exit(run())
