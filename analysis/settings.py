"""A study's settings as types, built once by the study loader (analysis.study) after the
schema (workflow/schemas/study.schema.yaml) has checked the file and filled its defaults:
a run's budget (`run:`), a table's and a figure's spec (`tables:`, `figures:`) and the
statistics (`analysis:`). Each field is the schema key of the same name (documented there),
except `RunSettings.overrides`, the `set:` block.

The rules hand the analysis scripts plain dicts (`as_params()`: the study file's entry
itself, key order included, since Snakemake compares a param's repr to decide whether a
finished job must rerun), which the scripts turn back into these types (`from_dict`), so no
code past the loader reads a study by string keys.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field


def _tuple(value):
    return tuple(value) if value is not None else None


@dataclass(frozen=True)
class RunSettings:
    """The budget of one run: the study's `run:` block with its experiment's over it."""
    size: str                       # model size preset (sd.agent.config)
    steps: int                      # env steps
    eval_every: int                 # env steps between evaluations (0 included)
    eval_episodes: int              # episodes per evaluation, on the test split
    train_ratio: float              # replayed steps per env step
    render_quality: str             # default | fast
    device: str | None = None       # cpu | cuda; None: sd train's default
    prefill: int | None = None      # env steps of random acting first; None: sd train's default
    overrides: dict = field(default_factory=dict)   # `set:`: dotted RunConfig keys -> values

    @classmethod
    def from_dict(cls, block: dict) -> "RunSettings":
        block = dict(block)
        overrides = dict(block.pop("set", None) or {})
        return cls(**{**block, "overrides": overrides, "train_ratio": float(block["train_ratio"])})

    def changed(self, other: "RunSettings") -> list[str]:
        """The schema keys whose values differ from `other`'s."""
        mine, theirs = self.as_dict(), other.as_dict()
        return sorted(k for k in {*mine, *theirs} if mine.get(k) != theirs.get(k))

    def as_dict(self) -> dict:
        """The `run:` block again (schema keys; unset optional keys left out)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
               if f.name != "overrides" and getattr(self, f.name) is not None}
        if self.overrides:
            out["set"] = dict(self.overrides)
        return out

    def train_config(self, task: str, method: str, seed: int, videos: str | None = None) -> dict:
        """The run's settings as `sd train --config` (and a core baseline's train.py) reads
        them: RunConfig keys, in this order (the run.yaml the rule writes is a param of it,
        so the text must not change for a run whose settings did not)."""
        config = {"task": task, "method": method, "seed": seed, "steps": self.steps,
                  "size": self.size, "eval_every": self.eval_every,
                  "eval_episodes": self.eval_episodes, "train_ratio": float(self.train_ratio),
                  "render_quality": self.render_quality}
        for key in ("device", "prefill"):
            if getattr(self, key) not in (None, ""):
                config[key] = getattr(self, key)
        if videos:
            config["videos"] = videos
        config.update(self.overrides)         # dotted keys (agent.batch_length, baseline.X, ...)
        return config


@dataclass(frozen=True)
class AnalysisSettings:
    """How a run's final score and the seed statistics are computed (`analysis:`)."""
    final_fraction: float = 0.1     # final = mean over the last this-fraction of evaluations
    bootstrap_reps: int = 2000
    confidence: float = 0.95
    seed: int = 0
    raw: dict | None = field(default=None, compare=False, repr=False)   # the file's block

    @classmethod
    def from_dict(cls, block: dict) -> "AnalysisSettings":
        return cls(**block, raw=dict(block))

    def as_params(self) -> dict:
        return dict(self.raw) if self.raw is not None else {
            f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "raw"}


@dataclass(frozen=True)
class TableSettings:
    """One entry of `tables:`."""
    name: str
    title: str
    experiments: tuple = ()         # (always given in a study; the scripts do not need it)
    kind: str = "final"             # final | peer-check
    methods: tuple | None = None    # None: every method of its experiments, in their order
    tasks: tuple | None = None      # None: every task of its experiments
    reference: bool = False         # the paper's numbers beside ours
    score: str = "return"           # return | success
    reference_mask: str | None = None
    after: float | None = None      # peer-check: compare after this fraction of the budget
    raw: dict | None = field(default=None, compare=False, repr=False)   # the file's entry

    @classmethod
    def from_dict(cls, name: str, spec: dict) -> "TableSettings":
        spec = dict(spec)
        return cls(name=name, raw=dict(spec), **{**spec, "experiments": tuple(spec.get("experiments", ())),
                                                "methods": _tuple(spec.get("methods")),
                                                "tasks": _tuple(spec.get("tasks"))})

    def as_params(self) -> dict:
        """The study file's entry (schema defaults filled, unset keys left out)."""
        return _entry(self)


@dataclass(frozen=True)
class FigureSettings:
    """One entry of `figures:`."""
    name: str
    kind: str                       # curves | train-vs-test | iou-vs-return | ...
    experiments: tuple = ()
    title: str | None = None        # None: the figure's name
    methods: tuple | None = None
    tasks: tuple | None = None
    reference: str | tuple | None = None   # curves: published curves beside ours
    score: str = "return"
    raw: dict | None = field(default=None, compare=False, repr=False)   # the file's entry

    @classmethod
    def from_dict(cls, name: str, spec: dict) -> "FigureSettings":
        spec = dict(spec)
        ref = spec.get("reference")
        return cls(name=name, raw=dict(spec), **{**spec, "experiments": tuple(spec.get("experiments", ())),
                                 "methods": _tuple(spec.get("methods")),
                                 "tasks": _tuple(spec.get("tasks")),
                                 "reference": ref if ref is None or isinstance(ref, str) else tuple(ref)})

    def as_params(self) -> dict:
        return _entry(self)


def _entry(settings) -> dict:
    """A table's or figure's entry as the study file has it: the file's own when it came from
    one (key order too), else lists for tuples, unset keys (None) left out, no name."""
    if settings.raw is not None:
        return dict(settings.raw)
    out = {}
    for f in dataclasses.fields(settings):
        value = getattr(settings, f.name)
        if f.name not in ("name", "raw") and value is not None:
            out[f.name] = list(value) if isinstance(value, tuple) else value
    return out
