"""Distracted DMC / Meta-World environments with ground-truth task-relevance masks.

    import sd.envs
    sd.envs.TASKS                       # sorted valid task names
    env = sd.envs.make("dmc/cartpole-swingup", distracted=True, split="train", seed=0)
    obs, info = env.reset(seed=None)    # obs: image (H,W,3) uint8, mask (H,W) bool, parts
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

Task data (relevant geoms per task, background geoms, camera) lives in configs/tasks.yaml.
"""
from __future__ import annotations

import os

# Headless rendering by default (MuJoCo reads MUJOCO_GL when it is first imported, which
# the modules of this package do); a user's choice wins.
os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ["MUJOCO_GL"] == "egl":
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from sd.envs.tasks import task_names  # noqa: E402

TASKS: list[str] = task_names()


def make(task: str, *, distracted: bool = True, split: str = "train", seed: int = 0,
         image_size: int = 64, action_repeat: int = 2, render_quality: str = "default",
         relevance: str = "default", videos: str | os.PathLike | None = None,
         compositor: str = "segmentation", with_mask: bool = True):
    """Build one environment.

    task            a name of TASKS, e.g. "dmc/cheetah-run", "metaworld/drawer-open-sparse"
    distracted      replace the background by videos (False: the clean env of Dreamer*)
    split           "train" | "test": which disjoint set of videos the background draws from
    seed            seeds the simulator (task initial states, Meta-World goal set) and the
                    per-episode video choice; reset(seed=s) reseeds both
    image_size      square observation side in pixels
    action_repeat   simulator steps per agent step (reward summed over them)
    render_quality  "default" (stock look) | "fast" (shadows and reflections off)
    relevance       relevant-set variant of configs/tasks.yaml ("default", "with-ground", ...)
    videos          None: the offline builtin clips; or a folder of video files
    compositor      "segmentation" (exact) | "colorkey" (DBC-style blue key)
    with_mask       include obs["mask"]/obs["parts"]; False skips the segmentation render
                    when nothing else needs it (a clean env, or the colorkey compositor)
    """
    from sd.envs.env import SDEnv

    return SDEnv(task, distracted=distracted, split=split, seed=seed, image_size=image_size,
                 action_repeat=action_repeat, render_quality=render_quality,
                 relevance_variant=relevance, videos_source=videos, compositor=compositor,
                 with_mask=with_mask)


__all__ = ["TASKS", "make"]
