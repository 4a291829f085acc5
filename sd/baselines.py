"""The baseline folders under baselines/ (baselines/README.md): which there are, the method
names each provides and their labels, the task suites each runs on, and whether it trains
on the suite's DreamerV3 core. The one registry that the study loader, the labels, `sd
list`, `sd bench agent` and the workflow's rules ask; torch-free (a folder's code is
imported only by `load_train_module`, for the agent that needs it).

A folder is a baseline when it holds `rules.smk` (its rule, `baseline_<name>`). It may also
hold `baseline.yaml`:

    # baselines/dreamerpro/baseline.yaml
    suites: [dmc, metaworld]        # task domains (the part of a task before "/"); default: all
    core: true                      # train.py trains it on the suite's DreamerV3 core, defining
                                    # NAME, Hyper and build (sd.agent.baseline); default: false
    methods:                        # default: the folder's name, labelled with it
      dreamerpro:
        label: DreamerPro (V3 backbone)
        tex: DreamerPro (V3 backbone)          # optional; default: label, TeX-escaped
      dreamerpro-star:                         # NAME-star: the clean env (sd.methods.clean_twin)
        label: DreamerPro* (V3 backbone)
"""
from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from pathlib import Path

import yaml

from sd.errors import UserError, unknown
from sd.methods import twin_base

# The suite's own folder. The workflow passes its own (Path(workflow.basedir) / "baselines"),
# so a copy of the workflow with a folder of its own added reads that copy's folders.
BASELINES_DIR = Path(__file__).resolve().parent.parent / "baselines"
RULES_FILE = "rules.smk"
META_FILE = "baseline.yaml"
TRAIN_FILE = "train.py"
_KEYS = {"suites", "core", "methods"}
_METHOD_KEYS = {"label", "tex"}


@dataclass(frozen=True)
class BaselineMethod:
    """One method name a baseline's rule provides, with its display labels."""
    name: str
    label: str                # tables (Markdown), legends
    tex: str | None           # LaTeX tables; None: the label, escaped (analysis.labels)

    @property
    def distracted(self) -> bool:
        """Whether its runs train on the distracted env: all but NAME-star (the clean twin)."""
        return twin_base(self.name) is None


@dataclass(frozen=True)
class Baseline:
    name: str                             # the folder's name
    folder: Path
    methods: dict                         # method name -> BaselineMethod, in the file's order
    suites: tuple | None                  # task domains it runs on; None: every suite
    core: bool                            # trained on the suite's DreamerV3 core by train.py

    @property
    def rule_name(self) -> str:
        """The rule its rules.smk must define (a rule name is a Python identifier)."""
        return "baseline_" + self.name.replace("-", "_")

    @property
    def method_regex(self) -> str:
        """Its method names as a `{method}` wildcard constraint for its rule."""
        return "|".join(map(re.escape, self.methods))

    def supports(self, task: str) -> bool:
        return self.suites is None or task.partition("/")[0] in self.suites


def baseline_names(baselines_dir: Path = BASELINES_DIR) -> list[str]:
    """The folders under `baselines_dir` that hold a rules.smk."""
    return sorted(p.parent.name for p in Path(baselines_dir).glob(f"*/{RULES_FILE}"))


def load_baseline(name: str, baselines_dir: Path = BASELINES_DIR) -> Baseline:
    """The folder `name` (a one-line UserError for a folder that is not a baseline, or a
    malformed baseline.yaml)."""
    return _load(name, str(Path(baselines_dir).resolve()))


@functools.lru_cache(maxsize=None)
def _load(name: str, baselines_dir: str) -> Baseline:
    folder = Path(baselines_dir) / name
    if not (folder / RULES_FILE).is_file():
        raise unknown("baseline", name, baseline_names(baselines_dir))
    path = folder / META_FILE
    meta = {}
    if path.exists():
        try:
            meta = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as exc:
            raise UserError(f"malformed {path}: {exc}".splitlines()[0]) from None
    if not isinstance(meta, dict) or set(meta) - _KEYS:
        raise UserError(f"{path}: expected a mapping with keys {sorted(_KEYS)}")
    entries = meta.get("methods") or {name: {}}
    if not isinstance(entries, dict) or not all(isinstance(m, str) for m in entries):
        raise UserError(f"{path}: methods must map method names to {{label, tex}}")
    methods = {}
    for method, entry in entries.items():
        entry = entry or {}
        if not isinstance(entry, dict) or set(entry) - _METHOD_KEYS:
            raise UserError(f"{path}: methods.{method}: expected keys {sorted(_METHOD_KEYS)}")
        if not all(isinstance(entry.get(k, ""), str) for k in _METHOD_KEYS):
            raise UserError(f"{path}: methods.{method}: label and tex must be text")
        methods[method] = BaselineMethod(method, entry.get("label", method), entry.get("tex"))
    core = meta.get("core", False)
    if not isinstance(core, bool):
        raise UserError(f"{path}: core must be true or false, not {core!r}")
    if core and not (folder / TRAIN_FILE).is_file():
        raise UserError(f"{path}: core: true, but the folder has no {TRAIN_FILE}")
    suites = meta.get("suites")
    if suites is not None and (not isinstance(suites, list) or not all(isinstance(x, str) for x in suites)):
        raise UserError(f"{path}: suites must be a list of task domains (e.g. [dmc, metaworld]), not {suites!r}")
    return Baseline(name, folder, methods, tuple(suites) if suites is not None else None, core)


def load_baselines(names=None, baselines_dir: Path = BASELINES_DIR) -> dict[str, Baseline]:
    """Folder name -> Baseline for `names` (default: every folder)."""
    names = baseline_names(baselines_dir) if names is None else names
    return {name: load_baseline(name, baselines_dir) for name in names}


def method_owners(names=None, baselines_dir: Path = BASELINES_DIR) -> dict[str, Baseline]:
    """Method name -> the Baseline whose rule provides it, over `names` (default: every
    folder). Two folders that name the same method are a one-line error."""
    owners: dict[str, Baseline] = {}
    for b in load_baselines(names, baselines_dir).values():
        for method in b.methods:
            if method in owners:
                raise UserError(f"baselines {owners[method].name}/ and {b.name}/ both provide method "
                                f"{method!r} ({META_FILE}); a method has one folder")
            owners[method] = b
    return owners


def baseline_method(method: str, baselines_dir: Path = BASELINES_DIR) -> BaselineMethod | None:
    """The BaselineMethod named `method` in any folder, None when no folder provides it
    (the folders are read once per `baselines_dir`: the labels ask for every cell)."""
    return _all_methods(str(Path(baselines_dir).resolve())).get(method)


@functools.lru_cache(maxsize=None)
def _all_methods(baselines_dir: str) -> dict:
    return {m: b.methods[m] for m, b in method_owners(None, Path(baselines_dir)).items()}


def core_names(baselines_dir: Path = BASELINES_DIR) -> list[str]:
    """The baselines that train on the suite's DreamerV3 core (`core: true`)."""
    return [b.name for b in load_baselines(None, baselines_dir).values() if b.core]


def load_train_module(baseline: Baseline):
    """A core baseline's train.py as a module (NAME, Hyper, build), under a name of its own
    (baselines/ is no package; importing it trains nothing: that is under its `__main__`).
    This imports the folder's code and, through it, torch."""
    from sd.runtime import load_file_module

    return load_file_module(f"baselines_{baseline.name.replace('-', '_')}_train",
                            baseline.folder / TRAIN_FILE)
