"""Off-screen rendering of one MuJoCo camera: an RGB frame and, from the same scene update,
a segmentation frame saying which geom each pixel shows.

One `SceneRenderer` owns its GL context, so the RGB and the segmentation pass share one
`mjv_updateScene` (the segmentation is of that very frame). The classic `mujoco.Renderer`
does the same two passes but needs a scene update and a Python remap per call; this class
keeps the per-frame work to the two GPU/llvmpipe passes plus a few vectorised numpy
gathers.

Render quality:
    default   the stock look (what `physics.render` / Meta-World's `env.render()` give):
              shadows and reflections as the model specifies
    fast      shadows and reflections off, 3-5x faster on CPU (llvmpipe), for quick studies
"""
from __future__ import annotations

import atexit
import os
import weakref

import mujoco
import numpy as np

from sd.errors import UserError, unknown

QUALITIES = ("default", "fast")
NOTHING = -1      # segmentation value where no object is drawn (the skybox)
NOT_A_GEOM = -2   # segmentation value of a drawn object that is not a geom (site, tendon)

_FLAG = mujoco.mjtRndFlag


_LIVE: "weakref.WeakSet[SceneRenderer]" = weakref.WeakSet()
_ATEXIT_REGISTERED = False


def _close_all() -> None:
    # Runs before the EGL display is terminated (atexit is LIFO and this is registered after
    # the first context exists), so contexts are freed while EGL still works.
    for renderer in list(_LIVE):
        renderer.close()


def _gl_context_class():
    """The GL context class for MUJOCO_GL as it is now. `mujoco.gl_context` fixes its backend
    when `mujoco` is first imported, which may precede `import sd.envs` (which defaults MUJOCO_GL
    to egl), so the backend is chosen here from the variable's current value."""
    backend = os.environ.get("MUJOCO_GL", "").lower().strip()
    if backend == "egl":
        from mujoco.egl import GLContext
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext
    elif backend == "glfw":
        from mujoco.glfw import GLContext
    else:
        from mujoco.gl_context import GLContext
    return GLContext


def camera_id(model: mujoco.MjModel, camera: int | str) -> int:
    if isinstance(camera, str):
        cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if cid < 0:
            names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i)
                     for i in range(model.ncam)]
            raise unknown("camera", camera, [n for n in names if n])
        return cid
    if not 0 <= camera < model.ncam:
        raise UserError(f"camera id {camera} out of range; valid: 0..{model.ncam - 1}")
    return int(camera)


class SceneRenderer:
    def __init__(self, model: mujoco.MjModel, *, height: int, width: int,
                 camera: int | str, quality: str = "default", orientation: str = "none"):
        if quality not in QUALITIES:
            raise unknown("render quality", quality, QUALITIES)
        if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
            raise UserError(f"image size {height}x{width} exceeds the model's off-screen "
                            f"buffer {model.vis.global_.offheight}x"
                            f"{model.vis.global_.offwidth}")
        self.model = model
        self.height, self.width = height, width
        self.quality = quality
        self._gl = None
        self._ctx = None
        self._gl = _gl_context_class()(width, height)
        self._gl.make_current()
        global _ATEXIT_REGISTERED
        if not _ATEXIT_REGISTERED:
            atexit.register(_close_all)
            _ATEXIT_REGISTERED = True
        _LIVE.add(self)
        self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._ctx)
        self._scene = mujoco.MjvScene(model, maxgeom=10000)
        self._option = mujoco.MjvOption()
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = camera_id(model, camera)
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._rgb_flags = self._scene.flags.copy()
        if quality == "fast":
            self._rgb_flags[_FLAG.mjRND_SHADOW] = 0
            self._rgb_flags[_FLAG.mjRND_REFLECTION] = 0
        self._seg_flags = self._scene.flags.copy()
        self._seg_flags[_FLAG.mjRND_SEGMENT] = 1
        self._seg_flags[_FLAG.mjRND_IDCOLOR] = 1
        self._seg_flags[_FLAG.mjRND_SHADOW] = 0
        self._seg_flags[_FLAG.mjRND_REFLECTION] = 0   # a reflected geom is not that pixel's geom
        self._buffer = np.empty((height, width, 3), np.uint8)   # GL rows: bottom-up
        # GL reads rows bottom-up; index so the result is the camera image, then oriented.
        rows, cols = {"none": (slice(None, None, -1), slice(None)),
                      "flipud": (slice(None), slice(None)),
                      "rot180": (slice(None), slice(None, None, -1))}[orientation]
        self._orient = (rows, cols)

    def update(self, data: mujoco.MjData) -> None:
        """Build the scene from the current state; the next rgb()/segmentation() show it."""
        mujoco.mjv_updateScene(self.model, data, self._option, None, self._camera,
                               mujoco.mjtCatBit.mjCAT_ALL.value, self._scene)

    def _draw(self, flags) -> np.ndarray:
        if self._ctx is None:
            raise RuntimeError("SceneRenderer used after close()")
        self._gl.make_current()
        np.copyto(self._scene.flags, flags)
        mujoco.mjr_render(self._rect, self._scene, self._ctx)
        mujoco.mjr_readPixels(self._buffer, None, self._rect, self._ctx)
        return self._buffer[self._orient]

    def rgb(self) -> np.ndarray:
        """(H, W, 3) uint8 colour frame of the last update()."""
        return self._draw(self._rgb_flags).copy()        # a new array: the buffer is reused

    def segmentation(self) -> np.ndarray:
        """(H, W) int32 geom id per pixel of the last update(); NOTHING (-1) where nothing
        is drawn, NOT_A_GEOM (-2) for drawn non-geom objects (sites, tendons, ...)."""
        pixels = self._draw(self._seg_flags).astype(np.int32)          # (H, W, 3)
        # MuJoCo's id colour encodes (scene geom index + 1) in 24 bits; 0 = nothing drawn.
        segid = pixels[..., 0] | (pixels[..., 1] << 8) | (pixels[..., 2] << 16)
        ngeom = self._scene.ngeom
        lut = np.full(ngeom + 1, NOT_A_GEOM, np.int32)                 # segid -> geom id
        lut[0] = NOTHING
        geom_type = mujoco.mjtObj.mjOBJ_GEOM
        for g in self._scene.geoms[:ngeom]:
            if g.segid >= 0 and g.objtype == geom_type:
                lut[g.segid + 1] = g.objid
        return lut[np.minimum(segid, ngeom)]

    def close(self) -> None:
        ctx, gl = self._ctx, self._gl
        self._ctx = self._gl = None
        try:
            if ctx is not None:
                gl.make_current()
                ctx.free()
            if gl is not None:
                gl.free()
        except Exception:   # EGL already torn down (interpreter exit): nothing left to free
            pass

    def __del__(self):
        self.close()
