"""A training run between loop steps (sd.agent.train.run_loop drives it): the models,
replay, envs, logs, counters and clocks, built fresh or restored from the run's checkpoint,
and what the loop does at its checkpoints in time (evaluate, log, save, start an episode).

What it writes is the run folder's contract (sd.agent.rundir: the names, and the checks
that let a folder be resumed, extended or reused); `done` (the JSON summary) comes last.

Exact resume: checkpoints are taken only at episode ends (after any evaluation due
there) and hold models, optimisers, replay counters + partial chunk, all RNG states, the
metric averager, counters and the byte length of each log file. A rerun truncates the
logs to those lengths and continues; since every episode is reset from a seed derived
from its index, the resumed run produces the same rows as an uninterrupted one.
"""
from __future__ import annotations

import functools
import json
import math
import os
import shutil
import signal
import sys
import time
from dataclasses import dataclass, asdict
from pathlib import Path

import numpy as np
import torch

from sd.agent.agent import Agent, to_torch
from sd.agent.checkpoint import CKPT_VERSION, global_rng_state, load_checkpoint, set_global_rng_state
from sd.agent import rundir
from sd.agent.config import RunConfig, default_threads, to_dict
from sd.agent.driver import Driver, episode_seed, evaluate, make_env
from sd.agent.progress import EvalProgress, training_bar
from sd.agent.replay import Replay
from sd.agent.runlog import Averager, RunLog, provenance
from sd.atomic import atomic_write
from sd.errors import UserError, unknown
from sd.methods import MethodSpec, load_method
from sd.runtime import slow_bf16_warning
from sd.viz import grid, save_png

# Test hook: a run whose environment sets this kills itself (SIGKILL, as `kill -9` would)
# when the checkpoint due at or after this env step would be written, so a kill/resume test
# stops the run at a known point instead of racing it.
KILL_AT_STEP_ENV = "SD_TEST_KILL_AT_STEP"
# Test hook: a run whose environment sets this sends itself SIGTERM (what SLURM or `kill`
# send) once it reaches this env step, mid-episode, to test the stop at the episode's end.
TERM_AT_STEP_ENV = "SD_TEST_TERM_AT_STEP"
# test envs evaluated in lockstep when RunConfig.eval_envs is 0 (BENCHMARKS.md)
DEFAULT_EVAL_ENVS = 5


@dataclass
class Counters:
    step: int = 0            # env steps (frames)
    decisions: int = 0       # agent steps
    updates: int = 0
    episodes: int = 0        # train episodes started
    evals: int = 0
    next_eval: int = 0
    next_log: int = 0
    next_ckpt: int = 0
    last_eval_step: int = -1
    last_log_step: int = -1
    wall: float = 0.0        # seconds of training before this process started


def default_obs_hook_factory(cfg: RunConfig, spec: MethodSpec):
    """Methods with mask_source=model get `mask_fm` from sd.masks at collection time."""
    if not spec.needs_mask_fm:
        return None
    from sd.masks import load_mask_source, make_obs_hook

    return make_obs_hook(load_mask_source(spec.mask_model, model_dir=cfg.mask_model, seed=cfg.seed))


def replay_keys(spec: MethodSpec, obs: dict) -> list[str]:
    """Observation keys the method's updates read (others are not stored)."""
    keys = ["image"]
    if spec.mask_source != "none" and "mask" in obs:
        keys.append("mask")
    if spec.needs_mask_fm:
        keys.append("mask_fm")
    return keys


def _transition(obs, keys, action, reward, first, last, terminal) -> dict:
    step = {k: obs[k] for k in keys}
    step.update(action=action, reward=np.float32(reward), is_first=first, is_last=last,
                is_terminal=terminal)
    return step


