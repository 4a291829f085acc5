"""The training loop behind `sd train`: `train(cfg)` reuses a finished run, or builds a
Run (sd.agent.run: fresh, or restored from its checkpoint) and runs `run_loop` on it: env
interaction, updates at the train ratio, periodic evaluation, logging, checkpoints, and the
`done` marker. The run folder and exact resume: sd.agent.run.

Stopping a run on purpose (a scheduler's SIGTERM before it kills a job, the end of a
machine lease, Ctrl-C): SIGTERM or a first SIGINT asks the loop to stop at the next episode
end, where it writes a checkpoint and raises RunStopped, so at most one episode's work is
lost instead of up to `ckpt_every` env steps; the rerun resumes exactly. The stop takes up
to an episode (and an evaluation, if one is due there), so a scheduler must leave that long
between its SIGTERM and its SIGKILL. A second Ctrl-C stops at once, as it would without this.
"""
from __future__ import annotations

import json
import signal
import sys
import threading
from pathlib import Path

import numpy as np

from sd.agent.agent import Agent
from sd.agent import rundir
from sd.agent.config import RunConfig
from sd.agent.run import Run, default_obs_hook_factory
from sd.errors import RunStopped, UserError
from sd.methods import MethodSpec
from sd.runtime import configure_process


def train(cfg: RunConfig, obs_hook_factory=default_obs_hook_factory, *,
          spec: MethodSpec | None = None, agent_factory=Agent) -> dict:
    """Train one run into cfg.out; resume it if a checkpoint exists; no-op if done.

    Baselines on this agent (baselines/README.md) pass their own `spec` (a MethodSpec that
    is not a row of configs/methods.yaml; cfg.method then just names the run) and an
    `agent_factory(agent_cfg, spec, action_dim, device, seed) -> Agent`, usually an Agent
    subclass that adds its modules, loss terms and hooks."""
    if spec is None and cfg.baseline:
        # baseline.* keys are the baselines' own hyperparameters (checked by their scripts);
        # a core method would ignore them without a word
        raise UserError(f"baseline.{sorted(cfg.baseline)[0]}: a baseline's hyperparameter, but method "
                        f"{cfg.method!r} is a core method, which has none; run a baseline with "
                        f"baselines/NAME/train.py (`sd list methods`)")
    record_mask_model(cfg)
    summary = finished_run(Path(cfg.out), cfg)
    if summary is not None:
        return summary
    configure_process()        # the measured process defaults (sd/runtime.py) if no entry point did
    return run_loop(Run(cfg, obs_hook_factory, spec, agent_factory))  # built fresh or restored


def record_mask_model(cfg: RunConfig) -> None:
    """Put the digest of the fit in cfg.mask_model (if any) into the config, so a run made
    with one fit is neither resumed nor reused (a finished run) after a refit: the config
    check refuses it in one line. Snakemake reruns such a run because its model.json is newer."""
    if cfg.mask_model:
        from sd.masks.base import model_digest

        cfg.mask_model_digest = model_digest(cfg.mask_model)


def run_loop(run: "Run") -> dict:
    """The loop every agent of the suite runs (DreamerV3 here; an agent of its own, e.g.
    baselines/tdmpc2, through a Run subclass that says how it acts and updates): uniform
    random actions for the prefill steps, then the agent's; at episode ends evaluation and
    checkpoints when due; updates as `run.updates_due()` says; a metrics row every
    log_every env steps; the final evaluation and `done`."""
    cfg, c, clock, replay = run.cfg, run.counters, run.clocks, run.replay
    episode = None
    try:
        with StopRequest() as stop:
            while c.step < cfg.steps:
                if episode is None:                    # between episodes: evaluate, save, reset
                    if clock["eval"](c.step):
                        run.evaluate()
                    due = c.step > 0 and clock["ckpt"](c.step)
                    if due or (stop.signum and c.step > 0):
                        run.save_checkpoint()
                    if stop.signum:
                        raise RunStopped(stop.signum, c.step, saved=c.step > 0)
                    episode = run.start_episode()
                if c.step < cfg.prefill:               # uniform random actions first
                    action = run.np_rng.uniform(-1, 1, run.action_dim).astype(np.float32)
                else:
                    action, episode.state = run.act(episode)
                    episode.acted = True
                replay.add(run.transition(episode.obs, action, episode.reward, first=episode.first))
                episode.obs, episode.reward, last, terminal = run.driver.step(action)
                episode.first = False
                c.step += cfg.action_repeat
                c.decisions += 1
                run.progress(cfg.action_repeat)
                if last:
                    replay.add(run.transition(episode.obs, np.zeros(run.action_dim, np.float32),
                                              episode.reward, last=True, terminal=terminal))
                    run.ep_stats.add({"return": run.driver.episode_return,
                                      "length": run.driver.episode_length})
                    episode = None
                for _ in range(run.updates_due()):
                    run.averager.add(run.update())
                    c.updates += 1
                if clock["log"](c.step):
                    run.write_log_row()
        if c.last_eval_step != c.step:                 # the final evaluation and log row
            run.evaluate()
        if c.last_log_step != c.step:
            run.write_log_row()
        return run.finish()
    finally:
        run.close()



class StopRequest:
    """While the loop runs: SIGTERM or a first SIGINT only records `signum`, which the loop
    reads at the next episode end; a SIGINT after that raises KeyboardInterrupt (stop now).
    Handlers are installed only in the main thread (Python allows no other) and put back
    on exit, so a run inside a larger program leaves its handlers as they were."""

    SIGNALS = (signal.SIGTERM, signal.SIGINT)

    def __init__(self):
        self.signum: int | None = None
        self._previous: dict = {}

    def _handle(self, signum, frame):
        if self.signum is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        first, self.signum = self.signum is None, self.signum or signum
        if first:
            try:       # a closed stderr (a pipe whose reader died) must not end the run here
                print(f"\n{signal.Signals(signum).name}: stopping at the end of this episode, "
                      f"after a checkpoint (Ctrl-C again to stop now)", file=sys.stderr, flush=True)
            except OSError:
                pass

    def __enter__(self) -> "StopRequest":
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc) -> bool:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        return False


def finished_run(out: Path, cfg: RunConfig) -> dict | None:
    """The summary of the finished run in `out`, to reuse (after checking that it is this
    config's: rundir.check_reusable); None when there is nothing to reuse: no `done`, or a
    finished run that kept its checkpoint and is now asked for more steps with an otherwise
    equal config (rundir.extendable) -- then the run continues from that checkpoint (the
    rows after it are written again, the same numbers: nothing before an evaluation depends
    on the step budget)."""
    done = out / rundir.DONE
    if not done.exists():
        return None
    summary = json.loads(done.read_text())
    if rundir.extendable(out, cfg, summary.get("steps", cfg.steps)):
        return None                      # Run drops `done` once the checkpoint has loaded
    rundir.check_reusable(out, cfg)
    return summary
