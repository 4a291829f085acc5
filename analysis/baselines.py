"""What a baseline folder says about itself (baselines/<name>/baseline.yaml, optional):
the method names its rule provides, their display labels, and the task suites it runs on.

    # baselines/dreamerpro/baseline.yaml
    suites: [dmc, metaworld]          # task domains (the part before "/"); default: all
    methods:                          # default: the folder's name, labelled with it
      dreamerpro:
        label: DreamerPro (V3 backbone)
        tex: DreamerPro (V3 backbone)          # optional; default: label, TeX-escaped
      dreamerpro-star:
        label: DreamerPro* (V3 backbone)

Torch-free, read by the study (which names are valid, on which tasks) and by the labels.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import yaml

from sd.errors import UserError

# The baselines/ beside this analysis/ (the workflow's own), not the one beside the installed
# `sd` package (sd.agent.core_baselines.BASELINES_DIR): a copy of the workflow, as the
# pipeline tests make with a throwaway baseline in it, reads its own folders.
BASELINES_DIR = Path(__file__).resolve().parent.parent / "baselines"
META_FILE = "baseline.yaml"
_KEYS = {"suites", "methods"}
_METHOD_KEYS = {"label", "tex"}


@dataclass(frozen=True)
class BaselineInfo:
    name: str
    methods: dict            # method name -> {"label": str, "tex": str | None}
    suites: tuple | None     # task domains it supports; None = every suite

    def supports(self, task: str) -> bool:
        return self.suites is None or task.partition("/")[0] in self.suites


@functools.lru_cache(maxsize=None)
def baseline_info(name: str, baselines_dir: str = str(BASELINES_DIR)) -> BaselineInfo:
    path = Path(baselines_dir) / name / META_FILE
    if not path.exists():
        return BaselineInfo(name, {name: {"label": name, "tex": None}}, None)
    try:
        meta = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise UserError(f"malformed {path}: {exc}".splitlines()[0]) from None
    if not isinstance(meta, dict) or set(meta) - _KEYS:
        raise UserError(f"{path}: expected a mapping with keys {sorted(_KEYS)}")
    methods = meta.get("methods") or {name: {}}
    if not isinstance(methods, dict):
        raise UserError(f"{path}: methods must map method names to {{label, tex}}")
    out = {}
    for method, entry in methods.items():
        entry = entry or {}
        if not isinstance(entry, dict) or set(entry) - _METHOD_KEYS:
            raise UserError(f"{path}: methods.{method}: expected keys {sorted(_METHOD_KEYS)}")
        out[method] = {"label": str(entry.get("label", method)), "tex": entry.get("tex")}
    suites = meta.get("suites")
    return BaselineInfo(name, out, tuple(suites) if suites is not None else None)


def baseline_methods(names, baselines_dir=BASELINES_DIR) -> dict[str, BaselineInfo]:
    """Method name -> its folder's info, for the listed baselines."""
    out = {}
    for name in names:
        info = baseline_info(name, str(baselines_dir))
        for method in info.methods:
            out[method] = info
    return out


@functools.lru_cache(maxsize=None)
def all_baseline_labels(baselines_dir: str = str(BASELINES_DIR)) -> dict[str, dict]:
    """Method name -> {label, tex} over every folder with a baseline.yaml (labels need no study)."""
    out = {}
    for path in sorted(Path(baselines_dir).glob(f"*/{META_FILE}")):
        out.update(baseline_info(path.parent.name, baselines_dir).methods)
    return out