@torch.no_grad()
def dump_qualitative(agent: Agent, replay: Replay, path: Path, step: int, frames: int = 8) -> None:
    """PNG rows (observation, GT mask, mask_FM, mask-head output, RGB target, RGB
    prediction) for the latest replayed frames: the paper's qualitative figure, per eval."""
    batch = to_torch(replay.latest(32), agent.device)
    gen = torch.Generator(agent.device).manual_seed(step)   # not the training generator
    _, ctx, _ = agent.wm.loss(batch, gen)
    rgb = ctx["rgb"].float() if ctx["rgb"] is not None else None
    rows, labels = agent.wm.objective.qualitative_rows(ctx["feat"], rgb, batch, frames)
    save_png(grid(rows, labels, scale=2), path)


def setup_torch(cfg: RunConfig) -> int:
    threads = cfg.threads or default_threads()
    torch.set_num_threads(threads)
    if cfg.device == "cpu" and cfg.agent.compile:
        torch.use_deterministic_algorithms(True)         # also sets inductor's flag
    elif cfg.device == "cpu":
        # The same switch without torch.use_deterministic_algorithms' import of
        # torch._inductor (2-4 s per process) for a flag only torch.compile reads.
        torch._C._set_deterministic_algorithms(True, warn_only=False)
    elif not torch.cuda.is_available():
        raise UserError("--device cuda requested but no CUDA device is available; valid: cpu")
    warning = slow_bf16_warning(cfg.device, cfg.agent.precision)
    if warning:
        print(warning, file=sys.stderr)
    torch.manual_seed(cfg.seed)
    return threads


