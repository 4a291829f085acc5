"""TD-MPC2's training run on the suite's loop (sd.agent.train.run_loop and
sd.agent.run.Run: envs, the distracted train split for training and the test split for
evaluation, episode seeding, lockstep evaluation, replay storage, run folder, logs,
checkpoints and resume after kill -9, progress bars, config checks). What is TD-MPC2's own is what a Run
subclass says: how the agent is built, how it acts (MPPI or the policy prior, timed), how
batches are drawn (sub-trajectories of stacked frames) and the update schedule.

The schedule is TD-MPC2's (official trainer/online_trainer.py): uniform random actions for
the seed steps (the run's `prefill` env steps), then at the first agent step after them as
many updates as seed agent steps were taken, then `utd` updates per agent step.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

from sd.agent.config import RunConfig
from sd.agent.run import Run
from sd.agent.train import finished_run, run_loop
from sd.methods import MethodSpec

import tdmpc2 as T


def updates_due(decisions: int, seed_decisions: int, utd: float) -> int:
    """Updates owed in total after `decisions` agent steps: none while seeding; once the
    seed steps are in, utd per agent step counted from the start, so the seed steps'
    updates come at once before the first planned action (the original's "pretraining on
    seed data", online_trainer.py:115-121)."""
    return int(math.floor(utd * decisions)) if decisions >= max(seed_decisions, 1) else 0


def train(cfg: RunConfig, hyper: T.Hyper, spec: MethodSpec) -> dict:
    """Train one TD-MPC2 run into cfg.out; resume it from its checkpoint; no-op if done."""
    summary = finished_run(Path(cfg.out), cfg)
    return summary if summary is not None else run_loop(TDMPC2Run(cfg, hyper, spec))


class TDMPC2Run(Run):
    """A Run whose agent is TD-MPC2's (tdmpc2.TDMPC2Agent): no mask hook, evaluation in the
    agent's "eval" mode (`baseline.eval_act`, no exploration noise), no qualitative images
    (no decoder)."""

    eval_mode = "eval"

    def __init__(self, cfg: RunConfig, hyper: T.Hyper, spec: MethodSpec):
        self.hyper = hyper
        super().__init__(cfg, None, spec)

    def build_agent(self, agent_factory=None):
        cfg, h = self.cfg, self.hyper
        self.seed_decisions = math.ceil(cfg.prefill / cfg.action_repeat)
        self.discount = T.discount_for(h, int(self.driver.env.spec_info["episode_agent_steps"]))
        return T.TDMPC2Agent(h, self.action_dim, self.discount, cfg.device, cfg.seed, cfg.agent.image_size)

    def derived(self) -> dict:
        cfg, h = self.cfg, self.hyper
        return {"discount": self.discount, "action_dim": self.action_dim, "latent_dim": h.latent_dim,
                "parameters": T.parameter_count(self.agent),
                "planning_iterations": self.agent.plan_settings.iterations,
                "seed_agent_steps": self.seed_decisions,
                "updates_per_env_step": h.utd / cfg.action_repeat, "torch_threads": self.threads,
                "unused_run_fields": "agent.* (the DreamerV3 core's; TD-MPC2's are under baseline:) "
                                     "but agent.image_size, train_ratio, eval_policy"}

    def act(self, episode):
        t0 = time.perf_counter()
        state, is_first = episode.state, not episode.acted
        if is_first and not episode.first and self.hyper.frame_stack > 1:
            # the seed steps ended inside this episode: its frames so far are in the replay
            last = self.replay.latest(self.hyper.frame_stack - 1)
            frames = T.history_frames(last["image"][0], last["is_first"][0], self.hyper.frame_stack)
            state, is_first = self.agent.state_with_history(frames), False
        out = self.agent.act(episode.obs, state, is_first, "train")
        self.averager.add({"time/act_ms": 1000 * (time.perf_counter() - t0)})
        return out

    def updates_due(self) -> int:
        h = self.hyper
        if len(self.replay) < h.frame_stack + h.horizon:
            return 0
        return max(0, updates_due(self.counters.decisions, self.seed_decisions, h.utd) - self.counters.updates)

    def update(self) -> dict:
        h = self.hyper
        return self.agent.update(T.sample_batch(self.replay, h.batch_size, h.horizon, h.frame_stack))

    def after_evaluation(self) -> None:
        pass                                  # no decoder: no reconstruction images
