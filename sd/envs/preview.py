"""`sd envs preview`: a PNG grid to look at a task's observations and masks.

Rows are steps of a random policy; columns: clean frame, distracted frame, GT mask, masked
target (distracted image * mask, the SD-GT reconstruction target) and the part map (one
colour per relevant part). The clean and the distracted env share seed and actions, so the
rows also show that relevant pixels are identical in both.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from sd.atomic import atomic_write
from sd.errors import UserError

COLUMNS = ("clean", "distracted", "GT mask", "masked target", "parts")


def part_colours(n: int) -> np.ndarray:
    """(n + 1, 3) uint8: black for "not relevant", then distinct hues."""
    import colorsys
    hues = [colorsys.hsv_to_rgb((i * 0.618034) % 1.0, 0.75, 1.0) for i in range(n)]
    return np.array([(0, 0, 0)] + [tuple(int(255 * c) for c in h) for h in hues], np.uint8)


def collect(task: str, *, steps: int, seed: int, **make_kwargs) -> tuple[list, list[str]]:
    """Rows of [clean, distracted, mask, masked, parts] (H, W, 3) uint8 frames."""
    import sd.envs

    clean = sd.envs.make(task, distracted=False, seed=seed, **make_kwargs)
    distracted = sd.envs.make(task, distracted=True, seed=seed, **make_kwargs)
    try:
        colours = part_colours(len(distracted.part_names))
        rng = np.random.default_rng(seed)
        rows = []
        obs_c, _ = clean.reset(seed=seed)
        obs_d, _ = distracted.reset(seed=seed)
        for i in range(steps):
            mask = obs_d["mask"]
            rows.append([
                obs_c["image"], obs_d["image"],
                np.repeat(mask[..., None].astype(np.uint8) * 255, 3, axis=-1),
                obs_d["image"] * mask[..., None],
                colours[obs_d["parts"]],
            ])
            if i + 1 < steps:
                action = rng.uniform(-1, 1, clean.action_space.shape)
                # a few agent steps between rows so the motion is visible
                for _ in range(5):
                    obs_c, *_ = clean.step(action)
                    obs_d, *_ = distracted.step(action)
        return rows, list(distracted.part_names)
    finally:
        clean.close()
        distracted.close()


def write_grid(rows: list, out: str | os.PathLike, *, scale: int = 3,
               title: str = "", legend: list[str] | None = None) -> Path:
    from PIL import Image, ImageDraw

    out = Path(out)
    if out.suffix.lower() != ".png":
        raise UserError(f"preview output must be a .png file, got {str(out)!r}")
    tiles = [[np.kron(t, np.ones((scale, scale, 1), np.uint8)) for t in row] for row in rows]
    h, w = tiles[0][0].shape[:2]
    pad, header = 4, 30
    grid = Image.new("RGB", (len(COLUMNS) * (w + pad) + pad,
                             header + len(rows) * (h + pad) + pad), (255, 255, 255))
    draw = ImageDraw.Draw(grid)
    draw.text((pad, 2), title, fill=(0, 0, 0))
    for c, name in enumerate(COLUMNS):
        draw.text((pad + c * (w + pad), 16), name, fill=(0, 0, 0))
    for r, row in enumerate(tiles):
        for c, tile in enumerate(row):
            grid.paste(Image.fromarray(tile), (pad + c * (w + pad), header + r * (h + pad)))
    if legend:
        colours = part_colours(len(legend))
        strip = Image.new("RGB", (grid.width, 16 * len(legend) + 8), (255, 255, 255))
        sd = ImageDraw.Draw(strip)
        for k, name in enumerate(legend, start=1):
            y = 4 + 16 * (k - 1)
            sd.rectangle((pad, y, pad + 12, y + 12), fill=tuple(int(v) for v in colours[k]))
            sd.text((pad + 18, y), f"{k}: {name}", fill=(0, 0, 0))
        full = Image.new("RGB", (grid.width, grid.height + strip.height), (255, 255, 255))
        full.paste(grid, (0, 0))
        full.paste(strip, (0, grid.height))
        grid = full
    return atomic_write(out, lambda f: grid.save(f, format="PNG"))


def preview(task: str, out: str | os.PathLike, *, steps: int = 4, seed: int = 0,
            scale: int = 3, **make_kwargs) -> Path:
    if steps < 1:
        raise UserError(f"--steps must be >= 1, got {steps}")
    rows, parts = collect(task, steps=steps, seed=seed, **make_kwargs)
    desc = ", ".join(f"{k}={v}" for k, v in make_kwargs.items())
    return write_grid(rows, out, scale=scale, title=f"{task} seed={seed} {desc}",
                      legend=parts)
