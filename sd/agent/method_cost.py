"""`sd bench method-cost`: what a method costs a training run, split into its parts.

For each method (e.g. sd-gt against sd-approx@segformer-5) the real pieces of a run are
built once in one process -- the agent at the run's size, the distracted train env with
the method's obs hook (the mask model predicting every frame), the lockstep evaluation
envs -- and then timed in alternating rounds (this VM's speed drifts by tens of percent
over minutes, so a method's parts are never all timed in a different stretch than
another's):

    update       agent.update on a replay-shaped random batch      s per update
    collection   the training loop's acting: act, step, obs hook   s per env step
    evaluation   `evaluate` over the run's lockstep eval envs      s per env step

and a run of the given budget is projected from them (its updates x s/update + its train
and evaluation env steps x s/env step), so the mask model's share of a run's wall time can
be read off against the method without one.
"""
from __future__ import annotations

import math
import statistics
import time


def run_budget(cfg, episode_env_steps: int) -> dict:
    """Updates, train env steps and evaluation env steps of a run of `cfg` (as sd.agent.run
    schedules them: evaluations at step 0 and every eval_every, prefill without updates) on
    a task whose episodes are `episode_env_steps` long (cfg.episode_limit cuts them)."""
    from sd.agent.run import UpdateSchedule

    a = cfg.agent
    schedule = UpdateSchedule(cfg.train_ratio, a.batch_size * a.batch_length,
                              math.ceil(cfg.prefill / cfg.action_repeat))     # as Run.schedule
    updates = schedule.due(cfg.steps // cfg.action_repeat, 0)
    evals = cfg.steps // cfg.eval_every + 1
    if cfg.episode_limit:
        episode_env_steps = min(episode_env_steps, cfg.episode_limit * cfg.action_repeat)
    return {"updates": updates, "train_env_steps": cfg.steps, "evaluations": evals,
            "eval_env_steps": evals * cfg.eval_episodes * episode_env_steps}


class _MethodPieces:
    """One method's agent, train driver and eval drivers, as a run builds them."""

    def __init__(self, method: str, base_cfg, eval_envs: int):
        import dataclasses

        from sd.agent.agent import Agent
        from sd.agent.bench import random_batch
        from sd.agent.driver import Driver, make_env
        from sd.agent.run import DEFAULT_EVAL_ENVS, default_obs_hook_factory
        from sd.methods import load_method

        cfg = dataclasses.replace(base_cfg, method=method)
        self.method, self.cfg = method, cfg
        self.spec = load_method(method)
        self.hook = default_obs_hook_factory(cfg, self.spec)
        self.train = Driver(make_env(cfg, self.spec, "train", cfg.seed), self.hook, cfg.episode_limit)
        n = eval_envs or cfg.eval_envs or DEFAULT_EVAL_ENVS
        self.evals = [Driver(make_env(cfg, self.spec, "test", cfg.seed + 10_000), self.hook,
                             cfg.episode_limit, episode_hook_state=True) for _ in range(n)]
        action_dim = int(self.train.env.action_space.shape[0])
        self.agent = Agent(cfg.agent, self.spec, action_dim, cfg.device, cfg.seed)
        self.batch = random_batch(cfg.agent.batch_size, cfg.agent.batch_length, action_dim,
                                  masks=self.spec.mask_source != "none")
        self.times = {"update": [], "collection": [], "evaluation": [], "mask_predict": []}
        if hasattr(self.hook, "batch"):
            self.times["evaluation_per_frame"] = []
        self.agent.update(self.batch)                      # warm-up
        self._obs, self._state, self._first = self.train.reset(0), self.agent.initial_state(), True

    def time_update(self, n: int) -> None:
        start = time.perf_counter()
        for _ in range(n):
            self.agent.update(self.batch)
        self.times["update"].append((time.perf_counter() - start) / n)

    def time_collection(self, agent_steps: int) -> None:
        """The training loop's acting (no updates, no replay writes): s per env step."""
        start = time.perf_counter()
        for _ in range(agent_steps):
            action, self._state = self.agent.act(self._obs, self._state, self._first)
            self._obs, _, done, _ = self.train.step(action)
            self._first = False
            if done:
                self._obs, self._state, self._first = self.train.reset(0), self.agent.initial_state(), True
        self.times["collection"].append((time.perf_counter() - start) / (agent_steps * self.cfg.action_repeat))

    def time_evaluation(self, episodes: int, length: int, per_frame: bool = False) -> None:
        """per_frame: with the hook's batch form hidden, so each env's frame goes through the
        mask model alone (what evaluation did before it batched them)."""
        from sd.agent.driver import evaluate

        hook = self.hook
        if per_frame:
            def one_by_one(obs):
                return hook(obs)
            for name in ("state_dict", "load_state_dict", "episode_state"):
                setattr(one_by_one, name, getattr(hook, name))
        for d in self.evals:
            d.limit, d.obs_hook = length, one_by_one if per_frame else hook
        start = time.perf_counter()
        evaluate(self.agent, self.evals, episodes, list(range(episodes)), self.cfg.eval_policy)
        seconds = (time.perf_counter() - start) / (episodes * length * self.cfg.action_repeat)
        self.times["evaluation_per_frame" if per_frame else "evaluation"].append(seconds)
        for d in self.evals:
            d.obs_hook = hook

    def time_mask_predict(self, frames: int) -> None:
        """The obs hook alone on the train env's last observation: s per frame (0 without one)."""
        if self.hook is None:
            self.times["mask_predict"].append(0.0)
            return
        obs = {k: v for k, v in self._obs.items() if k != "mask_fm"}
        start = time.perf_counter()
        for _ in range(frames):
            self.hook(obs)
        self.times["mask_predict"].append((time.perf_counter() - start) / frames)

    def close(self) -> None:
        for d in [self.train, *self.evals]:
            d.env.close()


def method_cost(methods: list[str], cfg, rounds: int = 2, updates: int = 3, agent_steps: int = 250,
                eval_episodes: int = 5, eval_length: int = 100, mask_frames: int = 50,
                progress=print) -> list[dict]:
    """Time each method's parts in `rounds` alternating rounds; one row per method with the
    median of each part and the projected hours of a run of `cfg`'s budget."""
    import torch

    from sd.agent.config import default_threads

    torch.set_num_threads(cfg.threads or default_threads())
    pieces = [_MethodPieces(m, cfg, cfg.eval_envs) for m in methods]
    try:
        for r in range(rounds):
            for p in pieces:
                p.time_update(updates)
                p.time_collection(agent_steps)
                p.time_evaluation(eval_episodes, eval_length)
                if "evaluation_per_frame" in p.times:
                    p.time_evaluation(eval_episodes, eval_length, per_frame=True)
                p.time_mask_predict(mask_frames)
                progress(f"round {r + 1}/{rounds} {p.method}: " + ", ".join(
                    f"{k} {1000 * v[-1]:.1f} ms" for k, v in p.times.items()))
    finally:
        for p in pieces:
            p.close()
    budget = run_budget(cfg, pieces[0].train.env.episode_env_steps)
    rows = []
    for p in pieces:
        med = {k: statistics.median(v) for k, v in p.times.items()}
        parts = {"update_h": budget["updates"] * med["update"] / 3600,
                 "collection_h": budget["train_env_steps"] * med["collection"] / 3600,
                 "evaluation_h": budget["eval_env_steps"] * med["evaluation"] / 3600}
        rows.append({"method": p.method, "threads": torch.get_num_threads(),
                     "eval_envs": len(p.evals), "s_per_update": med["update"],
                     "ms_per_collected_env_step": 1000 * med["collection"],
                     "ms_per_evaluated_env_step": 1000 * med["evaluation"],
                     "ms_per_mask_frame": 1000 * med["mask_predict"],
                     "ms_per_evaluated_env_step_per_frame_masks":
                         1000 * med["evaluation_per_frame"] if "evaluation_per_frame" in med else None,
                     "evaluation_per_frame_masks_h": budget["eval_env_steps"] * med["evaluation_per_frame"] / 3600
                         if "evaluation_per_frame" in med else None,
                     "rounds": {k: v for k, v in p.times.items()},
                     **budget, **parts, "projected_run_h": sum(parts.values())})
    return rows
