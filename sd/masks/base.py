"""The common interface of mask sources, the spec-string parser, and the loader.

A mask source turns observations into binary task-relevance masks `mask_fm`. Three kinds
plug into the same interface (spec strings as used in method names `sd-approx@SPEC`):

    segformer-N         SegFormer MiT-b0 fitted on N examples (offline substitute trained
                        from the examples alone unless pretrained weights were given)
    persam-1            PerSAM, training-free one-shot personalisation of SAM
    corrupt-OPS         the GT mask corrupted in controlled ways (see sd.masks.corrupted)

Learned models (segformer, persam) are fitted once by `sd masks fit` into a model
directory (one per task x model x N x seed) and loaded from it by every training run.
A model directory holds `model.json` (written last, atomically) and the weights.
"""
from __future__ import annotations

import hashlib
import importlib
import json
import os
from pathlib import Path
from typing import Callable

import numpy as np

from sd.errors import UserError, unknown
from sd.atomic import atomic_write_bytes, atomic_write_json  # noqa: F401 (re-exported)
from sd.masks.specs import (FITTED_KINDS, KINDS, MaskSpec,  # noqa: F401 (re-exported)
                            parse_spec)

MODEL_FILE = "model.json"

# kind -> (module, class); imported lazily so corrupt-* never pulls in torch/transformers.
_KINDS = {
    "segformer": ("sd.masks.segformer", "SegformerMaskModel"),
    "persam": ("sd.masks.persam", "PerSamMaskModel"),
    "corrupt": ("sd.masks.corrupted", "CorruptedGT"),
}
assert tuple(_KINDS) == KINDS
class MaskModel:
    """Common interface of mask sources.

    Arrays: images (N, H, W, 3) uint8; masks (N, H, W) bool; parts (N, H, W) uint8 with
    0 = not relevant and k >= 1 = relevant part k. Learned models never look at
    `gt_masks`/`parts` in `predict` (they are accepted so every source has one signature);
    corrupted-GT sources need them.
    """
    spec: str = ""        # spec string, e.g. "segformer-5"
    name: str = ""        # spec plus what it really is, e.g. "segformer-5 (offline, no pretraining)"

    def fit(self, images: np.ndarray, masks: np.ndarray) -> dict:
        """Adapt to examples; returns a summary (losses, wall time). No-op for corrupt-*."""
        return {}

    def predict(self, images: np.ndarray, *, gt_masks: np.ndarray | None = None,
                parts: np.ndarray | None = None) -> np.ndarray:
        """(B, H, W, 3) uint8 -> (B, H, W) bool."""
        raise NotImplementedError

    def save(self, directory) -> None:
        raise NotImplementedError

    @classmethod
    def load(cls, directory) -> "MaskModel":
        raise NotImplementedError

    def state_dict(self) -> dict:
        """What changes while predicting (a random source's generator), as plain data that a
        training checkpoint saves so that a resumed run draws the same masks. {} if none."""
        return {}

    def load_state_dict(self, state: dict) -> None:
        if state:
            raise ValueError(f"{self.spec or type(self).__name__} keeps no state; got {sorted(state)}")

    def episode_state(self, seed: int) -> dict:
        """The state an evaluation episode starts from (a random source seeded from the
        episode's seed; {} if none): evaluation drivers swap it in around each predict, so
        an episode's masks depend on its seed alone, not on how many envs run in lockstep
        or on the training stream, which evaluation leaves untouched."""
        return {}


# ----------------------------------------------------------------------------------------
# model.json
# ----------------------------------------------------------------------------------------

def write_model_json(directory, info: dict) -> None:
    """Write `model.json` last: its presence marks a complete model directory."""
    for key in ("spec", "name", "label", "kind"):
        if key not in info:
            raise ValueError(f"model.json needs {key!r}")
    atomic_write_json(Path(directory) / MODEL_FILE, info)


def read_model_json(directory) -> dict:
    path = Path(directory) / MODEL_FILE
    if not path.is_file():
        raise UserError(f"{directory} is not a fitted mask model (no {MODEL_FILE}); make one with "
                        "`sd masks fit --model segformer|persam --examples DIR --out DIR`")
    try:
        info = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise UserError(f"corrupt {path}: {exc}") from None
    if not isinstance(info, dict) or info.get("kind") not in _KINDS:
        raise UserError(f"corrupt {path}: 'kind' must be one of {', '.join(sorted(_KINDS))}")
    return info


