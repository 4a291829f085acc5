"""What several test files share: reading a run's jsonl logs, the tiny fixed dataset the
"lowers its objective" tests train on, the flags of a tiny real run of a baseline script,
small real video files, and Meta-World run folders that log success rates."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from sd.agent.replay import Replay

# A baseline script's tiny real run (the task, seed, steps and --out come from the test):
# 50-step episodes, 4 x 16 replay batches, a checkpoint every 100 env steps so kill -9 has
# one to resume from, one evaluation episode every 200.
TINY_RUN = ["--size", "tiny", "--set", "episode_limit=50", "--set", "agent.batch_size=4",
            "--set", "agent.batch_length=16", "--prefill", "100", "--train-ratio", "16",
            "--eval-every", "200", "--eval-episodes", "1", "--render-quality", "fast",
            "--threads", "1", "--no-progress", "--log-every", "100", "--ckpt-every", "100"]


def rows(path) -> list[dict]:
    """The rows of a jsonl log (eval.jsonl, metrics.jsonl)."""
    return [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]


def square_dataset(rng: np.random.Generator, episodes: int = 6, length: int = 40) -> Replay:
    """A replay of a 12 px orange square on grey, moved by the (2-d) actions; reward = its
    horizontal position, so an image and a reward loss have something to learn."""
    replay = Replay(capacity=10_000, chunk=64, seed=0)
    for _ in range(episodes):
        pos = rng.uniform(12, 52, 2)
        for t in range(length):
            action = rng.uniform(-1, 1, 2).astype(np.float32)
            image = np.full((64, 64, 3), 30, np.uint8)
            x, y = pos.astype(int)
            image[y - 6:y + 6, x - 6:x + 6] = (230, 120, 40)
            replay.add({"image": image, "action": action, "reward": np.float32((pos[0] - 32) / 10),
                        "is_first": t == 0, "is_last": t == length - 1, "is_terminal": False})
            pos = np.clip(pos + 3 * action, 8, 56)
    return replay


def write_video(path, frames=12, size=(48, 32), colour=(200, 30, 30)):
    """A small real mp4 (mpeg4) of a moving bar: (width, height) = size."""
    import av

    w, h = size
    with av.open(str(path), "w") as container:
        stream = container.add_stream("mpeg4", rate=25)
        stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
        for i in range(frames):
            image = np.zeros((h, w, 3), np.uint8)
            image[:, (2 * i) % w: (2 * i) % w + 6] = colour
            frame = av.VideoFrame.from_ndarray(image, format="rgb24")
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def success_runs(root, finals: dict) -> list[dict]:
    """Meta-World run folders whose evaluations log success rates: {method: [per-seed final rate]}; 10
    evaluations, the last (the final 10%) at the listed rate."""
    records = []
    for method, rates in finals.items():
        for seed, rate in enumerate(rates):
            run = root / "metaworld-coffee-button" / method / f"seed{seed}"
            run.mkdir(parents=True)
            rows = [{"step": 1000 * i, "return_mean": 100.0 * i, "returns": [100.0 * i] * 4,
                     "length_mean": 250.0, "iou_mean": None, "ious": None,
                     "success_rate": rate if i == 9 else 0.0,
                     "successes": [k < round(4 * rate) if i == 9 else False for k in range(4)]}
                    for i in range(10)]
            (run / "eval.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
            records.append({"task": "metaworld/coffee-button", "method": method, "seed": seed, "dir": str(run)})
    return records
