"""Environment interaction: env construction for a run, an episode-stepping wrapper that
applies the optional `obs_hook` and tracks episode statistics, and evaluation.

Every episode starts with `reset(seed=...)` from a seed derived from (run seed, purpose,
episode index), so an episode's content does not depend on what ran before it: this is
what makes resuming from a checkpoint (taken at episode ends) exact.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from sd.method import MethodSpec, frame_iou

ObsHook = Callable[[dict], dict]


def episode_seed(seed: int, purpose: str, *index: int) -> int:
    """A 31-bit seed from (run seed, purpose, indices); stable across runs and platforms."""
    tag = {"train": 1, "eval": 2}[purpose]
    ss = np.random.SeedSequence([int(seed), tag, *map(int, index)])
    return int(ss.generate_state(1)[0] & 0x7FFFFFFF)


def make_env(run, spec: MethodSpec, split: str, seed: int):
    import sd.envs

    return sd.envs.make(
        run.task, distracted=spec.distracted, split=split, seed=seed,
        image_size=run.agent.image_size, action_repeat=run.action_repeat,
        render_quality=run.render_quality, relevance=spec.relevance,
        # masks come free with the segmentation compositor of distracted envs; a clean env
        # renders them only when the method needs them
        with_mask=spec.distracted or spec.mask_source != "none")


class Driver:
    """Steps one env; obs pass through obs_hook; episodes may be cut at `limit` steps."""

    def __init__(self, env, obs_hook: ObsHook | None = None, limit: int = 0):
        self.env, self.obs_hook, self.limit = env, obs_hook, int(limit)
        self.episode_return = 0.0
        self.episode_length = 0
        self.ious: list[float] = []

    def _hook(self, obs: dict) -> dict:
        obs = dict(obs)
        if self.obs_hook is not None:
            obs = self.obs_hook(obs)
        if "mask" in obs and "mask_fm" in obs:
            self.ious.append(float(frame_iou(np.asarray(obs["mask_fm"]), np.asarray(obs["mask"]))))
        return obs

    def reset(self, seed: int) -> dict:
        obs, _ = self.env.reset(seed=seed)
        self.episode_return, self.episode_length, self.ious = 0.0, 0, []
        return self._hook(obs)

    def step(self, action):
        """-> obs, reward, is_last, is_terminal"""
        obs, reward, terminated, truncated, _ = self.env.step(action)
        self.episode_return += float(reward)
        self.episode_length += 1
        if self.limit and self.episode_length >= self.limit:
            truncated = True
        return self._hook(obs), float(reward), bool(terminated or truncated), bool(terminated)

    @property
    def iou(self) -> float | None:
        return float(np.mean(self.ious)) if self.ious else None


def evaluate(agent, driver: Driver, episodes: int, seeds: list[int], mode: str, generator) -> dict:
    """Run `episodes` full episodes with the agent's policy; no learning, no replay."""
    returns, lengths, ious = [], [], []
    for e in range(episodes):
        obs = driver.reset(seeds[e])
        state, first, done = agent.initial_state(), True, False
        while not done:
            action, state = agent.act(obs, state, first, mode, generator)
            first = False
            obs, _, done, _ = driver.step(action)
        returns.append(driver.episode_return)
        lengths.append(driver.episode_length)
        ious.append(driver.iou)
    have_iou = all(v is not None for v in ious)
    return {
        "return_mean": float(np.mean(returns)), "returns": returns,
        "length_mean": float(np.mean(lengths)),
        "iou_mean": float(np.mean(ious)) if have_iou else None,
        "ious": ious if have_iou else None,
    }
