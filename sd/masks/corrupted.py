"""Corrupted ground truth: a mask source that degrades the simulator's GT mask in controlled
ways, making the paper's "noisy foundation model" story measurable (robustness sweep of
selective vs naive L2).

Spec: `corrupt-OP[+OP...]`, applied in the order written:
    dropP     drop each relevant part (parts id k >= 1) with probability P per frame
    erodeK    K-pixel erosion (disk of radius K; the image border does not erode)
    dilateK   K-pixel dilation (disk of radius K)
    flickerP  replace the whole mask by an empty one with probability P per frame
e.g. `corrupt-drop0.3`, `corrupt-erode1`, `corrupt-drop0.2+erode1`.

Deterministic given the seed: one numpy Generator, advanced by every predict call by an
amount that depends only on the batch size (never on the mask contents). Its state is
`state_dict()` (plain data), saved in training checkpoints so that a resumed run draws the
same corruptions as an uninterrupted one.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy import ndimage

from sd.masks.base import MaskModel, read_model_json, write_model_json
from sd.masks.specs import (MAX_PARTS, OPS, PROBABILITY_OPS, RADIUS_OPS,  # noqa: F401 (re-exported)
                            parse_corruptions, parse_spec)

def _disk(radius: int) -> np.ndarray:
    """(1, 2r+1, 2r+1) footprint: a disk in the image plane, nothing across the batch."""
    yy, xx = np.mgrid[-radius:radius + 1, -radius:radius + 1]
    return (yy ** 2 + xx ** 2 <= radius ** 2)[None]


class CorruptedGT(MaskModel):

    def __init__(self, spec: str, *, seed: int = 0):
        parsed = parse_spec(spec)
        if parsed.kind != "corrupt":
            raise ValueError(f"CorruptedGT got a {parsed.kind} spec")
        self.spec = parsed.text
        self.ops = parsed.corruptions
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.name = f"{self.spec} (corrupted simulator GT)"

    def predict(self, images, *, gt_masks=None, parts=None):
        if gt_masks is None:
            raise ValueError(f"{self.spec} corrupts the GT mask: predict needs gt_masks")
        mask = np.asarray(gt_masks, dtype=bool).copy()                # (B, H, W)
        batch = mask.shape[0]
        for op, value in self.ops:
            if op == "drop":
                if parts is None:
                    raise ValueError(f"{self.spec}: drop needs the GT parts map")
                drop = self.rng.random((batch, MAX_PARTS)) < value     # (B, 256) per part id
                drop[:, 0] = False
                part_ids = np.asarray(parts).astype(np.intp)           # (B, H, W)
                dropped = np.take_along_axis(drop, part_ids.reshape(batch, -1), axis=1)
                mask &= ~dropped.reshape(mask.shape)
            elif op == "flicker":
                empty = self.rng.random(batch) < value                 # (B,)
                mask[empty] = False
            elif op == "erode":
                mask = ndimage.binary_erosion(mask, structure=_disk(value), border_value=1)
            elif op == "dilate":
                mask = ndimage.binary_dilation(mask, structure=_disk(value))
        return mask

    def state_dict(self) -> dict:
        return {"spec": self.spec, "rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        if state.get("spec") != self.spec:
            raise ValueError(f"mask source state is for {state.get('spec')!r}, not {self.spec!r}")
        self.rng.bit_generator.state = state["rng"]

    def episode_state(self, seed: int) -> dict:
        return {"spec": self.spec, "rng": np.random.default_rng(seed).bit_generator.state}

    def save(self, directory):
        Path(directory).mkdir(parents=True, exist_ok=True)
        write_model_json(directory, {"spec": self.spec, "name": self.name, "kind": "corrupt",
                                     "label": "corrupted simulator GT", "seed": self.seed,
                                     "corruptions": [list(o) for o in self.ops]})

    @classmethod
    def load(cls, directory):
        info = read_model_json(directory)
        return cls(info["spec"], seed=info.get("seed", 0))
