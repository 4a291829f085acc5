"""Do bf16-autocast updates learn like fp32 ones? Trains the same agent twice (same seed, same
fixed dataset of four 16 x 32 batches of blocky, learnable images; reward = first action
component) in fp32 and in bf16 and prints the mean losses of the first 5 and the last fifth
of the updates side by side. bf16 is worth keeping only where they match closely.

    python scripts/check_bf16_losses.py [--size xs] [--updates 100] [--device cpu|cuda]
"""
from __future__ import annotations

import argparse

import numpy as np

KEYS = ("loss/image", "loss/reward", "loss/critic", "loss/actor")


def dataset(seed: int = 0, batches: int = 4, B: int = 16, T: int = 32, A: int = 6) -> list[dict]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(batches):
        blocks = rng.integers(0, 256, (B, 1, 8, 8, 3), dtype=np.uint8)
        image = blocks.repeat(8, 2).repeat(8, 3).repeat(T, 1)             # (B, T, 64, 64, 3)
        action = rng.uniform(-1, 1, (B, T, A)).astype(np.float32)
        is_first = np.zeros((B, T), bool)
        is_first[:, 0] = True
        out.append(dict(image=image, action=action, reward=action[..., 0].copy(),
                        is_first=is_first, is_terminal=np.zeros((B, T), bool)))
    return out


def run(precision: str, size: str, updates: int, device: str) -> np.ndarray:
    import torch

    from sd.agent.agent import Agent
    from sd.agent.config import make_config
    from sd.methods import load_method

    torch.manual_seed(0)
    cfg = make_config(size=size, sets=["agent.batch_size=16", "agent.batch_length=32",
                                       f"agent.precision={precision}"])
    agent = Agent(cfg.agent, load_method("dreamer"), 6, device, seed=0)
    data = dataset()
    rows = []
    for i in range(updates):
        metrics = agent.update(data[i % len(data)])
        rows.append([float(metrics[k]) for k in KEYS])
    return np.array(rows)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--size", default="xs")
    p.add_argument("--updates", type=int, default=100)
    p.add_argument("--device", default="cpu")
    args = p.parse_args(argv)
    from sd.runtime import configure_process
    configure_process()            # before torch: allocator and OpenMP settings

    hist = {prec: run(prec, args.size, args.updates, args.device) for prec in ("fp32", "bf16")}
    tail = max(1, args.updates // 5)
    print(f"{'loss':14s} {'fp32 first 5':>13s} {'bf16 first 5':>13s} {'fp32 last 1/5':>14s} "
          f"{'bf16 last 1/5':>14s} {'rel. diff':>9s}")
    for j, key in enumerate(KEYS):
        f0, b0 = hist["fp32"][:5, j].mean(), hist["bf16"][:5, j].mean()
        f1, b1 = hist["fp32"][-tail:, j].mean(), hist["bf16"][-tail:, j].mean()
        print(f"{key:14s} {f0:13.4f} {b0:13.4f} {f1:14.4f} {b1:14.4f} {abs(b1 - f1) / max(abs(f1), 1e-8):9.2%}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
