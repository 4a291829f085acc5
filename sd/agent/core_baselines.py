"""Loading the baselines on the DreamerV3 core (baselines/<name>/train.py) and resolving
their hyperparameters; no import of the CLI, so `sd bench agent` and the baselines' own
`main` (sd.agent.baseline) build a baseline the same way, through `build_core_baseline`."""
from __future__ import annotations

import dataclasses
import typing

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


def load_core_baseline(name: str, baselines_dir=None):
    """(NAME, Hyper, build) of baselines/<name>/train.py, a baseline on this DreamerV3 core
    (`core: true` in its baseline.yaml, sd.baselines), which defines the three at module
    level. Any other name is a one-line error naming the core baselines (and, for a
    baseline with its own agent and a bench.py, where to time it instead)."""
    from sd import baselines

    where = baselines_dir or baselines.BASELINES_DIR
    core = baselines.core_names(where)
    if name not in baselines.baseline_names(where):
        raise UserError(f"unknown baseline on the DreamerV3 core {name!r}; valid: {', '.join(core)}")
    baseline = baselines.load_baseline(name, where)
    if not baseline.core:
        own = f" (time it with baselines/{name}/bench.py)" if (baseline.folder / "bench.py").is_file() else ""
        raise UserError(f"baseline {name!r} is not on the DreamerV3 core{own}; "
                        f"core baselines: {', '.join(core)}")
    module = baselines.load_train_module(baseline)
    missing = [a for a in ("NAME", "Hyper", "build") if not hasattr(module, a)]
    if missing:
        raise UserError(f"{baseline.folder / baselines.TRAIN_FILE} defines no {', '.join(missing)}, "
                        f"which a baseline with `core: true` must (baselines/README.md)")
    return module.NAME, module.Hyper, module.build
