"""`SDEnv`: a DMC or Meta-World task as a gymnasium env with image observations, an optional
video background, and the ground-truth task-relevance mask of every frame.

Per agent step: `action_repeat` simulator steps (reward summed; Meta-World sparse: see
tasks.yaml), then one scene update and one RGB render, plus one segmentation render when the
mask or the segmentation compositor needs it (shared by both).

Observation (dict; see `observation_space`):
    image   (H, W, 3) uint8   the distracted (or clean) frame
    mask    (H, W) bool       GT task-relevance mask of that very frame   [with_mask]
    parts   (H, W) uint8      0 = not relevant, k >= 1 = relevant part k  [with_mask]
                              (names: `env.part_names`); mask == parts > 0
info:
    render_quality            "default" | "fast"
    video, video_frame        background clip id and its frame index (None / absent if clean)
    env_steps                 simulator steps since reset
    success                   Meta-World only: True if the env reported success on ANY env
                              step of this agent step's action repeat
    dense_reward              Meta-World sparse tasks only: the summed dense reward
Seeding: `make(seed=s)` seeds the simulator (DMC task RNG; Meta-World's MT1 goal set and
its RNG) and the env's own RNG that picks the per-episode video and start frame;
`reset(seed=s)` reseeds both, so an episode is reproducible from its seed.
"""
from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from sd.envs import distraction, relevance, render, sims, video_sources, videos
from sd.envs.tasks import get_task
from sd.errors import UserError, unknown


class SDEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"]}
    render_mode = "rgb_array"

    def __init__(self, task: str, *, distracted: bool = True, split: str = "train",
                 seed: int = 0, image_size: int = 64, action_repeat: int = 2,
                 render_quality: str = "default", relevance_variant: str = "default",
                 videos_source: str | None = None, compositor: str = "segmentation",
                 with_mask: bool = True):
        spec = get_task(task)
        if split not in videos.SPLITS:
            raise unknown("split", split, videos.SPLITS)
        if render_quality not in render.QUALITIES:
            raise unknown("render quality", render_quality, render.QUALITIES)
        if compositor not in distraction.COMPOSITORS:
            raise unknown("compositor", compositor, distraction.COMPOSITORS)
        if not isinstance(image_size, (int, np.integer)) or image_size < 8:
            raise UserError(f"image_size must be an integer >= 8, got {image_size!r}")
        if not isinstance(action_repeat, (int, np.integer)) or action_repeat < 1:
            raise UserError(f"action_repeat must be a positive integer, got {action_repeat!r}")
        if not isinstance(seed, (int, np.integer)):
            raise UserError(f"seed must be an integer, got {seed!r}")
        image_size, action_repeat = int(image_size), int(action_repeat)
        parts = spec.relevance_variant(relevance_variant)
        self.task = spec
        self.distracted = bool(distracted)
        self.with_mask = bool(with_mask)
        self.compositor = compositor
        self.action_repeat = action_repeat
        self.image_size = image_size
        self.render_quality = render_quality
        self._needs_segmentation = self.with_mask or (self.distracted
                                                      and compositor == "segmentation")
        self._sim = None
        self._renderer = None
        self._video = None
        self._sim = sims.make_simulator(spec, int(seed), image_size)
        try:
            self._geoms = relevance.resolve(
                self._sim.model, parts, spec.background,
                where=f"task {spec.name}, relevance {relevance_variant!r}")
            self._renderer = render.SceneRenderer(
                self._sim.model, height=image_size, width=image_size, camera=spec.camera,
                quality=render_quality, orientation=spec.orientation)
            if self.distracted:
                library = video_sources.open_library(videos_source, split, image_size)
                self._video = distraction.BackgroundVideo(library)
        except BaseException:
            self.close()
            raise
        self._np_random, _ = gym.utils.seeding.np_random(int(seed))   # video choices
        self._env_steps = 0
        self._done = True
        self._last_clean: np.ndarray | None = None

        size = (image_size, image_size)
        spaces = {"image": gym.spaces.Box(0, 255, size + (3,), np.uint8)}
        if self.with_mask:
            spaces["mask"] = gym.spaces.Box(0, 1, size, bool)
            spaces["parts"] = gym.spaces.Box(0, len(self._geoms.part_names), size, np.uint8)
        self.observation_space = gym.spaces.Dict(spaces)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (self._sim.action_dim,), np.float32)
        self.episode_env_steps = spec.episode_env_steps
        self.spec_info = {
            "task": spec.name, "suite": spec.suite, "env": spec.env,
            "reward": spec.reward, "distracted": self.distracted,
            "split": split if self.distracted else None,
            "render_quality": render_quality, "relevance": relevance_variant,
            "relevant_parts": list(self._geoms.part_names),
            "compositor": compositor if self.distracted else None,
            "videos": self._video.library.description if self._video else None,
            "n_videos": len(self._video.library) if self._video else 0,
            "with_mask": self.with_mask, "image_size": image_size,
            "camera": spec.camera, "orientation": spec.orientation,
            "episode_env_steps": spec.episode_env_steps,
            "episode_agent_steps": -(-spec.episode_env_steps // action_repeat),
            "action_repeat": action_repeat, "seed": int(seed),
            "versions": self._sim.versions,
        }

    # --- gymnasium API -------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._np_random, _ = gym.utils.seeding.np_random(int(seed))
            self._sim.reseed(int(seed))
        self._sim.reset()
        self._env_steps = 0
        self._done = False
        if self._video is not None:
            self._video.new_episode(self._np_random)
        return self._observe(), self._info(success=False if self._is_metaworld else None)

    def step(self, action):
        if self._done:
            raise RuntimeError("step() called before reset() or after the episode ended")
        action = np.asarray(action, np.float64).reshape(-1)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action has shape {action.shape}; expected "
                             f"{self.action_space.shape}")
        action = np.clip(action, -1.0, 1.0)
        reward, terminated, truncated = 0.0, False, False
        success = False
        for _ in range(self.action_repeat):
            result = self._sim.step(action)
            self._env_steps += 1
            reward += result.reward
            success = success or bool(result.success)
            terminated, truncated = result.terminated, result.truncated
            if self._env_steps >= self.episode_env_steps and not terminated:
                truncated = True
            if terminated or truncated:
                break
        dense_reward = reward
        if self.task.reward == "sparse" and self._is_metaworld:
            reward = float(success)
        self._done = terminated or truncated
        info = self._info(success=success if self._is_metaworld else None)
        if self.task.reward == "sparse" and self._is_metaworld:
            info["dense_reward"] = dense_reward
        return self._observe(), reward, terminated, truncated, info

    def render(self) -> np.ndarray:
        """The last observation's clean (undistracted) RGB frame."""
        return self._last_clean

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._sim is not None:
            self._sim.close()
            self._sim = None

    # --- internals -----------------------------------------------------------------------
    @property
    def _is_metaworld(self) -> bool:
        return self.task.suite == "metaworld"

    @property
    def simulator(self):
        """The underlying simulator adapter (model, data, stock_render for Meta-World)."""
        return self._sim

    @property
    def part_names(self) -> tuple[str, ...]:
        return self._geoms.part_names

    def _info(self, success: bool | None) -> dict[str, Any]:
        info: dict[str, Any] = {"render_quality": self.render_quality,
                                "video": self._video.clip_id if self._video else None,
                                "env_steps": self._env_steps}
        if self._video is not None:
            info["video_frame"] = self._video.frame_index(self._env_steps)
        if success is not None:
            info["success"] = success
        return info

    def _observe(self) -> dict[str, np.ndarray]:
        self._renderer.update(self._sim.data)
        rgb = self._renderer.rgb()                                   # (H, W, 3) uint8
        self._last_clean = rgb
        obs = {}
        if self._needs_segmentation:
            seg = self._renderer.segmentation()                      # (H, W) int32 geom ids
        image = rgb
        if self._video is not None:
            frame = self._video.frame(self._env_steps)               # (H, W, 3) uint8
            if self.compositor == "segmentation":
                where = self._geoms.background(seg)
            else:
                where = distraction.colorkey_mask(rgb)
            image = distraction.composite(rgb, where, frame)
        obs["image"] = image
        if self.with_mask:
            parts = self._geoms.parts(seg)                           # (H, W) uint8
            obs["mask"] = parts > 0
            obs["parts"] = parts
        return obs
