"""`sd bench masks`: what a mask model costs per frame on this machine.

Cost does not depend on the weights' values, so randomly initialised models of the real
architectures give the real timings: SegFormer MiT-b0 on 64x64 frames (batch 1 through the
training-time obs hook, and batch 32; at the default 128px network input and the native
64), and optionally PerSAM on a SAM ViT-B (facebook/sam-vit-base sizes) or SlimSAM-77
(nielsr/slimsam-77-uniform sizes) at SAM's 1024 input.
"""
from __future__ import annotations

import os
import time

import numpy as np
import torch

from sd.errors import unknown
from sd.masks.base import atomic_write_json, make_obs_hook

# vision-encoder sizes of SamModel checkpoints (other SamConfig fields are the defaults)
SAM_ARCHS = {"vit-base": {}, "slimsam-77": {"hidden_size": 168, "mlp_dim": 696}}


def _time(fn, n: int) -> float:
    fn()                                                       # warm-up (oneDNN kernel choice)
    start = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - start) / n


def run_bench(persam_arch: str | None = None, frames: int = 50, out_json=None) -> list[dict]:
    from sd.masks.segformer import SegformerMaskModel, SegformerSettings
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (32, 64, 64, 3), dtype=np.uint8)
    obs = {"image": images[0], "mask": np.zeros((64, 64), bool), "parts": np.zeros((64, 64), np.uint8)}
    rows = []
    for input_size in (128, 64):
        model = SegformerMaskModel(5, settings=SegformerSettings(input_size=input_size))
        hook = make_obs_hook(model)
        label = f"segformer-b0 (64x64 frames, {input_size}px input)"
        rows.append({"model": label, "what": "obs hook, batch 1",
                     "ms_per_frame": 1000 * _time(lambda: hook(obs), frames)})
        t = _time(lambda: model.predict(images), max(1, frames // 10))
        rows.append({"model": label, "what": "predict, batch 32", "ms_per_frame": 1000 * t / 32})
    if persam_arch:
        if persam_arch not in SAM_ARCHS:
            raise unknown("SAM architecture", persam_arch, SAM_ARCHS)
        from transformers import SamConfig, SamModel
        from sd.masks.persam import PerSamMaskModel
        sam = SamModel(SamConfig(vision_config=SAM_ARCHS[persam_arch]))
        persam = PerSamMaskModel(sam=sam)
        mask = np.zeros((64, 64), bool)
        mask[20:40, 20:40] = True
        persam.fit(images[:1], mask[None])
        rows.append({"model": f"persam on random-init SAM {persam_arch} (1024)",
                     "what": "predict, batch 1 (encoder + 3 decoder passes)",
                     "ms_per_frame": 1000 * _time(lambda: persam.predict(images[:1]),
                                                  max(1, frames // 25))})
    load = os.getloadavg()[0]
    for row in rows:
        row.update({"torch_threads": torch.get_num_threads(), "load_avg_1min": load})
        print(f"{row['model']:48s} {row['what']:46s} {row['ms_per_frame']:9.1f} ms/frame")
    print(f"(torch threads {torch.get_num_threads()}, 1-min load average {load:.2f})")
    if out_json:
        atomic_write_json(out_json, rows)
    return rows
