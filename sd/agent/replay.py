"""Uniform sequence replay over one stream of transitions, with FIFO capacity and
append-only persistence in chunk files.

A transition is a dict of numpy values (image (H, W, 3) uint8, mask (H, W) bool, action
(A,) float32, reward, is_first, is_last, is_terminal, ...); every key given is stored.
Sequences of length T are sampled uniformly among all windows of the stream (they may
cross episode boundaries: `is_first` resets the RSSM there) and `is_first[:, 0]` is set,
as in DreamerV3's replay.

Persistence: each full chunk is written once, atomically, to `directory/NNNNNN.npz`;
`state_dict()` holds the counters, the RNG and the partial last chunk, so a checkpoint is
small and a resume reloads exactly the transitions the checkpoint had. A chunk that leaves
the window leaves memory at once, but its file stays until a checkpoint that no longer
needs it is written (`release`): a run killed in between resumes from its last checkpoint.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from sd.atomic import atomic_write


class Replay:
    def __init__(self, capacity: int, chunk: int = 1024, directory: str | Path | None = None,
                 seed: int = 0):
        self.capacity, self.chunk = int(capacity), int(chunk)
        self.directory = Path(directory) if directory else None
        self.chunks: dict[int, dict[str, np.ndarray]] = {}   # chunk index -> key -> array
        self.count = 0                                        # transitions ever added
        self.rng = np.random.default_rng(seed)

    # --- adding ---------------------------------------------------------------------------
    def add(self, step: dict) -> None:
        index, offset = divmod(self.count, self.chunk)
        if index not in self.chunks:
            self.chunks[index] = {k: np.empty((self.chunk, *np.shape(v)), np.asarray(v).dtype)
                                  for k, v in step.items()}
        arrays = self.chunks[index]
        if set(arrays) != set(step):
            raise ValueError(f"replay keys changed: {sorted(arrays)} vs {sorted(step)}")
        for key, value in step.items():
            arrays[key][offset] = value
        self.count += 1
        if offset == self.chunk - 1:
            self._write_chunk(index)
            self._evict()

    def _write_chunk(self, index: int) -> None:
        if not self.directory:
            return
        atomic_write(self.directory / f"{index:06d}.npz", lambda f: np.savez(f, **self.chunks[index]),
                     durable=True)

    def _evict(self) -> None:
        """Drop chunks that are fully out of the window from memory (files: `release`)."""
        oldest_kept = (self.count - self.capacity) // self.chunk
        for index in [i for i in self.chunks if i < oldest_kept]:
            del self.chunks[index]

    def _first_needed(self, count: int) -> int:
        """The oldest chunk a state with `count` transitions loads."""
        return max(0, (count - self.capacity) // self.chunk)

    def release(self, state: dict) -> None:
        """Once `state` (a state_dict) is safely in a checkpoint: delete the chunk files
        older than any it needs (evicted since an earlier checkpoint)."""
        if not self.directory:
            return
        first = self._first_needed(state["count"])
        for index, path in self._chunk_files():
            if index < first:
                path.unlink(missing_ok=True)

    def _chunk_files(self):
        """(index, path) of the chunk files in the directory."""
        for path in self.directory.glob("*.npz"):
            stem = path.name.split(".")[0]
            if stem.isdigit():
                yield int(stem), path

    # --- sampling -------------------------------------------------------------------------
    @property
    def start(self) -> int:
        """Absolute index of the oldest stored transition."""
        return max(0, self.count - self.capacity, min(self.chunks, default=0) * self.chunk)

    def __len__(self) -> int:
        return self.count - self.start

    def sample(self, batch: int, length: int) -> dict:
        """(B, T, ...) numpy arrays of B uniformly drawn windows of length T."""
        if len(self) < length:
            raise ValueError(f"replay holds {len(self)} transitions, need {length}")
        starts = self.rng.integers(self.start, self.count - length + 1, size=batch)
        out = self.gather(starts[:, None] + np.arange(length)[None])   # (B, T) absolute
        if "is_first" in out:
            out["is_first"][:, 0] = True
        return out

    def gather(self, index, keys=None) -> dict:
        """The stored transitions at absolute indices `index` (any shape, all within
        [start, count)) as arrays of shape index.shape + the key's shape; `keys` limits
        which. Draws no random numbers and leaves is_first as stored."""
        index = np.asarray(index)
        chunk_of, offset = np.divmod(index, self.chunk)
        keys = keys or next(iter(self.chunks.values())).keys()
        # which chunk serves which index: the same for every key, so grouped once
        groups = [(self.chunks[int(c)], sel, offset[sel])
                  for c in np.unique(chunk_of) for sel in [chunk_of == c]]
        out = {}
        for key in keys:
            first = groups[0][0][key]
            arr = np.empty((*index.shape, *first.shape[1:]), first.dtype)
            for chunk, sel, where in groups:
                arr[sel] = chunk[key][where]
            out[key] = arr
        return out

    def latest(self, length: int) -> dict:
        """The most recent window of `length` transitions as (1, T, ...) arrays; draws no
        random numbers (used for qualitative dumps without disturbing training)."""
        length = min(length, len(self))
        out = self.gather(np.arange(self.count - length, self.count)[None])
        if "is_first" in out:
            out["is_first"][:, 0] = True
        return out

    # --- checkpoint -----------------------------------------------------------------------
    def state_dict(self) -> dict:
        index, offset = divmod(self.count, self.chunk)
        # tensors, not numpy arrays: checkpoints are read back with torch.load(weights_only=True)
        partial = {k: torch.from_numpy(v[:offset].copy())
                   for k, v in self.chunks.get(index, {}).items()}
        return {"count": self.count, "chunk": self.chunk, "capacity": self.capacity,
                "partial": partial, "rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict, prune: bool = True) -> None:
        """Restore from a checkpoint: full chunks from the directory, the rest inline. A
        resume (`prune`) deletes chunk files past the checkpoint (written after it, and
        written again as the run goes on); a reader of a run that may still be training
        passes prune=False and leaves the folder as it is."""
        if state["chunk"] != self.chunk:
            raise ValueError(f"replay chunk size {state['chunk']} != {self.chunk}")
        self.chunks.clear()
        self.count = state["count"]
        self.rng.bit_generator.state = state["rng"]
        full = self.count // self.chunk
        first = self._first_needed(self.count)
        for index in range(first, full):
            path = self.directory / f"{index:06d}.npz"
            with np.load(path, allow_pickle=False) as data:
                self.chunks[index] = {k: data[k] for k in data.files}
        partial = {k: v.numpy() if isinstance(v, torch.Tensor) else np.asarray(v)
                   for k, v in (state["partial"] or {}).items()}
        if partial and any(len(v) for v in partial.values()):
            arrays = {k: np.empty((self.chunk, *v.shape[1:]), v.dtype) for k, v in partial.items()}
            for k, v in partial.items():
                arrays[k][:len(v)] = v
            self.chunks[full] = arrays
        if self.directory and prune:                              # stale files past the checkpoint
            for index, path in self._chunk_files():
                if not first <= index < full:
                    path.unlink(missing_ok=True)