@dataclass
class Every:
    """A clock: fires once when `step` reaches `next`, then moves `next` past `step` by
    whole periods (a slow stretch never fires it twice). `next` is checkpointed."""
    period: int
    next: int = 0

    def __call__(self, step: int) -> bool:
        if step < self.next:
            return False
        self.next += self.period * ((step - self.next) // self.period + 1)
        return True


@dataclass
class UpdateSchedule:
    """DreamerV3's train ratio: once `start` agent steps of prefill are in, `ratio` replayed
    steps per agent step, i.e. ratio / batch_steps updates per decision (batch_steps = B x T)."""
    ratio: float
    batch_steps: int
    start: int

    def due(self, decisions: int, done: int) -> int:
        """Updates owed after `decisions` agent steps when `done` have been made."""
        return max(0, int((decisions - self.start) * self.ratio / self.batch_steps) - done)


@dataclass
class Episode:
    """The training episode in progress."""
    obs: dict
    state: tuple                 # the agent's recurrent state (h, z, previous action)
    first: bool = True           # the next transition opens the episode (replay is_first)
    acted: bool = False          # the agent has acted in it (its first act resets the state)
    reward: float = 0.0          # reward of the last step, stored with the next transition



class Run:
    """Everything a training run holds between loop steps, built fresh or restored from its
    checkpoint: models, replay, drivers, logs, counters and clocks, and what the loop does
    at its checkpoints in time (evaluate, write a metrics row, save, start an episode).

    What is the DreamerV3 agent's (the rest is any agent's) sits in the methods under
    "the agent" below: an agent with its own update rule (baselines/tdmpc2) subclasses Run
    and overrides those. The agent needs act(obs, state, is_first), act_batch (for
    evaluate), initial_state(), update(batch), full_state()/load_full_state(), state_dict()
    and a `device`."""

    # evaluation's acting mode, passed to agent.act_batch (None: the run's cfg.eval_policy)
    eval_mode: str | None = None

    def __init__(self, cfg: RunConfig, obs_hook_factory, spec: MethodSpec | None = None,
                 agent_factory=Agent):
        self.cfg, out = cfg, Path(cfg.out)
        self.out, self.spec = out, spec or load_method(cfg.method)
        import sd.envs
        if cfg.task not in sd.envs.TASKS:
            raise unknown("task", cfg.task, sd.envs.TASKS)
        self.ckpt_dir = out / rundir.CKPT_DIR
        self.ckpt_path = self.ckpt_dir / rundir.LATEST_CKPT
        ckpt = load_checkpoint(self.ckpt_path) if self.ckpt_path.exists() else None
        if ckpt is not None:
            rundir.check_resumable(self.ckpt_path, ckpt["config"], cfg)
            (out / rundir.DONE).unlink(missing_ok=True)   # a finished run being extended is unfinished again
        out.mkdir(parents=True, exist_ok=True)
        self.threads = setup_torch(cfg)
        if ckpt is None:
            shutil.rmtree(self.ckpt_dir, ignore_errors=True)
        self.obs_hook = obs_hook_factory(cfg, self.spec) if obs_hook_factory else None
        self.driver = Driver(make_env(cfg, self.spec, "train", cfg.seed), self.obs_hook, cfg.episode_limit)
        self.eval_drivers: list[Driver] = []           # made at the first evaluation
        self.action_dim = int(self.driver.env.action_space.shape[0])
        self.agent = self.build_agent(agent_factory)
        self.replay = Replay(cfg.replay_capacity, cfg.replay_chunk, self.ckpt_dir / "replay", cfg.seed)
        self.np_rng = np.random.default_rng(cfg.seed)  # prefill actions
        self.averager, self.ep_stats, self.counters = Averager(), Averager(), Counters()
        if ckpt is not None:
            self._restore(ckpt)
        else:
            self.counters.next_log = cfg.log_every
        c = self.counters
        self.clocks = {"eval": Every(cfg.eval_every, c.next_eval), "log": Every(cfg.log_every, c.next_log),
                       "ckpt": Every(cfg.ckpt_every, c.next_ckpt)}
        self.keys = None                               # replay keys, from the first observation
        self._write_config_and_provenance(resumed=ckpt is not None)
        self.log = RunLog(out, ckpt["log_offsets"] if ckpt else None, purge_step=c.step if ckpt else None)
        rundir.drop_qualitative(out, after=c.step if ckpt else -1)   # as the logs are cut
        self.start_time = time.time()
        self.interval = {"time": time.time(), "step": c.step, "updates": c.updates}
        if ckpt is not None:   # said in train.log, so a retried or preempted job shows where it went on
            print(f"sd: resuming {out} from its checkpoint at env step {c.step:,} ({c.updates:,} updates, "
                  f"{c.episodes:,} episodes); logged rows after it are dropped", file=sys.stderr, flush=True)
        self.bar = training_bar(cfg, c.step)
        self._term_at = int(os.environ.get(TERM_AT_STEP_ENV) or 0) or None   # test hook

    def _restore(self, ckpt: dict) -> None:
        self.agent.load_full_state(ckpt["agent"])
        try:
            self.replay.load_state_dict(ckpt["replay"])
        except (OSError, ValueError, KeyError) as exc:
            raise UserError(f"corrupt replay in {self.ckpt_dir / 'replay'} ({exc}); "
                            f"delete {self.out} to start the run over") from None
        self.np_rng.bit_generator.state = ckpt["np_rng"]
        self.averager.load_state_dict(ckpt["averager"])
        self.ep_stats.load_state_dict(ckpt["ep_stats"])
        self.counters = Counters(**ckpt["counters"])
        # a random mask source (corrupt-drop*, flicker*) draws on from where it was
        hook_state, hook = ckpt.get("obs_hook"), self.obs_hook
        if hook_state is not None or hasattr(hook, "load_state_dict"):
            if hook_state is None or not hasattr(hook, "load_state_dict"):
                raise UserError(f"checkpoint {self.ckpt_path} does not match this run's mask source; "
                                f"delete {self.out} to start the run over")
            hook.load_state_dict(hook_state)
        set_global_rng_state(ckpt["global_rng"])

    # --- the agent (DreamerV3's; a Run subclass may change these) -----------------------
    def build_agent(self, agent_factory):
        cfg = self.cfg
        return agent_factory(cfg.agent, self.spec, self.action_dim, cfg.device, cfg.seed)

    def derived(self) -> dict:
        """Values derived from the config, recorded under `derived:` in config.yaml."""
        cfg, a = self.cfg, self.cfg.agent
        return {"discount": a.discount, "action_dim": self.action_dim,
                "updates_per_env_step": cfg.train_ratio / (a.batch_size * a.batch_length) / cfg.action_repeat,
                "torch_threads": self.threads}

    def act(self, episode: "Episode"):
        """The training policy's action for the episode's observation -> (action, state)."""
        return self.agent.act(episode.obs, episode.state, not episode.acted)

    def updates_due(self) -> int:
        """Updates to make now (DreamerV3's train ratio, once the prefill is in)."""
        cfg, c, a = self.cfg, self.counters, self.cfg.agent
        if c.step < cfg.prefill or len(self.replay) < a.batch_length:
            return 0
        return self.schedule.due(c.decisions, c.updates)

    @functools.cached_property
    def schedule(self) -> UpdateSchedule:
        cfg, a = self.cfg, self.cfg.agent
        return UpdateSchedule(cfg.train_ratio, a.batch_size * a.batch_length,
                              math.ceil(cfg.prefill / cfg.action_repeat))

    def update(self) -> dict:
        a = self.cfg.agent
        return self.agent.update(self.replay.sample(a.batch_size, a.batch_length))

    def after_evaluation(self) -> None:
        """A qualitative PNG (the paper's rows) from the latest replay."""
        if len(self.replay) >= 2:
            dump_qualitative(self.agent, self.replay, rundir.qualitative_png(self.out, self.counters.step),
                             self.counters.step)

    # --- the run folder -------------------------------------------------------------------
    def _write_config_and_provenance(self, resumed: bool) -> None:
        cfg = self.cfg
        rundir.write_config(self.out, {**to_dict(cfg), "method_spec": self.spec.to_dict(),
                                       "env": self.driver.env.spec_info, "derived": self.derived()})
        rundir.record_provenance(self.out, provenance(cfg.device, self.threads),
                                 resumed_from=self.counters.step if resumed else None)

    # --- what the loop calls ------------------------------------------------------------
    def start_episode(self) -> Episode:
        c = self.counters
        obs = self.driver.reset(episode_seed(self.cfg.seed, "train", c.episodes))
        self.keys = self.keys or replay_keys(self.spec, obs)
        c.episodes += 1
        return Episode(obs, self.agent.initial_state())

    def transition(self, obs, action, reward, first=False, last=False, terminal=False) -> dict:
        return _transition(obs, self.keys, action, reward, first, last, terminal)

    def progress(self, steps: int) -> None:
        if self.bar is not None:
            self.bar.update(steps)
        if self._term_at is not None and self.counters.step >= self._term_at:
            self._term_at = None
            os.kill(os.getpid(), signal.SIGTERM)          # test hook, see TERM_AT_STEP_ENV

    def evaluate(self) -> None:
        """cfg.eval_episodes episodes on test-split envs, cfg.eval_envs of them in lockstep
        (one batched policy call per step); each episode's result is the same for any number
        of envs (driver.evaluate). Then a qualitative PNG from the latest replay."""
        cfg, c = self.cfg, self.counters
        if not self.eval_drivers:
            for _ in range(min(cfg.eval_envs or DEFAULT_EVAL_ENVS, cfg.eval_episodes)):
                self.eval_drivers.append(Driver(make_env(cfg, self.spec, "test", cfg.seed + 10_000),
                                                self.obs_hook, cfg.episode_limit, episode_hook_state=True))
        seeds = [episode_seed(cfg.seed, "eval", c.evals, e) for e in range(cfg.eval_episodes)]
        gen = torch.Generator(self.agent.device).manual_seed(episode_seed(cfg.seed, "eval", c.evals, 1_000_000))
        with EvalProgress(cfg, c.step, self.bar) as progress:
            result = evaluate(self.agent, self.eval_drivers, cfg.eval_episodes, seeds,
                              self.eval_mode or cfg.eval_policy, gen, progress)
        self.log.write(rundir.EVALS, {"step": c.step, "updates": c.updates, **result}, c.step, "eval/")
        self.after_evaluation()
        c.evals += 1
        c.last_eval_step = c.step

    def write_log_row(self) -> None:
        c, now = self.counters, time.time()
        dt = max(now - self.interval["time"], 1e-9)
        ended = self.ep_stats.counts.get("return", 0)   # training episodes that ended in this row
        row = {"step": c.step, "updates": c.updates, "episodes": c.episodes, **self.averager.result(),
               **{f"train/{k}": v for k, v in self.ep_stats.result().items()},
               **({"train/episodes": ended} if ended else {}),
               "fps": (c.step - self.interval["step"]) / dt,
               "ups": (c.updates - self.interval["updates"]) / dt,
               "time": c.wall + now - self.start_time}
        self.log.write(rundir.METRICS, row, c.step)
        c.last_log_step = c.step
        self.interval.update(time=now, step=c.step, updates=c.updates)
        if self.bar is not None:
            self.bar.set_postfix(fps=f"{row['fps']:.1f}", ups=f"{row['ups']:.2f}", refresh=False)

    def save_checkpoint(self) -> None:
        c = self.counters
        kill_at = os.environ.get(KILL_AT_STEP_ENV)
        if kill_at and c.step >= int(kill_at):
            os.kill(os.getpid(), signal.SIGKILL)          # test hook, see KILL_AT_STEP_ENV
        self.ckpt_dir.mkdir(parents=True, exist_ok=True)
        c.next_eval, c.next_log, c.next_ckpt = (self.clocks[k].next for k in ("eval", "log", "ckpt"))
        # Every random state that shapes the rest of the run: the agent's generators (in
        # full_state), replay sampling, prefill actions, the mask source (e.g. a random
        # corruption), the process-wide generators. Env episodes (simulator and video
        # choice) are reseeded from their index at every reset, so they need none.
        hook = self.obs_hook
        state = {"version": CKPT_VERSION, "config": to_dict(self.cfg), "counters": asdict(c),
                 "agent": self.agent.full_state(), "replay": self.replay.state_dict(),
                 "np_rng": self.np_rng.bit_generator.state, "averager": self.averager.state_dict(),
                 "ep_stats": self.ep_stats.state_dict(),
                 "obs_hook": hook.state_dict() if hasattr(hook, "state_dict") else None,
                 "global_rng": global_rng_state(),
                 "log_offsets": self.log.offsets()}
        state["counters"]["wall"] = c.wall + time.time() - self.start_time
        atomic_write(self.ckpt_path, lambda f: torch.save(state, f), durable=True)
        self.replay.release(state["replay"])     # chunk files no checkpoint needs any more

    def finish(self) -> dict:
        """final.pt (the models), the CSV copies, then `done` (the summary) last."""
        cfg, c, out = self.cfg, self.counters, self.out
        final = {"version": CKPT_VERSION, "config": to_dict(cfg), "modules": self.agent.state_dict()}
        atomic_write(self.ckpt_dir / "final.pt", lambda f: torch.save(final, f), durable=True)
        self.log.export_csv()
        evals = self.log.rows(rundir.EVALS)
        summary = {"task": cfg.task, "method": cfg.method, "seed": cfg.seed, "steps": c.step,
                   "updates": c.updates, "episodes": c.episodes, "evals": len(evals),
                   "final_return_mean": evals[-1]["return_mean"] if evals else None,
                   "wall_seconds": c.wall + time.time() - self.start_time}
        atomic_write(out / rundir.DONE, lambda f: f.write(json.dumps(summary, indent=1).encode()), durable=True)
        # The replay and the resume checkpoint are only needed to resume or extend; the
        # replay is the bulk of the folder (~12 KB a step). final.pt keeps the trained models.
        if not cfg.keep_checkpoint:
            shutil.rmtree(self.ckpt_dir / "replay", ignore_errors=True)
            self.ckpt_path.unlink(missing_ok=True)
        return summary

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        self.log.close()
        self.driver.env.close()
        for d in self.eval_drivers:
            d.env.close()
