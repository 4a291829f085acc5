"""Example collection: the few (RGB, GT mask) pairs a mask model is adapted with.

N = 1: a state from the initial-state distribution (a reset, no steps).
N > 1: states visited by a random agent: example i is the state after k_i ~ U{1..horizon}
       uniform-random actions from its own reset, so the examples are spread over poses.
Frames are distracted (train split videos). Multi-object tasks: the env's mask is already
the union of all relevant parts (parts keeps which part is which).

An examples directory holds
    examples.npz        images (N,H,W,3) uint8, masks (N,H,W) bool, parts (N,H,W) uint8,
                        steps (N,) int, actions (sum(steps), A) float32 (to replay the
                        states), backgrounds (M,H,W,3) uint8 train-split distraction frames
                        (for copy-paste augmentation; no agent in them)
    contact_sheet.png   per example: RGB, relevant pixels highlighted, the binary mask
    examples.json       what was collected and how (written last: marks a complete dir)
A person can replace the masks (hand annotation) as long as the arrays keep their shapes.
"""
from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sd.errors import UserError
from sd.masks.base import atomic_write_bytes, atomic_write_json

EXAMPLES_FILE = "examples.npz"
META_FILE = "examples.json"
SHEET_FILE = "contact_sheet.png"
RANDOM_AGENT_HORIZON = 200   # max random-agent steps before an N > 1 example (< every episode length)
N_BACKGROUNDS = 256          # distraction frames saved for copy-paste augmentation
MAX_TRIES = 10               # re-draws when a state shows no relevant pixel


@dataclass
class Examples:
    images: np.ndarray                 # (N, H, W, 3) uint8
    masks: np.ndarray                  # (N, H, W) bool
    parts: np.ndarray                  # (N, H, W) uint8
    backgrounds: np.ndarray            # (M, H, W, 3) uint8
    steps: np.ndarray                  # (N,) random-agent steps before each example
    actions: np.ndarray                # (sum(steps), A) float32
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.images)


def reset_seed(seed: int, index: int) -> int:
    """The env reset seed of example `index` (kept in examples.json too)."""
    return int(seed) * 1000 + int(index)


def collect_examples(task: str, n: int, seed: int, *, videos=None, image_size: int = 64,
                     relevance: str = "default", horizon: int = RANDOM_AGENT_HORIZON) -> Examples:
    """Deterministic given (task, n, seed, videos, image_size, relevance, horizon)."""
    import sd.envs
    from sd.masks.augment import distraction_frames
    if not isinstance(n, int) or n < 1:
        raise UserError(f"number of examples must be a positive integer, got {n!r}")
    if task not in sd.envs.TASKS:
        from sd.errors import unknown
        raise unknown("task", task, sd.envs.TASKS)
    env = sd.envs.make(task, distracted=True, split="train", seed=seed, image_size=image_size,
                       action_repeat=2, relevance=relevance, videos=videos)
    act_dim = env.action_space.shape[0]
    images, masks, parts, steps, actions, records = [], [], [], [], [], []
    try:
        for i in range(n):
            rng = np.random.default_rng([int(seed), i])
            for attempt in range(MAX_TRIES):
                k = 0 if n == 1 else int(rng.integers(1, horizon + 1))
                obs, info = env.reset(seed=reset_seed(seed, i) + 100_000 * attempt)
                acts = rng.uniform(-1, 1, (k,) + env.action_space.shape).astype(np.float32)
                taken = 0
                for a in acts:
                    obs, _, terminated, truncated, info = env.step(a)
                    taken += 1
                    if terminated or truncated:
                        break
                if obs["mask"].any():
                    break
            images.append(obs["image"]); masks.append(obs["mask"]); parts.append(obs["parts"])
            steps.append(taken); actions.append(acts[:taken])
            records.append({"index": i, "reset_seed": reset_seed(seed, i) + 100_000 * attempt,
                            "steps": taken, "video": info.get("video"),
                            "video_frame": info.get("video_frame"),
                            "relevant_fraction": float(obs["mask"].mean())})
        spec_info = dict(env.spec_info)
    finally:
        env.close()
    backgrounds = distraction_frames(N_BACKGROUNDS, image_size, seed=seed, videos=videos, split="train")
    meta = {"task": task, "n": n, "seed": int(seed), "split": "train", "distracted": True,
            "image_size": image_size, "action_repeat": 2, "relevance": relevance,
            "relevant_parts": spec_info.get("relevant_parts"), "videos": spec_info.get("videos"),
            "videos_arg": None if videos is None else str(videos),
            "how": "initial state (reset)" if n == 1 else
                   f"random agent, U{{1..{horizon}}} steps from a reset per example",
            "horizon": horizon, "n_backgrounds": N_BACKGROUNDS, "examples": records}
    return Examples(images=np.stack(images), masks=np.stack(masks), parts=np.stack(parts),
                    backgrounds=backgrounds, steps=np.asarray(steps, np.int64),
                    actions=np.concatenate(actions).reshape(-1, act_dim).astype(np.float32),
                    meta=meta)


