"""Atomic file writes for the whole suite (agent, envs, masks and the analysis): write a
temp file in the target folder, then os.replace it, so a reader (another run, Snakemake, a
resumed job) never sees a half-written file and an existing result is never lost half-way.
Every file is created mode 0644 (mkstemp's 0600 would hide results from a shared folder or
a web server). Torch-free: the analysis imports it too."""
from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path
from typing import Callable, IO

MODE = 0o644


def _fsync(path: str | os.PathLike) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, durable: bool = False):
    """Yield a temp path beside `path` (same suffix, so writers that infer the format from
    the extension -- matplotlib, pandas -- still do the right thing); rename it over `path`
    with mode 0644 on success, delete it on error. `durable`: the file's data reach the
    disk before the rename and the rename before returning (fsync of the file, then of its
    folder), so a machine that crashes right after cannot bring back an empty or truncated
    file under the name -- for checkpoints and replay, which a long run resumes from."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}")
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, MODE)
        if durable:
            _fsync(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    if durable:
        _fsync(path.parent)


def atomic_write(path: str | os.PathLike, write: Callable[[IO[bytes]], None],
                 durable: bool = False) -> Path:
    """write(f) into a binary file object that becomes `path` atomically (`durable`: see
    atomic_path)."""
    with atomic_path(path, durable) as tmp:
        with open(tmp, "wb") as f:
            write(f)
    return Path(path)


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    return atomic_write(path, lambda f: f.write(text.encode()))


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    return atomic_write(path, lambda f: f.write(data))


def atomic_write_json(path: str | os.PathLike, obj) -> Path:
    return atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


def atomic_write_csv(path: str | os.PathLike, frame) -> Path:
    """A pandas DataFrame as CSV (no index)."""
    with atomic_path(path) as tmp:
        frame.to_csv(tmp, index=False)
    return Path(path)


def atomic_save_figure(fig, path: str | os.PathLike, **kwargs) -> Path:
    """fig.savefig(path) atomically; the format comes from `path`'s extension."""
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip("."), **kwargs)
    return path
