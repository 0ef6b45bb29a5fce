"""What every task provides: its bodies, reset layout, success test, rewards and scripted expert.

A task is one small file: subclass :class:`Task`, build its bodies once in ``build``, place them in
``reset``, and describe its expert as a list of :class:`Waypoint`. The env composes the task with
the simulator, the robot and the room, and handles the time limit, the latched sparse reward and
the observations.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from lamp_envs.robot import Panda
from lamp_envs.room import Room
from lamp_envs.sim import Simulator

Point = np.ndarray | Callable[[], np.ndarray]


def distance(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)))


def staged_reward(grasped: bool, to_object: float, to_goal: float) -> float:
    """The LAMP fork of RLBench's shaping: reach the object, then carry it to the goal."""
    return 1.0 + float(np.exp(-to_goal)) if grasped else float(np.exp(-to_object))


@dataclass
class Waypoint:
    """Move the tip to ``target`` (an array, or a callable read every step) with the gripper set.

    The expert moves on when the tip is within ``tolerance`` and, after a gripper change, has
    waited ``wait`` steps for the fingers to close or open.
    """

    target: Point
    gripper_open: bool
    tolerance: float = 0.01
    wait: int = 0

    def point(self) -> np.ndarray:
        return np.asarray(self.target() if callable(self.target) else self.target, dtype=float)


TASK_REGISTRY: dict[str, type[Task]] = {}


def sample_where(
    rng: np.random.Generator,
    low: tuple[float, float],
    high: tuple[float, float],
    ok: Callable[[np.ndarray], bool],
) -> np.ndarray:
    """A uniform point in a rectangle where ``ok`` holds (the last try after 100 misses)."""
    for _ in range(100):
        xy = rng.uniform(low, high)
        if ok(xy):
            break
    return xy


def far_from(points: Sequence[np.ndarray], clearance: float) -> Callable[[np.ndarray], bool]:
    """Whether an xy point is at least ``clearance`` from every one of ``points`` (xy...)."""
    return lambda xy: all(np.linalg.norm(xy - np.asarray(p)[:2]) >= clearance for p in points)


def pick_waypoints(
    grasp_point: Callable[[], np.ndarray], approach: float = 0.08, wait: int = 6
) -> list[Waypoint]:
    """Come down on a grasp point from above with the fingers open, then close them on it."""
    above = lambda: grasp_point() + (0.0, 0.0, approach)  # noqa: E731
    return [
        Waypoint(above, gripper_open=True, tolerance=0.015),
        Waypoint(grasp_point, gripper_open=True, tolerance=0.008),
        Waypoint(grasp_point, gripper_open=False, tolerance=0.05, wait=wait),
    ]


class Task(ABC):
    """Base class of the pretraining task and the downstream tasks.

    Defining a subclass with an ``env_id`` registers it: the package registers that Gymnasium id.
    """

    name: ClassVar[str]  # the ``task=`` argument of LampEnv
    env_id: ClassVar[str]  # the Gymnasium id, e.g. "LampReachTarget-v0"
    description: ClassVar[str]  # one line, natural language
    instructions: ClassVar[tuple[str, ...]]  # variants for language-conditioned finetuning

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if "env_id" in cls.__dict__:
            TASK_REGISTRY[cls.name] = cls

    def __init__(self, sim: Simulator, robot: Panda, room: Room):
        self.sim = sim
        self.robot = robot
        self.room = room
        self.build()

    @abstractmethod
    def build(self) -> None:
        """Create the task's bodies (once per env)."""

    @abstractmethod
    def reset(self, rng: np.random.Generator) -> None:
        """Place the task's bodies for a new episode."""

    @abstractmethod
    def is_success(self) -> bool:
        """Whether the task is achieved in the current state."""

    @abstractmethod
    def reward_terms(self) -> dict[str, float]:
        """The named quantities of the current state (distances in metres, flags as 0/1) that
        the shaped reward is a function of."""

    @staticmethod
    @abstractmethod
    def reward(**terms: float) -> float:
        """The shaped reward as a pure function of :meth:`reward_terms`' quantities, so a test
        can call it on any values."""

    def shaped_reward(self) -> float:
        """Dense reward of the current state (the LAMP fork of RLBench's shaping)."""
        return float(self.reward(**self.reward_terms()))

    @abstractmethod
    def expert_plan(self) -> list[Waypoint]:
        """Waypoints of the scripted expert for the episode that was just reset."""

    def parked_bodies(self) -> tuple[int, ...]:
        """Bodies out of play this episode, asleep far away: resets leave them alone.

        Most tasks use every body they build; the pretraining task parks the objects it is not
        showing (pybullet leaks a few KB for each body created and removed, so it never removes).
        """
        return ()

    def info(self) -> dict:
        """Task-specific entries of the step ``info``."""
        return {}

    # --- helpers for subclasses -------------------------------------------------------------

    def tip(self) -> np.ndarray:
        return self.robot.tip_position()

    def grasped(self, body: int) -> bool:
        return self.robot.is_grasping(body)

    @staticmethod
    def sample_xy(
        rng: np.random.Generator,
        low: tuple[float, float],
        high: tuple[float, float],
        avoid: Sequence[np.ndarray] = (),
        clearance: float = 0.1,
    ) -> np.ndarray:
        """A uniform point in a rectangle at least ``clearance`` away from ``avoid`` (xy)."""
        return sample_where(rng, low, high, far_from(avoid, clearance))


class WaypointExpert:
    """``policy(obs) -> action`` that follows the task's waypoints through the 4-D action.

    It reads privileged state from the unwrapped env and re-plans whenever a new episode starts.
    """

    def __init__(self, env, gain: float = 1.0):
        self.env = env.unwrapped
        self.gain = gain
        self._episode = None
        self._plan: list[Waypoint] = []
        self._index = 0
        self._waited = 0

    def __call__(self, observation=None) -> np.ndarray:
        if self._episode != self.env.episode_index:
            self._episode = self.env.episode_index
            self._plan = self.env.task.expert_plan()
            self._index, self._waited = 0, 0
        if self._index >= len(self._plan):
            last = self._plan[-1] if self._plan else None
            return np.array([0.0, 0.0, 0.0, 1.0 if last is None or last.gripper_open else -1.0])
        waypoint = self._plan[self._index]
        robot = self.env.robot
        offset = waypoint.point() - robot.tip_position()
        step = np.clip(self.gain * offset / robot.max_delta, -1.0, 1.0)
        arrived = np.linalg.norm(offset) <= waypoint.tolerance
        if arrived and robot.gripper_open == waypoint.gripper_open:
            # Wait for the fingers to close or open before the next waypoint.
            if self._waited >= waypoint.wait:
                self._index += 1
                self._waited = 0
            else:
                self._waited += 1
        return np.append(step, 1.0 if waypoint.gripper_open else -1.0).astype(np.float32)
