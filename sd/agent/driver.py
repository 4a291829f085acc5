"""Environment interaction: env construction for a run, an episode-stepping wrapper that
applies the optional `obs_hook` and tracks episode statistics, and evaluation.

Every episode starts with `reset(seed=...)` from a seed derived from (run seed, purpose,
episode index), so an episode's content does not depend on what ran before it: this is
what makes resuming from a checkpoint (taken at episode ends) exact.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Callable

import numpy as np

from sd.agent.agent import ACT_KEYS
from sd.masks.metrics import frame_iou
from sd.methods import MethodSpec

if TYPE_CHECKING:
    import torch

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
        render_quality=run.render_quality, relevance=spec.relevance, videos=run.videos,
        # masks come free with the segmentation compositor of distracted envs; a clean env
        # renders them only when the method needs them
        with_mask=spec.distracted or spec.mask_source != "none")


class Driver:
    """Steps one env; obs pass through obs_hook; episodes may be cut at `limit` steps."""

    def __init__(self, env, obs_hook: ObsHook | None = None, limit: int = 0,
                 episode_hook_state: bool = False):
        """episode_hook_state (evaluation drivers): a stateful hook (a random mask
        corruption) runs each episode from its own state, `obs_hook.episode_state(seed)`,
        swapped in around every call, so the episode's masks depend on its seed alone and the
        hook's own (training) stream is left as it was."""
        self.env, self.obs_hook, self.limit = env, obs_hook, int(limit)
        self.episode_hook_state = episode_hook_state and hasattr(obs_hook, "episode_state")
        self._hook_state: dict | None = None
        self.episode_return = 0.0
        self.episode_length = 0
        self.ious: list[float] = []
        # Meta-World's success: the episode succeeded if the env reported success at any of
        # its steps (Meta-World's own convention); None for an env without the signal
        self.episode_success: bool | None = None

    def _hook(self, obs: dict) -> dict:
        obs = dict(obs)
        if self.obs_hook is not None and self._hook_state:
            shared = self.obs_hook.state_dict()
            self.obs_hook.load_state_dict(self._hook_state)
            try:
                obs = self.obs_hook(obs)
                self._hook_state = self.obs_hook.state_dict()
            finally:
                self.obs_hook.load_state_dict(shared)
        elif self.obs_hook is not None:
            obs = self.obs_hook(obs)
        return self._record(obs)

    def _record(self, obs: dict) -> dict:
        if "mask" in obs and "mask_fm" in obs:
            self.ious.append(float(frame_iou(np.asarray(obs["mask_fm"]), np.asarray(obs["mask"]))))
        return obs

    @property
    def batchable(self) -> bool:
        """Whether this driver's observations may go through its hook's batch form: the hook
        has one, and neither it nor this driver's episode carries a random state (a corrupted
        GT draws per episode, so its frames stay one by one, each from its own state)."""
        hook = self.obs_hook
        return (hook is not None and hasattr(hook, "batch") and not self._hook_state
                and not (hook.state_dict() if hasattr(hook, "state_dict") else {}))

    def reset(self, seed: int) -> dict:
        if self.episode_hook_state:
            self._hook_state = self.obs_hook.episode_state(seed)
        obs, info = self.env.reset(seed=seed)
        self.episode_return, self.episode_length, self.ious = 0.0, 0, []
        self.episode_success = None if (info or {}).get("success") is None else bool(info["success"])
        return self._hook(obs)

    def step(self, action):
        """-> obs, reward, is_last, is_terminal"""
        obs, reward, last, terminal = self.step_env(action)
        return self._hook(obs), reward, last, terminal

    def step_env(self, action):
        """`step` without the obs hook (-> raw obs, reward, is_last, is_terminal): for
        `step_all`, which hooks several drivers' observations in one call."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        if (info or {}).get("success") is not None:
            self.episode_success = bool(self.episode_success) or bool(info["success"])
        self.episode_return += float(reward)
        self.episode_length += 1
        if self.limit and self.episode_length >= self.limit:
            truncated = True
        return obs, float(reward), bool(terminated or truncated), bool(terminated)

    @property
    def iou(self) -> float | None:
        return float(np.mean(self.ious)) if self.ious else None


def step_all(drivers: list[Driver], actions) -> list[tuple]:
    """Step each driver with its action -> [(obs, reward, is_last, is_terminal)], as
    `drivers[i].step(actions[i])` would, but with the observations of drivers that share a
    batchable hook (a mask model without state) passed through it in one batched call."""
    stepped = [d.step_env(a) for d, a in zip(drivers, actions)]
    obs = [None] * len(drivers)
    groups: dict[int, list[int]] = {}                   # id(hook) -> driver indices
    for i, d in enumerate(drivers):
        if d.batchable:
            groups.setdefault(id(d.obs_hook), []).append(i)
        else:
            obs[i] = d._hook(stepped[i][0])
    for rows in groups.values():
        hooked = drivers[rows[0]].obs_hook.batch([stepped[i][0] for i in rows])
        for i, o in zip(rows, hooked):
            obs[i] = drivers[i]._record(o)
    return [(o, *rest[1:]) for o, rest in zip(obs, stepped)]


def episode_generator(seed: int, device="cpu") -> "torch.Generator":
    """The acting noise of one evaluation episode: its own stream, from its own seed."""
    import torch

    return torch.Generator(device).manual_seed(episode_seed(seed, "eval", 1_000_001))


def evaluate(agent, drivers, episodes: int, seeds: list[int], mode: str, generator=None,
             progress: Callable[[list[float]], None] | None = None) -> dict:
    """Run `episodes` full episodes with the agent's policy; no learning, no replay.

    `drivers` (one Driver or a list) step in lockstep: each step makes one batched policy
    call for every driver whose episode is running, and a driver that finishes takes the
    next episode. Episode e is reset from seeds[e] and draws its acting noise from its own
    generator (`episode_generator`, offset by one number drawn from `generator` if given),
    so its return does not depend on how many drivers share the work or in which order
    episodes finish: one driver and ten give the same per-episode results.
    `progress(returns_so_far)` is called after every finished episode."""
    drivers = list(drivers) if isinstance(drivers, (list, tuple)) else [drivers]
    offset = 0
    if generator is not None:
        import torch
        offset = int(torch.randint(0, 2**31 - 1, (1,), generator=generator))
    returns, lengths, ious = [None] * episodes, [None] * episodes, [None] * episodes
    successes = [None] * episodes
    running: dict[int, dict] = {}                  # driver index -> episode bookkeeping
    pending = iter(range(episodes))
    finished: list[float] = []

    def start(slot: int) -> None:
        e = next(pending, None)
        if e is None:
            return
        obs = drivers[slot].reset(seeds[e])
        running[slot] = {"episode": e, "obs": obs, "first": True,
                         "gen": episode_generator(seeds[e] + offset, agent.device)}

    for slot in range(min(len(drivers), episodes)):
        start(slot)
    state = None
    while running:
        slots = sorted(running)
        rows = [running[s] for s in slots]
        obs = {k: np.stack([r["obs"][k] for r in rows]) for k in rows[0]["obs"] if k in ACT_KEYS}
        state = _rows_state(agent, state, slots)
        actions, new_state = agent.act_batch(obs, state["tensors"], np.array([r["first"] for r in rows]),
                                             mode, [r["gen"] for r in rows])
        state = {"slots": slots, "tensors": new_state}
        stepped = step_all([drivers[s] for s in slots], actions)
        for i, slot in enumerate(slots):
            row = running[slot]
            row["obs"], _, done, _ = stepped[i]
            row["first"] = False
            if done:
                e = row["episode"]
                returns[e] = drivers[slot].episode_return
                lengths[e] = drivers[slot].episode_length
                ious[e] = drivers[slot].iou
                successes[e] = drivers[slot].episode_success
                finished.append(returns[e])
                del running[slot]
                if progress is not None:
                    progress(list(finished))
                start(slot)
    have_iou = all(v is not None for v in ious)
    result = {
        "return_mean": float(np.mean(returns)), "returns": returns,
        "length_mean": float(np.mean(lengths)),
        "iou_mean": float(np.mean(ious)) if have_iou else None,
        "ious": ious if have_iou else None,
    }
    if all(v is not None for v in successes):     # Meta-World: success at any step
        result.update(success_rate=float(np.mean(successes)), successes=successes)
    return result


def _rows_state(agent, state, slots: list[int]) -> dict:
    """The recurrent state rows of `slots` (in order): rows of drivers that went on keep
    theirs; a driver that started a new episode gets a fresh row (its is_first resets it)."""
    import torch

    fresh = agent.initial_state()
    if state is None:
        return {"slots": slots, "tensors": tuple(t.expand(len(slots), -1).clone() for t in fresh)}
    where = {s: i for i, s in enumerate(state["slots"])}
    tensors = []
    for old, init in zip(state["tensors"], fresh):
        tensors.append(torch.cat([old[where[s]][None] if s in where else init for s in slots]))
    return {"slots": slots, "tensors": tuple(tensors)}
