"""Putting a video behind the scene.

Compositors (which pixels of the rendered frame take the video frame):
    segmentation  exact: pixels whose segmentation is background (nothing drawn, i.e. the
                  skybox, plus the task's background geoms from tasks.yaml). Relevant geoms
                  are never overwritten. Edge pixels blend object and sky colour (the RGB
                  pass is anti-aliased, the segmentation is not), as with any id-based matte.
    colorkey      DBC-style (Zhang et al. 2020, dmc2gym natural-video wrapper): pixels whose
                  blue channel exceeds both red and green. For comparison with prior work: it
                  misses non-blue background and overwrites blue-ish parts of the scene
                  (e.g. the DMC floor grid), whatever their relevance.
"""
from __future__ import annotations

import numpy as np

from sd.envs.videos import VideoLibrary

COMPOSITORS = ("segmentation", "colorkey")


def colorkey_mask(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 -> (H, W) bool: blue-dominant pixels (DBC's hard-coded DMC key)."""
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    return (b > g) & (b > r)


def composite(rgb: np.ndarray, where: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """(H, W, 3) frame with `frame`'s pixels where `where` (H, W) is True."""
    return np.where(where[..., None], frame, rgb)


class BackgroundVideo:
    """One clip per episode (random clip and start frame); advances one frame per env
    step and loops at the clip's end (as DBC does)."""

    def __init__(self, library: VideoLibrary):
        if len(library) == 0:
            raise ValueError("empty video library")
        self.library = library
        self._frames: np.ndarray | None = None
        self._start = 0
        self.clip_id: str | None = None

    def new_episode(self, rng: np.random.Generator) -> None:
        index = int(rng.integers(len(self.library)))
        self._frames = self.library.frames(index)
        self._start = int(rng.integers(len(self._frames)))
        self.clip_id = self.library.clips[index].id

    def frame(self, env_step: int) -> np.ndarray:
        """(H, W, 3) uint8 video frame shown at this env step of the episode."""
        return self._frames[(self._start + env_step) % len(self._frames)]

    def frame_index(self, env_step: int) -> int:
        return (self._start + env_step) % len(self._frames)
