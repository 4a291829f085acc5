"""Loading the baselines on the DreamerV3 core (baselines/<name>/train.py) and resolving
their hyperparameters; no import of the CLI, so `sd bench agent` and the baselines' own
`main` (sd.agent.baseline) build a baseline the same way, through `build_core_baseline`."""
from __future__ import annotations

import dataclasses
import typing
from pathlib import Path

from sd.agent.config import coerce_scalar
from sd.errors import UserError, unknown


def resolve_hyper(name: str, hyper_cls, given: dict):
    """The baseline's hyperparameters from `cfg.baseline` (unknown names are a one-line
    error naming the valid ones; values are coerced to the declared field's type)."""
    known = {f.name: f for f in dataclasses.fields(hyper_cls)}
    hints = typing.get_type_hints(hyper_cls)
    defaults = hyper_cls()
    values = {}
    for key, value in (given or {}).items():
        if key not in known:
            raise unknown(f"{name} hyperparameter", key, sorted(known))
        current = getattr(defaults, key)
        if current is None:               # e.g. `float | None = None`: the declared type
            kinds = [t for t in typing.get_args(hints[key]) or (hints[key],) if t is not type(None)]
            if value is None or not kinds or kinds[0] not in (bool, int, float, str):
                values[key] = value
                continue
            current = kinds[0]()
        try:
            value = coerce_scalar(type(current), value)
        except (TypeError, ValueError):
            raise UserError(f"{name} hyperparameter {key}={value!r} is not a valid "
                            f"{type(current).__name__}") from None
        values[key] = value
    return dataclasses.replace(defaults, **values)


def build_core_baseline(name: str, hyper_cls, build, cfg):
    """(MethodSpec, agent factory) of a core baseline for `cfg`: its hyperparameters are its
    defaults plus `cfg.baseline`, written back to `cfg.baseline` in full (so config.yaml
    records every value, and a resume with other values is refused)."""
    hyper = resolve_hyper(name, hyper_cls, cfg.baseline)
    cfg.baseline = dataclasses.asdict(hyper)
    return build(cfg, hyper)


BASELINES_DIR = Path(__file__).resolve().parents[2] / "baselines"


def _train_module(folder: Path):
    """A baseline folder's train.py as a module of its own name (baselines/ is no package;
    importing it runs no training: that is under its `__main__`)."""
    from sd.runtime import load_file_module

    return load_file_module(f"baselines_{folder.name.replace('-', '_')}_train", folder / "train.py")


def _is_core(module) -> bool:
    return all(hasattr(module, attr) for attr in ("NAME", "Hyper", "build"))


def core_baseline_names(baselines_dir: Path = BASELINES_DIR) -> list[str]:
    """Baseline folders on this DreamerV3 core: a train.py defining NAME, Hyper and build."""
    return sorted(f.parent.name for f in Path(baselines_dir).glob("*/train.py")
                  if _is_core(_train_module(f.parent)))


def load_core_baseline(name: str, baselines_dir: Path = BASELINES_DIR):
    """(NAME, Hyper, build) of baselines/<name>/train.py, a baseline on this DreamerV3
    core, which defines the three at module level. A folder without them (TD-MPC2: its own
    agent, and its own bench.py) or without a train.py is a one-line error."""
    folder = Path(baselines_dir) / name
    module = _train_module(folder) if (folder / "train.py").is_file() else None
    if module is None or not _is_core(module):
        core = ", ".join(core_baseline_names(baselines_dir))
        if module is not None:
            own = f" (time it with baselines/{name}/bench.py)" if (folder / "bench.py").is_file() else ""
            raise UserError(f"baseline {name!r} is not on the DreamerV3 core{own}; "
                            f"core baselines: {core}")
        raise UserError(f"unknown baseline on the DreamerV3 core {name!r}; valid: {core}")
    return module.NAME, module.Hyper, module.build
