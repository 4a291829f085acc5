"""Small image grids people look at: env previews, mask rows, qualitative dumps.
Pure numpy + Pillow so it works in headless runs without a plotting backend."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from sd.atomic import atomic_write


def to_rgb(frame: np.ndarray) -> np.ndarray:
    """(H,W) bool/float in [0,1] or (H,W,3) uint8/float -> (H,W,3) uint8."""
    frame = np.asarray(frame)
    if frame.dtype == bool:
        frame = frame.astype(np.uint8) * 255
    elif frame.dtype != np.uint8:
        frame = (np.clip(frame, 0.0, 1.0) * 255).round().astype(np.uint8)
    if frame.ndim == 2:
        frame = np.repeat(frame[..., None], 3, axis=-1)
    return frame


def grid(rows: list[list[np.ndarray]], row_labels: list[str] | None = None,
         scale: int = 2, pad: int = 2, label_width: int = 110) -> np.ndarray:
    """rows[r][c] are frames of equal size; returns one (H', W', 3) uint8 image with a
    text label left of each row."""
    frames = [[to_rgb(f) for f in row] for row in rows]
    h, w = frames[0][0].shape[:2]
    h, w = h * scale, w * scale
    ncols = max(len(r) for r in frames)
    left = label_width if row_labels else 0
    out = np.full((len(frames) * (h + pad) + pad, left + ncols * (w + pad) + pad, 3), 255, np.uint8)
    for r, row in enumerate(frames):
        for c, f in enumerate(row):
            big = np.kron(f, np.ones((scale, scale, 1), np.uint8))
            y, x = pad + r * (h + pad), left + pad + c * (w + pad)
            out[y:y + h, x:x + w] = big
    image = Image.fromarray(out)
    if row_labels:
        draw = ImageDraw.Draw(image)
        for r, label in enumerate(row_labels):
            draw.text((4, pad + r * (h + pad) + h // 2 - 6), label, fill=(0, 0, 0))
    return np.asarray(image)


def save_png(image: np.ndarray, path: str | os.PathLike) -> Path:
    """Atomic PNG write (temp file in the same folder, then rename)."""
    return atomic_write(path, lambda f: Image.fromarray(image).save(f, format="PNG"))
