"""``LampEnv``: the Gymnasium env that composes the simulator, the Panda, the room and a task."""

from __future__ import annotations

import numbers
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lamp_envs.cameras import front_camera, video_camera, wrist_camera
from lamp_envs.checks import check_choice, check_int
from lamp_envs.robot import Panda
from lamp_envs.room import Room
from lamp_envs.sim import Simulator
from lamp_envs.tasks import TASKS, Task

REWARD_TYPES = ("shaped", "sparse")
# Bounds of the 10-D proprio: gripper open, tip xyz, tip quaternion, finger joints.
STATE_LOW = np.array([0, -1.5, -1.5, -1.5, -1, -1, -1, -1, -0.01, -0.01], np.float32)
STATE_HIGH = np.array([1, 1.5, 1.5, 1.5, 1, 1, 1, 1, 0.05, 0.05], np.float32)


class LampEnv(gym.Env):
    """A Franka Panda at a table, observed through a front and a wrist camera.

    Observations are a dict: ``image_front`` and ``image_wrist`` (uint8, HxWx3) and ``state``
    (float32, LAMP's 10-D proprio, see :meth:`Panda.proprio`). Actions are 4-D in [-1, 1]
    (tip displacement and gripper, see :mod:`lamp_envs.robot`); values outside are clipped, and a
    NaN or infinite action raises ``ValueError``. Episodes never end on success (as in LAMP); the
    registered ids add a 150-step time limit. ``info["is_success"]`` is latched: true from the
    first successful step of the episode on, and the sparse reward is that latch as 0/1.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(
        self,
        task: str = "reach_target",
        image_size: int = 64,
        reward_type: str = "shaped",
        render_mode: str | None = None,
        render_size: int = 256,
        max_delta: float = 0.03,
        substeps: int = 20,
        timestep: float = 0.002,
        shadows: bool = False,
        **task_kwargs: Any,
    ):
        check_choice("task", task, sorted(TASKS))
        check_choice("reward_type", reward_type, REWARD_TYPES)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        check_int("image_size", image_size, 16, 512)
        check_int("render_size", render_size, 16, 2048)
        check_int("substeps", substeps, 1, 10_000)
        # pybullet integrates any timestep and clips any displacement without complaint, and a
        # NaN would only surface as NaN states: refuse what cannot make sense here
        for name, value, high in (("timestep", timestep, 0.1), ("max_delta", max_delta, 1.0)):
            real = isinstance(value, numbers.Real) and not isinstance(value, bool)
            if not real or not 0.0 < value <= high:
                raise ValueError(f"{name} must be a number in (0, {high}], got {value!r}")
        if not isinstance(shadows, bool | np.bool_):
            raise ValueError(f"shadows must be True or False, got {shadows!r}")
        self.image_size = int(image_size)
        self.reward_type = reward_type
        self.render_mode = render_mode
        self.render_size = int(render_size)
        self.sim = Simulator(timestep=timestep, substeps=substeps, shadows=shadows)
        try:  # a task that refuses its arguments must not leave the client connected
            self.room = Room(self.sim)
            self.robot = Panda(self.sim, max_delta=max_delta)
            self.task: Task = TASKS[task](self.sim, self.robot, self.room, **task_kwargs)
        except BaseException:
            self.sim.close()
            raise
        self._front = front_camera(self.image_size)
        image = spaces.Box(0, 255, (self.image_size, self.image_size, 3), np.uint8)
        self.observation_space = spaces.Dict(
            {
                "image_front": image,
                "image_wrist": image,
                "state": spaces.Box(STATE_LOW, STATE_HIGH, dtype=np.float32),
            }
        )
        self.action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
        self.episode_index = -1
        self._succeeded = False

    # --- gymnasium API ----------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.episode_index += 1
        self._succeeded = False
        self.sim.forget_contacts(
            keep=(self.robot.body, *self.room.bodies(), *self.task.parked_bodies())
        )
        self.robot.reset()
        self.task.reset(self.np_random)
        self.sim.settle(30)
        return self._observation(), self._info()

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (4,):
            raise ValueError(f"action must have shape (4,), got {action.shape}")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action must be finite (no NaN or inf), got {action.tolist()}")
        self.robot.apply_action(np.clip(action, -1.0, 1.0))
        self.sim.step()
        self._succeeded = self._succeeded or self.task.is_success()
        if self.reward_type == "shaped":
            reward = float(self.task.shaped_reward())
        else:
            reward = float(self._succeeded)
        return self._observation(), reward, False, False, self._info()

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return self.sim.render(video_camera(self.render_size))

    def close(self) -> None:
        self.sim.close()

    def __reduce_ex__(self, protocol: object) -> Any:
        """Refuse ``copy.copy``, ``copy.deepcopy`` and ``pickle``: a copy would share (or, once
        unpickled, point at) this env's pybullet simulation, not hold its own."""
        raise TypeError(
            f"a {type(self).__name__} cannot be copied or pickled: it drives a pybullet "
            "simulation that a copy would share; make another env with gymnasium.make(...) "
            "(vectorised envs: pass a function that makes one)"
        )

    # --- helpers ----------------------------------------------------------------------------

    def _observation(self) -> dict[str, np.ndarray]:
        return {
            "image_front": self.sim.render(self._front),
            "image_wrist": self.sim.render(wrist_camera(self.robot, self.image_size)),
            "state": self.robot.proprio(),
        }

    def _info(self) -> dict[str, Any]:
        """Numeric entries as numpy scalars (TorchRL's info readers need dtypes), others as
        they are (``objects``: class names)."""
        info = {"is_success": bool(self._succeeded), **self.task.info()}
        return {key: _numpy_scalar(value) for key, value in info.items()}


def _numpy_scalar(value: Any) -> Any:
    if isinstance(value, bool | np.bool_):
        return np.bool_(value)
    if isinstance(value, int | float | np.integer | np.floating):
        return np.float32(value) if isinstance(value, float | np.floating) else np.int64(value)
    return value
