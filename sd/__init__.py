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

__version__ = "0.1.0"
