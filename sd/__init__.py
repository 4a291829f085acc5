"""Segmentation Dreamer: task-relevant reconstruction for visual control with distractions.

Subpackages:
    sd.envs    distracted DMC / Meta-World environments with ground-truth relevance masks
    sd.agent   DreamerV3 in PyTorch (world model, actor-critic, replay, training loop)
    sd.method  Segmentation Dreamer's change to the agent (targets, mask head, selective L2)
    sd.masks   foundation-model masks (examples, SegFormer, PerSAM, corrupted GT)
"""
import os as _os

# Headless rendering by default (Mesa llvmpipe on CPU machines); a user's choice wins.
_os.environ.setdefault("MUJOCO_GL", "egl")
if _os.environ["MUJOCO_GL"] == "egl":
    _os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

# On a machine shared with other processes, OpenMP threads that spin while waiting for a
# descheduled team mate make every parallel op wait for a whole time slice: measured on the
# 2-core dev machine at load ~3, an S update took 40-45 s with the default policy and
# 17-19 s with PASSIVE, and one policy step 187 ms vs 3.9 ms. It only takes effect if set
# before torch is first imported, hence here; a user's value wins. On a machine a run has
# to itself, OMP_WAIT_POLICY=ACTIVE is faster for small models (BENCHMARKS.md: ~1.0 s vs
# 1.4-2.3 s per update of the small model at 2 threads; no change at size S).
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

# Reuse freed memory instead of page-faulting fresh mmaps for every large tensor (sd/malloc.py;
# SD_MALLOC_TUNE=0 turns it off).
from sd import malloc as _malloc  # noqa: E402

_malloc.tune()

__version__ = "0.1.0"
