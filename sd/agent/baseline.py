"""What a baseline built on this DreamerV3 agent shares with `sd train` (baselines/README.md):
the same flags and run folder, its hyperparameters checked against its own dataclass, and
a method name `NAME` (distracted env) or `NAME-star` (the clean env, like Dreamer*).

A baseline's script is then a few lines:

    @dataclass
    class Hyper:                       # every hyperparameter, with its source in a comment
        prototypes: int = 2500

    def build(cfg, hyper):             # -> (MethodSpec, agent_factory)
        return baseline_spec(cfg.method, "dreamerpro", "...", rgb_target="none"), factory

    if __name__ == "__main__":
        sys.exit(main("dreamerpro", Hyper, build))

and it runs as `python baselines/dreamerpro/train.py --task dmc/cheetah-run --steps 1000
--out DIR [--set baseline.prototypes=1000] [--config run.yaml]`.
"""
from __future__ import annotations

import argparse
import json
from typing import Callable

from sd.agent.core_baselines import build_core_baseline, resolve_hyper  # noqa: F401 (resolve_hyper: for baseline code)
from sd.errors import exit_code, unknown
from sd.methods import MethodSpec, check_method, clean_twin, twin_base


def baseline_method_names(name: str) -> tuple[str, str]:
    """The method names a baseline folder provides: itself (distracted) and NAME-star (clean)."""
    return name, clean_twin(name)


def baseline_spec(method: str, name: str, description: str, **fields) -> MethodSpec:
    """A MethodSpec for a baseline run (not a row of configs/methods.yaml): the
    distracted env for NAME, the clean one for NAME-star; other fields default to plain
    DreamerV3's (raw encoder input and RGB target, no masks)."""
    if method not in baseline_method_names(name):
        raise unknown(f"method of baseline {name}", method, baseline_method_names(name))
    values = dict(env="clean" if twin_base(method) else "distracted", encoder_input="raw",
                  rgb_target="raw", mask_source="none", mask_model=None, mask_head=False,
                  head_stop_grad=True, selective_l2=False, relevance="default")
    values.update(fields)
    return check_method(MethodSpec(name=method, description=description, **values))


def main(name: str, hyper_cls, build: Callable, argv=None) -> int:
    """Parse `sd train`'s flags, resolve the run config and the baseline's hyperparameters
    (recorded in full under `baseline:` of config.yaml, so a resume with other values is
    refused), then train through sd.agent.train with the baseline's spec and agent."""
    from sd.agent.cli import add_train_arguments, config_from_args
    from sd.agent.train import train
    from sd.runtime import configure_process

    parser = argparse.ArgumentParser(
        prog=f"baselines/{name}/train.py",
        description=f"train the {name} baseline on the suite's DreamerV3 core "
                    f"(method {name} on the distracted env, {name}-star on the clean one)")
    add_train_arguments(parser, f"one of {', '.join(baseline_method_names(name))}")
    args = parser.parse_args(argv)

    def body():
        configure_process()
        cfg = config_from_args(args, default_method=name)
        spec, agent_factory = build_core_baseline(name, hyper_cls, build, cfg)
        print(json.dumps(train(cfg, spec=spec, agent_factory=agent_factory)))

    return exit_code(name, body)