def contact_sheet(images: np.ndarray, masks: np.ndarray, scale: int = 3, gap: int = 4) -> np.ndarray:
    """(N,H,W,3) uint8 + (N,H,W) bool -> (3 rows x N columns) uint8 sheet: RGB, relevant pixels
    highlighted (the rest dimmed), and the binary mask; each tile upscaled `scale` times."""
    n, h, w = masks.shape
    dim = (images * 0.25).astype(np.uint8)
    highlight = np.where(masks[..., None], images, dim)
    binary = np.repeat(masks[..., None] * np.uint8(255), 3, axis=-1)
    rows = [images, highlight, binary]
    th, tw = h * scale, w * scale
    sheet = np.full((3 * th + 4 * gap, n * tw + (n + 1) * gap, 3), 255, np.uint8)
    for r, row in enumerate(rows):
        for c in range(n):
            tile = row[c].repeat(scale, 0).repeat(scale, 1)
            y, x = gap + r * (th + gap), gap + c * (tw + gap)
            sheet[y:y + th, x:x + tw] = tile
    return sheet


def _png_bytes(array: np.ndarray) -> bytes:
    from PIL import Image
    buf = io.BytesIO()
    Image.fromarray(array).save(buf, format="PNG")
    return buf.getvalue()


def save_examples(examples: Examples, out_dir) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / META_FILE).unlink(missing_ok=True)        # the dir is incomplete until it is rewritten
    buf = io.BytesIO()
    np.savez_compressed(buf, images=examples.images, masks=examples.masks, parts=examples.parts,
                        backgrounds=examples.backgrounds, steps=examples.steps,
                        actions=examples.actions)
    atomic_write_bytes(out / EXAMPLES_FILE, buf.getvalue())
    atomic_write_bytes(out / SHEET_FILE, _png_bytes(contact_sheet(examples.images, examples.masks)))
    atomic_write_json(out / META_FILE, examples.meta)
    return out


def load_examples(directory) -> Examples:
    directory = Path(directory)
    if not (directory / META_FILE).is_file() or not (directory / EXAMPLES_FILE).is_file():
        raise UserError(f"{directory} is not an examples directory (no {META_FILE}/{EXAMPLES_FILE}); "
                        "make one with `sd masks examples --task TASK --n N --seed S --out DIR`")
    try:
        meta = json.loads((directory / META_FILE).read_text())
        with np.load(directory / EXAMPLES_FILE, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (json.JSONDecodeError, OSError, ValueError) as exc:
        raise UserError(f"corrupt examples directory {directory}: {str(exc).splitlines()[0]}") from None
    images, masks = arrays["images"], arrays["masks"].astype(bool)
    if images.ndim != 4 or images.shape[-1] != 3 or masks.shape != images.shape[:3]:
        raise UserError(f"examples in {directory}: images {images.shape} and masks {masks.shape} "
                        "must be (N,H,W,3) and (N,H,W)")
    n = len(images)
    empty = lambda shape, dtype: np.zeros(shape, dtype)
    return Examples(images=images.astype(np.uint8), masks=masks,
                    parts=arrays.get("parts", masks.astype(np.uint8)),
                    backgrounds=arrays.get("backgrounds", empty((0,) + images.shape[1:], np.uint8)),
                    steps=arrays.get("steps", empty((n,), np.int64)),
                    actions=arrays.get("actions", empty((0, 1), np.float32)), meta=meta)