def model_digest(model_dir) -> str:
    """A short SHA-1 of the folder's model.json, which names the fit: `sd masks fit` writes
    it last, with the request and the time of the fit, so a refit changes it (a cached fit
    does not). Training runs record it (RunConfig.mask_model_digest)."""
    read_model_json(model_dir)                     # a one-line error when it is no model folder
    return hashlib.sha1((Path(model_dir) / MODEL_FILE).read_bytes()).hexdigest()[:16]


def mask_model_label(model_dir) -> str:
    """The display name of a fitted model (for tables and legends) without loading weights,
    e.g. 'segformer-5 (offline, no pretraining)'."""
    return read_model_json(model_dir)["name"]


# ----------------------------------------------------------------------------------------
# loading
# ----------------------------------------------------------------------------------------

def model_class(kind: str):
    if kind not in _KINDS:
        raise unknown("mask model kind", kind, _KINDS)
    module, cls = _KINDS[kind]
    return getattr(importlib.import_module(module), cls)


def load_mask_source(spec: str, *, model_dir=None, seed: int = 0) -> MaskModel:
    """A ready-to-predict mask source for `spec`.

    corrupt-* need no model_dir (they corrupt the gt_masks/parts given to predict,
    deterministically given `seed`). segformer-N / persam-1 load the fitted model in
    model_dir (written by `sd masks fit`); its spec must match."""
    parsed = parse_spec(spec)
    if parsed.kind == "corrupt":
        return model_class("corrupt")(parsed.text, seed=seed)
    how = (f"`sd masks examples --task TASK --n {parsed.n_examples} --seed S --out EX` then "
           f"`sd masks fit --model {parsed.kind} --examples EX --out DIR`")
    if model_dir is None:
        raise UserError(f"mask model {spec!r} needs a fitted model directory: pass `--mask-model DIR` "
                        f"(`mask_model` in a run config); make one with {how}")
    if not Path(model_dir).is_dir():
        raise UserError(f"mask model directory {model_dir} does not exist; make it with {how}")
    info = read_model_json(model_dir)
    if info["spec"] != parsed.text:
        raise UserError(f"mask model directory {model_dir} holds {info['spec']!r}, not {spec!r}; "
                        f"make a {spec} model with {how}")
    return model_class(parsed.kind).load(model_dir)


def make_obs_hook(source: MaskModel) -> Callable[[dict], dict]:
    """obs (keys image (H,W,3) uint8, mask (H,W) bool, parts (H,W) uint8) -> a shallow copy
    with `mask_fm` (H,W) bool added. Used at collection time for train and eval envs."""
    def add_mask_fm(obs: dict) -> dict:
        gt, parts = obs.get("mask"), obs.get("parts")
        mask_fm = source.predict(
            obs["image"][None],
            gt_masks=None if gt is None else gt[None],
            parts=None if parts is None else parts[None])[0]
        out = dict(obs)
        out["mask_fm"] = mask_fm
        return out
    def add_mask_fm_batch(observations: list[dict]) -> list[dict]:
        """The same for several observations in one predict call: what evaluation's lockstep
        envs use (a batch of 5 frames costs ~2x one frame's SegFormer time, not 5x).
        Equal to the per-frame hook for a source without state (tests/test_masks.py)."""
        def stacked(key):
            values = [obs.get(key) for obs in observations]
            return None if any(v is None for v in values) else np.stack(values)
        masks = source.predict(stacked("image"), gt_masks=stacked("mask"), parts=stacked("parts"))
        return [{**obs, "mask_fm": m} for obs, m in zip(observations, masks)]

    add_mask_fm.batch = add_mask_fm_batch
    add_mask_fm.source = source
    # the training checkpoint saves and restores the source's random state through these
    add_mask_fm.state_dict = source.state_dict
    add_mask_fm.load_state_dict = source.load_state_dict
    add_mask_fm.episode_state = source.episode_state
    return add_mask_fm
