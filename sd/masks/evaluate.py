"""Quality report of a mask source: IoU / precision / recall against the simulator's GT mask
on held-out distracted frames (test-split videos, unseen by example collection and
fitting), the recall of each task-relevant part alone (a small object such as
coffee-button's button weighs little in the pooled numbers), plus wall time to fit (from
model.json) and to predict.

Test frames: a uniform-random agent, every `stride`-th agent step, a fresh episode every
`per_episode` frames; simulator seeds are offset so they never coincide with the example
seeds. Deterministic given (task, frames, seed).
"""
from __future__ import annotations

import csv
import io
import json
import os
import time

import numpy as np
import torch

from sd.masks.base import MaskModel, atomic_write_bytes
from sd.masks.metrics import binary_stats, frame_iou

TEST_SEED_OFFSET = 10_000_000   # test episodes' reset seeds start here (examples use seed*1000+i)
STRIDE = 5                      # agent steps between test frames (consecutive frames are near-copies)
PER_EPISODE = 40                # frames per episode: 200 agent steps, within every task's episode
CSV_FIELDS = ("task", "spec", "name", "label", "n_examples", "seed", "frames", "iou", "precision",
              "recall", "frame_iou_mean", "frame_iou_p10", "empty_pred_frac", "part_recall",
              "fit_seconds", "predict_batch_size", "predict_seconds_per_batch", "predict_ms_per_frame_batch1",
              "torch_threads", "load_avg_1min", "model_dir")


def collect_test_frames(task: str, frames: int, seed: int = 0, *, videos=None, image_size: int = 64,
                        relevance: str = "default", stride: int = STRIDE,
                        per_episode: int = PER_EPISODE):
    """-> images (F,H,W,3) uint8, masks (F,H,W) bool, parts (F,H,W) uint8 from the test split,
    and the part names (part k of `parts` is names[k - 1])."""
    import sd.envs
    env = sd.envs.make(task, distracted=True, split="test", seed=TEST_SEED_OFFSET + seed,
                       image_size=image_size, action_repeat=2, relevance=relevance, videos=videos)
    rng = np.random.default_rng([TEST_SEED_OFFSET, seed])
    images, masks, parts = [], [], []
    try:
        episode = 0
        while len(images) < frames:
            obs, _ = env.reset(seed=TEST_SEED_OFFSET + seed * 1000 + episode)
            episode += 1
            for _ in range(min(per_episode, frames - len(images))):
                done = False
                for _ in range(stride):
                    obs, _, terminated, truncated, _ = env.step(
                        rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
                    if terminated or truncated:
                        done = True
                        break
                images.append(obs["image"]); masks.append(obs["mask"]); parts.append(obs["parts"])
                if done:
                    break
        names = tuple(env.part_names)
    finally:
        env.close()
    return np.stack(images), np.stack(masks), np.stack(parts), names


def mask_stats(pred: np.ndarray, truth: np.ndarray) -> dict:
    """Pooled IoU/precision/recall over all pixels of (F,H,W) bool arrays, plus per-frame IoU
    summaries. Empty denominators count as perfect (nothing to find / nothing claimed)."""
    per_frame = frame_iou(pred, truth)
    return {**binary_stats(torch.from_numpy(pred), torch.from_numpy(truth)),
            "frame_iou_mean": float(per_frame.mean()),
            "frame_iou_p10": float(np.percentile(per_frame, 10)),
            "empty_pred_frac": float((pred.sum((1, 2)) == 0).mean())}


def part_stats(pred: np.ndarray, parts: np.ndarray, names) -> dict:
    """Per task-relevant part (parts: (F,H,W) ids, part k = names[k - 1]): its share of all
    pixels and the fraction of its pixels the prediction keeps (None where the part is never
    in view). Recall alone: a pixel claimed outside the GT mask belongs to no part, so
    precision has no per-part form."""
    out = {}
    for k, name in enumerate(names, start=1):
        where = parts == k
        pixels = int(where.sum())
        out[name] = {"share": pixels / parts.size,
                     "recall": float((pred & where).sum() / pixels) if pixels else None}
    return out


def part_recall_json(stats: dict) -> str:
    """part_stats as the CSV's `part_recall` cell (a JSON object in part order, 4 digits)."""
    return json.dumps({name: {"share": round(v["share"], 6),
                              "recall": None if v["recall"] is None else round(v["recall"], 4)}
                       for name, v in stats.items()})


def evaluate(source: MaskModel, images, masks, parts, *, part_names=None, batch_size: int = 32,
             batch1_frames: int = 20) -> tuple[dict, np.ndarray]:
    """Predict every frame in batches of `batch_size`; time those batches and `batch1_frames`
    single-frame calls (the per-step cost of the training-time obs hook). With `part_names`,
    also each part's recall (`part_recall`, part_stats).
    Returns (metrics, predictions (F,H,W) bool)."""
    preds, batch_times = [], []
    for start in range(0, len(images), batch_size):
        sl = slice(start, start + batch_size)
        t = time.perf_counter()
        preds.append(source.predict(images[sl], gt_masks=masks[sl], parts=parts[sl]))
        if len(images[sl]) == batch_size:
            batch_times.append(time.perf_counter() - t)
    pred = np.concatenate(preds)
    if pred.shape != masks.shape or pred.dtype != bool:
        raise RuntimeError(f"{source.name} predicted {pred.shape} {pred.dtype}; expected {masks.shape} bool")
    k = min(batch1_frames, len(images))
    t = time.perf_counter()
    for i in range(k):
        source.predict(images[i:i + 1], gt_masks=masks[i:i + 1], parts=parts[i:i + 1])
    batch1 = (time.perf_counter() - t) / max(k, 1)
    out = mask_stats(pred, masks)
    if part_names is not None:
        out["part_recall"] = part_recall_json(part_stats(pred, parts, part_names))
    out.update({"frames": len(images), "predict_batch_size": batch_size,
                "predict_seconds_per_batch": float(np.median(batch_times)) if batch_times else float("nan"),
                "predict_ms_per_frame_batch1": batch1 * 1000,
                "torch_threads": torch.get_num_threads(), "load_avg_1min": os.getloadavg()[0]})
    return out, pred


def write_csv(rows: list[dict], path) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CSV_FIELDS, extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: (f"{v:.4f}" if isinstance(v, float) else v) for k, v in row.items()})
    atomic_write_bytes(path, buf.getvalue().encode())
