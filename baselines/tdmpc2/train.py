"""Train the TD-MPC2 baseline from pixels (README.md): `sd train`'s flags, run folder,
resume and evaluation protocol; TD-MPC2's own agent and update schedule.

    .venv/bin/python baselines/tdmpc2/train.py --task dmc/cartpole-swingup --steps 100000 \
        --out runs/tdmpc2-cartpole [--method tdmpc2-star] [--set baseline.eval_act=policy]

Method `tdmpc2` trains on the distracted env, `tdmpc2-star` on the clean one; both are
evaluated on the test split. Hyperparameters: `--set baseline.KEY=VALUE` (keys: the
`Hyper` dataclass in tdmpc2.py); the run's agent.* (DreamerV3) values, train_ratio and
eval_policy are not used.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE.parents[1]) not in sys.path:
    sys.path.insert(0, str(HERE.parents[1]))    # the repository (package `sd`)

NAME = "tdmpc2"
DESCRIPTION = ("TD-MPC2 from pixels (Hansen et al., ICLR 2024): implicit world model with a "
               "SimNorm latent, MPPI planning with a policy prior")


def load_module(name: str):
    """tdmpc2.py / tdmpc2_loop.py of this folder by path (baselines/ is not a package, and
    putting the folder on sys.path would expose its `train` to other imports)."""
    from sd.runtime import load_sibling

    return load_sibling(__file__, name)


def main(argv=None) -> int:
    from sd.agent.baseline import baseline_method_names, baseline_spec
    from sd.agent.cli import add_train_arguments, config_from_args
    from sd.errors import UserError, exit_code
    from sd.runtime import configure_process

    parser = argparse.ArgumentParser(
        prog="baselines/tdmpc2/train.py",
        description=f"train TD-MPC2 from pixels (method {NAME} on the distracted env, "
                    f"{NAME}-star on the clean one)")
    add_train_arguments(parser, " | ".join(baseline_method_names(NAME)))
    args = parser.parse_args(argv)

    def body():
        configure_process()                      # before torch is imported (sd/runtime.py)
        tdmpc2 = load_module("tdmpc2")
        tdmpc2_loop = load_module("tdmpc2_loop")     # imports tdmpc2 (loaded above)

        cfg = config_from_args(args, default_method=NAME)
        if cfg.agent.image_size != 64:
            raise UserError(f"agent.image_size={cfg.agent.image_size}: TD-MPC2's pixel encoder "
                            f"takes 64x64 frames; valid: 64")
        spec = baseline_spec(cfg.method, NAME, DESCRIPTION, rgb_target="none")
        hyper = tdmpc2.resolve(cfg.baseline, cfg.size)
        cfg.baseline = dataclasses.asdict(hyper)  # recorded in full: a resume with others is refused
        print(json.dumps(tdmpc2_loop.train(cfg, hyper, spec)))

    return exit_code(NAME, body)


if __name__ == "__main__":
    sys.exit(main())
