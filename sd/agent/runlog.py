"""Run-folder logging: JSONL rows (rundir.LOG_FILES) that can be truncated back
to a checkpoint's byte offsets on resume, TensorBoard scalars (purged past the resume
step), metric averaging between log rows, atomic file writes, provenance."""
from __future__ import annotations

import json
import math
import os
import platform
import shutil
import socket
import subprocess
import time
from pathlib import Path

from sd.agent.rundir import LOG_FILES, TB_DIR
from sd.atomic import atomic_write_text
from sd.runtime import configure_process, cpu_facts, cpu_model, torch_numerics


def clean(value):
    """JSON-safe: NaN/inf -> None, numpy/torch scalars -> float, recursively for lists."""
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    if value is None or isinstance(value, (bool, str, int)):
        return value
    value = float(value)
    return value if math.isfinite(value) else None


class RunLog:
    def __init__(self, out: Path, offsets: dict | None = None, purge_step: int | None = None):
        """offsets None: a fresh run (old logs removed); else truncate each file to its offset."""
        self.out = Path(out)
        if offsets is None:
            for name in LOG_FILES:
                (self.out / name).unlink(missing_ok=True)
            shutil.rmtree(self.out / TB_DIR, ignore_errors=True)
        self.files = {}
        for name in LOG_FILES:
            path = self.out / name
            path.touch()
            with open(path, "r+b") as f:
                f.truncate(offsets.get(name, 0) if offsets else 0)
            self.files[name] = open(path, "a")
        from torch.utils.tensorboard import SummaryWriter
        self.tb = SummaryWriter(str(self.out / TB_DIR), purge_step=purge_step)

    def write(self, name: str, row: dict, step: int, prefix: str = "") -> None:
        row = {k: clean(v) for k, v in row.items()}
        f = self.files[name]
        f.write(json.dumps(row) + "\n")
        f.flush()
        for key, value in row.items():
            if key != "step" and isinstance(value, (int, float)) and not isinstance(value, bool):
                self.tb.add_scalar(prefix + key, value, step)

    def offsets(self) -> dict:
        for f in self.files.values():
            f.flush()
            os.fsync(f.fileno())
        return {name: os.path.getsize(self.out / name) for name in LOG_FILES}

    def close(self) -> None:
        for f in self.files.values():
            f.close()
        self.tb.close()

    def rows(self, name: str) -> list[dict]:
        """The rows of one JSONL log (metrics.jsonl or eval.jsonl)."""
        path = self.out / name
        return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]

    def export_csv(self) -> None:
        import pandas as pd

        for name in LOG_FILES:
            path = self.out / name
            rows = self.rows(name)
            if rows:
                atomic_write_text(path.with_suffix(".csv"), pd.DataFrame(rows).to_csv(index=False))


class Averager:
    """Means of scalar metrics since the last `result()`; its state goes into checkpoints."""

    def __init__(self):
        self.sums: dict[str, float] = {}
        self.counts: dict[str, int] = {}

    def add(self, metrics: dict) -> None:
        values = dict(metrics)
        tensors = [k for k, v in values.items() if hasattr(v, "detach")]
        if tensors:   # one device->host copy for all tensor metrics, not one per metric
            import torch
            device = values[tensors[0]].device
            flat = torch.stack([values[k].detach().to(device, torch.float64).reshape(())
                                for k in tensors]).tolist()
            values.update(zip(tensors, flat))
        for key, value in values.items():
            value = float(value)
            if math.isfinite(value):
                self.sums[key] = self.sums.get(key, 0.0) + value
                self.counts[key] = self.counts.get(key, 0) + 1

    def result(self) -> dict:
        out = {k: self.sums[k] / self.counts[k] for k in sorted(self.sums)}
        self.sums, self.counts = {}, {}
        return out

    def state_dict(self) -> dict:
        return {"sums": dict(self.sums), "counts": dict(self.counts)}

    def load_state_dict(self, state: dict) -> None:
        self.sums, self.counts = dict(state["sums"]), dict(state["counts"])


def provenance(device: str, threads: int) -> dict:
    import importlib.metadata as md

    def version(name):
        try:
            return md.version(name)
        except md.PackageNotFoundError:
            return None

    def git(*args):
        try:
            return subprocess.run(["git", *args], capture_output=True, text=True, timeout=10,
                                  cwd=Path(__file__).resolve().parent).stdout.strip() or None
        except (OSError, subprocess.SubprocessError):
            return None

    import torch
    cpu = cpu_model()
    return {
        "git_commit": git("rev-parse", "HEAD"),
        "git_dirty": bool(git("status", "--porcelain", "--untracked-files=no")),
        "packages": {n: version(n) for n in ("torch", "numpy", "mujoco", "dm-control", "metaworld",
                                             "gymnasium", "segmentation-dreamer")},
        "python": platform.python_version(),
        "device": device,
        "process": configure_process(),   # OMP_WAIT_POLICY, MUJOCO_GL, malloc tuning in force
        "device_name": (torch.cuda.get_device_name() if device == "cuda" else cpu
                        or platform.processor() or platform.machine()),
        # the machine's CPU either way: runs of one study may land on different machines, and
        # CPU numerics (AVX2 vs AVX-512 kernels) and speed differ between them
        # The CPU's vector flags and torch's kernels: what a user comparing two machines'
        # digits needs (bit-identical on one CPU type and torch build, not across them)
        "cpu": cpu_facts(),
        "numerics": torch_numerics(),
        "torch_threads": threads,
        "hostname": socket.gethostname(),
        "start_time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
