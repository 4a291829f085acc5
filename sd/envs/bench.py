"""`sd bench env`: agent steps/s per task, mode and render quality, against a bare loop of
`mujoco.mj_step` + `mujoco.Renderer` on the same model in the same run.

Modes
    clean            distracted=False, with_mask=False: simulator + one RGB render
    distracted       video background (segmentation compositor), with_mask=False
    distracted+mask  the same plus obs["mask"]/["parts"] (the segmentation is shared)
Bare loop per agent step: action_repeat x n_sub_steps `mj_step`s, then an RGB render, plus a
segmentation render for the distracted modes (what compositing needs). ratio = env time /
bare time: what the env costs beyond the simulator and renderer themselves (dm_control /
Meta-World step logic, reward, compositing, mask lookups).
"""
from __future__ import annotations

import json
import os
import time

import numpy as np

from sd.errors import UserError, unknown

MODES = ("clean", "distracted", "distracted+mask")


def default_tasks() -> list[str]:
    import sd.envs
    # -sparse Meta-World variants differ only in reward: same speed as their dense task.
    return [t for t in sd.envs.TASKS
            if not (t.startswith("metaworld/") and t.endswith("-sparse"))]


class _BareLoop:
    """mj_step x (repeat x substeps) + mujoco.Renderer render(s) on the env's own model."""

    def __init__(self, env, quality: str, segmentation: bool, rng):
        import mujoco

        self._mujoco = mujoco
        sim = env.simulator
        self.model, self.data = sim.model, sim.data
        self.camera = env.task.camera
        self.segmentation = segmentation
        self.rng = rng
        self.renderer = mujoco.Renderer(self.model, env.image_size, env.image_size)
        if quality == "fast":
            self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self.nstep = env.action_repeat * sim.n_sub_steps
        self.lo = self.model.actuator_ctrlrange[:, 0]
        self.hi = self.model.actuator_ctrlrange[:, 1]

    def step(self) -> None:
        mujoco, r = self._mujoco, self.renderer
        self.data.ctrl[:] = self.lo + (self.hi - self.lo) * self.rng.uniform(0, 1, self.model.nu)
        mujoco.mj_step(self.model, self.data, self.nstep)
        r.update_scene(self.data, camera=self.camera)
        r.render()
        if self.segmentation:
            r.enable_segmentation_rendering()
            r.render()
            r.disable_segmentation_rendering()

    def close(self) -> None:
        self.renderer.close()


def time_pair(env, bare: _BareLoop, steps: int, rng) -> tuple[float, float]:
    """Seconds per agent step of the env and of the bare loop, measured interleaved (one
    env step, one bare step, ...) so both see the same machine load. The bare loop moves the
    same simulator state, which is harmless for timing."""
    env.reset()
    for _ in range(2):                                   # warm-up (first renders are slow)
        env.step(rng.uniform(-1, 1, env.action_space.shape))
        bare.step()
    t_env = t_bare = 0.0
    done = False
    for _ in range(steps):
        if done:
            env.reset()
        action = rng.uniform(-1, 1, env.action_space.shape)
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        t1 = time.perf_counter()
        bare.step()
        t2 = time.perf_counter()
        t_env += t1 - t0
        t_bare += t2 - t1
        done = terminated or truncated
    return t_env / steps, t_bare / steps


def run_bench(*, tasks=None, qualities=("default", "fast"), modes=MODES, steps: int = 40,
              image_size: int = 64, action_repeat: int = 2, seed: int = 0, videos=None,
              out_json: str | None = None) -> list[dict]:
    import sd.envs
    from sd.envs.render import QUALITIES

    tasks = list(tasks) if tasks else default_tasks()
    for task in tasks:
        if task not in sd.envs.TASKS:
            raise unknown("task", task, sd.envs.TASKS)
    for quality in qualities:
        if quality not in QUALITIES:
            raise unknown("render quality", quality, QUALITIES)
    for mode in modes:
        if mode not in MODES:
            raise unknown("mode", mode, MODES)
    if steps < 1:
        raise UserError(f"--steps must be >= 1, got {steps}")
    rng = np.random.default_rng(seed)
    load0 = os.getloadavg()
    print(f"sd bench env: {steps} agent steps per row, image {image_size}, action repeat "
          f"{action_repeat}; load average at start {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}"
          f" on {os.cpu_count()} CPUs")
    header = (f"{'task':34s} {'quality':8s} {'mode':16s} {'steps/s':>8s} {'bare/s':>8s} "
              f"{'ratio':>6s}")
    print(header)
    print("-" * len(header))
    rows = []
    for task in tasks:
        for quality in qualities:
            for mode in modes:
                env = sd.envs.make(task, distracted=mode != "clean", seed=seed,
                                   image_size=image_size, action_repeat=action_repeat,
                                   render_quality=quality, videos=videos,
                                   with_mask=mode == "distracted+mask")
                bare = _BareLoop(env, quality, mode != "clean", rng)
                try:
                    t_env, t_bare = time_pair(env, bare, steps, rng)
                finally:
                    bare.close()
                    env.close()
                row = {"task": task, "quality": quality, "mode": mode,
                       "steps_per_s": 1.0 / t_env, "bare_steps_per_s": 1.0 / t_bare,
                       "ratio": t_env / t_bare}
                rows.append(row)
                print(f"{task:34s} {quality:8s} {mode:16s} {row['steps_per_s']:8.1f} "
                      f"{row['bare_steps_per_s']:8.1f} {row['ratio']:6.2f}", flush=True)
    load1 = os.getloadavg()
    print(f"load average at end {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    if out_json:
        from sd.atomic import atomic_write_text
        atomic_write_text(out_json, json.dumps({"rows": rows, "load_start": load0,
                                                 "load_end": load1, "steps": steps}, indent=2))
    return rows
