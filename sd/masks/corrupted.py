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
amount that depends only on the batch size (never on the mask contents).
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from scipy import ndimage

from sd.errors import UserError
from sd.masks.base import MaskModel, read_model_json, write_model_json

PROBABILITY_OPS = ("drop", "flicker")
RADIUS_OPS = ("erode", "dilate")
OPS = PROBABILITY_OPS + RADIUS_OPS
MAX_PARTS = 256                  # parts is uint8, so ids are < 256


def parse_corruptions(text: str, spec: str) -> tuple:
    """'drop0.2+erode1' -> (('drop', 0.2), ('erode', 1))."""
    if not text:
        raise UserError(f"mask model {spec!r}: expected corrupt-OP with OP one of "
                        f"{', '.join(o + ('P' if o in PROBABILITY_OPS else 'K') for o in OPS)}")
    ops = []
    for item in text.split("+"):
        match = re.fullmatch(r"([a-z]+)([0-9]*\.?[0-9]+)", item)
        op = match.group(1) if match else item
        if not match or op not in OPS:
            raise UserError(f"mask model {spec!r}: unknown corruption {item!r}; valid: "
                            "drop<P>, flicker<P> (0 <= P <= 1), erode<K>, dilate<K> (K >= 1 pixels)")
        value = float(match.group(2))
        if op in PROBABILITY_OPS and not 0.0 <= value <= 1.0:
            raise UserError(f"mask model {spec!r}: {op} probability {value} is not in [0, 1]")
        if op in RADIUS_OPS:
            if value != int(value) or value < 1:
                raise UserError(f"mask model {spec!r}: {op} radius {match.group(2)!r} must be an integer >= 1")
            value = int(value)
        ops.append((op, value))
    return tuple(ops)


def _disk(radius: int) -> np.ndarray:
    """(1, 2r+1, 2r+1) footprint: a disk in the image plane, nothing across the batch."""
    yy, xx = np.mgrid[-radius:radius + 1, -radius:radius + 1]
    return (yy ** 2 + xx ** 2 <= radius ** 2)[None]


class CorruptedGT(MaskModel):

    def __init__(self, spec: str, *, seed: int = 0):
        from sd.masks.base import parse_spec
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

    def save(self, directory):
        Path(directory).mkdir(parents=True, exist_ok=True)
        write_model_json(directory, {"spec": self.spec, "name": self.name, "kind": "corrupt",
                                     "label": "corrupted simulator GT", "seed": self.seed,
                                     "corruptions": [list(o) for o in self.ops]})

    @classmethod
    def load(cls, directory):
        info = read_model_json(directory)
        return cls(info["spec"], seed=info.get("seed", 0))
