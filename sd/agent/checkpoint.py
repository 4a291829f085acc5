"""The resume checkpoint's format: tensors and plain data only, read back with
`torch.load(weights_only=True)` so that a file planted in a shared results folder cannot run
code, plus the process-wide random generators as such data. What goes into a checkpoint is
decided by the training loop (sd.agent.run.Run.save_checkpoint)."""
from __future__ import annotations

import pickle
import random
import re
from pathlib import Path

import numpy as np
import torch

from sd.errors import UserError

# 2: tensors and plain data only (read back with weights_only=True), global RNG states
CKPT_VERSION = 2

def load_checkpoint(path: Path) -> dict:
    """Read a resume checkpoint: tensors and plain data only (weights_only=True), so a file
    planted in a shared results folder cannot run code; anything else is a one-line error."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
        if not isinstance(state, dict) or state.get("version") != CKPT_VERSION:
            raise ValueError("unknown checkpoint format"
                             + (f" (version {state.get('version')!r}, expected {CKPT_VERSION})"
                                if isinstance(state, dict) else ""))
        return state
    except pickle.UnpicklingError as exc:
        found = re.search(r"GLOBAL ([\w.]+)", str(exc))
        what = f" ({found.group(1)})" if found else ""
        raise UserError(f"refusing checkpoint {path}: it holds a pickled Python object{what}, "
                        f"not only tensors and plain data, and loading it could run code; "
                        f"delete {path.parent} to start the run over") from None
    except Exception as exc:  # noqa: BLE001 (any failure to read means corrupt)
        detail = " ".join(str(exc).split())[:300]
        raise UserError(f"corrupt checkpoint {path} ({type(exc).__name__}: {detail}); "
                        f"delete {path.parent} to start the run over") from None


def global_rng_state() -> dict:
    """The process-wide random generators (torch CPU and CUDA, numpy's global, Python's
    `random`) as tensors and plain data. The training loop draws from explicit generators,
    but whatever draws from these (a library, a baseline) then resumes exactly too."""
    np_state = np.random.get_state(legacy=False)
    return {
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_initialized() else [],
        "numpy": {**np_state, "state": {"key": np_state["state"]["key"].tolist(),
                                        "pos": int(np_state["state"]["pos"])}},
        "python": random.getstate(),
    }


def set_global_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    if state["cuda"] and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
    np_state = state["numpy"]
    np.random.set_state({**np_state, "state": {
        "key": np.asarray(np_state["state"]["key"], np.uint32), "pos": np_state["state"]["pos"]}})
    version, internal, gauss = state["python"]
    random.setstate((version, tuple(internal), gauss))
