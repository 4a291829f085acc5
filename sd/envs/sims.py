"""The two simulators behind `sd.envs.make`, behind one small interface.

A simulator owns the MuJoCo model/data the renderer draws, takes actions in [-1, 1]
(rescaled here to the task's bounds), and reports per env step: reward, termination,
truncation (time limit) and, for Meta-World, success. Rendering is not done here.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from sd.envs.tasks import TaskSpec
from sd.errors import UserError


@dataclass
class EnvStep:
    reward: float
    terminated: bool
    truncated: bool
    success: bool | None        # Meta-World's info["success"]; None where there is none


class DMCSimulator:
    """dm_control.suite task; episodes end only at the time limit (truncation)."""

    def __init__(self, spec: TaskSpec, seed: int, image_size: int):
        from dm_control import suite

        domain, task = spec.env.split("/")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")          # absl deprecation chatter of old XMLs
            self._env = suite.load(domain, task, task_kwargs={"random": seed})
        self._physics = self._env.physics
        self._image_size = image_size
        self._camera = spec.camera
        self.model = self._physics.model.ptr         # mujoco.MjModel
        self.data = self._physics.data.ptr           # mujoco.MjData
        action_spec = self._env.action_spec()
        self.action_dim = int(action_spec.shape[0])
        self._low = np.asarray(action_spec.minimum, np.float64)
        self._high = np.asarray(action_spec.maximum, np.float64)
        self.n_sub_steps = int(self._env._n_sub_steps)   # physics steps per env step
        self.state: dict | None = None               # last dm_env observation (proprio)
        self.versions = {"dm_control": _version("dm_control"), "mujoco": _version("mujoco")}

    def reseed(self, seed: int) -> None:
        self._env.task.random.seed(seed)

    def reset(self) -> None:
        self.state = self._env.reset().observation

    def step(self, action: np.ndarray) -> EnvStep:
        scaled = self._low + (action + 1.0) * 0.5 * (self._high - self._low)
        ts = self._env.step(scaled)
        self.state = ts.observation
        last = ts.last()
        # dm_env: discount 0 at the last step means termination, otherwise truncation.
        terminated = bool(last and ts.discount == 0.0)
        return EnvStep(reward=float(ts.reward or 0.0), terminated=terminated,
                       truncated=bool(last and not terminated), success=None)

    def stock_render(self) -> np.ndarray:
        """dm_control's own `physics.render` of the task camera (the stock look)."""
        return self._physics.render(self._image_size, self._image_size, camera_id=self._camera)

    def close(self) -> None:
        self._env.close()


class MetaWorldSimulator:
    """Meta-World v3 MT1 task via gymnasium. As in the benchmark, every reset draws one of
    MT1's 50 goal/object configurations (fixed by the construction seed) at random."""

    def __init__(self, spec: TaskSpec, seed: int, image_size: int):
        import gymnasium as gym
        import metaworld  # noqa: F401  (registers the Meta-World/* ids)

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            # render_mode/camera/size only matter for env.render() (the stock look, used to
            # check our renderer); our observations come from sd.envs.render.
            self._env = gym.make("Meta-World/MT1", env_name=spec.env, seed=seed,
                                 render_mode="rgb_array", camera_name=spec.camera,
                                 width=image_size, height=image_size,
                                 disable_env_checker=True)
        self._unwrapped = self._env.unwrapped
        if spec.episode_env_steps > self._unwrapped.max_path_length:
            self._env.close()
            raise UserError(f"task {spec.name}: episode_env_steps {spec.episode_env_steps} "
                            f"exceeds Meta-World's max_path_length "
                            f"{self._unwrapped.max_path_length}")
        self.model = self._unwrapped.model
        self.data = self._unwrapped.data
        self.action_dim = int(self._env.action_space.shape[0])
        self.n_sub_steps = int(self._unwrapped.frame_skip)
        self.state: np.ndarray | None = None         # last Meta-World state vector (39,)
        self.versions = {"metaworld": _version("metaworld"), "mujoco": _version("mujoco")}

    def reseed(self, seed: int) -> None:
        # Meta-World's reset ignores its seed argument; seed() reseeds the generator that
        # both the task choice (RandomTaskSelectWrapper) and the env draw from.
        self._unwrapped.seed(seed)

    def reset(self) -> None:
        self.state, _ = self._env.reset()

    def step(self, action: np.ndarray) -> EnvStep:
        self.state, reward, terminated, truncated, info = self._env.step(
            action.astype(np.float32))
        return EnvStep(reward=float(reward), terminated=bool(terminated),
                       truncated=bool(truncated), success=bool(info.get("success", False)))

    def stock_render(self) -> np.ndarray:
        """Meta-World's own renderer (gymnasium MujocoRenderer), unoriented."""
        return self._env.render()

    def close(self) -> None:
        self._env.close()


def _version(package: str) -> str:
    from importlib.metadata import version
    return version(package)


def make_simulator(spec: TaskSpec, seed: int, image_size: int):
    if spec.suite == "dmc":
        return DMCSimulator(spec, seed, image_size)
    return MetaWorldSimulator(spec, seed, image_size)
