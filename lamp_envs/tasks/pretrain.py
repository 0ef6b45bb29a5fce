"""Pretraining: a domain-randomized tabletop with random household objects and no task reward.

As LAMP's pretraining scene: every episode places ``n_objects`` (default 3) instances drawn from
the object library (11 classes, procedural variants, plus an optional ShapeNet folder) at random
positions and yaws, and re-textures the table, the walls and the floor with one of 96 fixed
randomized environments, keeping the default look with probability 0.2.

Layout: objects' bottoms on the table, centres uniform in x in [-0.15, 0.15], y in [-0.2, 0.2],
at least 12 cm apart, yaw uniform. After settling they sleep (cost no physics) until touched.
Each instance's body is created once and parked (asleep, invisible, far away) while out of play:
pybullet leaks a few KB for every body created and removed.
Reward: 0 (the reward comes from a VLM reward wrapper); ``reward_type="sparse"`` gives the latched
success of "pick up any object": an object grasped and lifted 5 cm above its resting height.
``info``: ``objects`` (class names, e.g. ``["mug", "knife", "bowl"]``), ``object_keys``,
``environment`` (index of the randomized environment, -1 for the default look) and
``eval_reward``, the paper's pretraining evaluation reward
``clip(1 - d(object, tip) / 0.515, 0, 1) + 3 * grasped``, taken for the best object.
"""

from __future__ import annotations

import functools
import os

import numpy as np

from lamp_envs.checks import check_int
from lamp_envs.objects import ObjectInstance, ObjectLibrary, spawn_object
from lamp_envs.randomization import DEFAULT_LOOK, SURFACES, LookSampler, SceneLook, TextureBank
from lamp_envs.sim import yaw_quaternion
from lamp_envs.tasks.base import (
    Task,
    Waypoint,
    distance,
    far_from,
    pick_waypoints,
    sample_where,
)

LIFT_HEIGHT = 0.05
EVAL_REACH_SCALE = 0.515
SPAWN_LOW, SPAWN_HIGH = (-0.15, -0.2), (0.15, 0.2)
CLEARANCE = 0.12
LAYOUT_TRIES = 100  # whole layouts drawn before giving up
SETTLE_SUBSTEPS = 20
PARKING_X, PARKING_Y = 50.0, 50.0  # where out-of-play objects wait, far from everything


@functools.cache
def _library(classes: tuple[str, ...] | None, instances_per_class: int, shapenet_dir: str | None):
    """One library per process and configuration (building the meshes takes a moment)."""
    return ObjectLibrary(classes, instances_per_class, shapenet_dir)


class Pretrain(Task):
    name = "pretrain"
    env_id = "LampPretrain-v0"
    description = "pick up any object"
    instructions = ("pick up the object", "grasp an object", "lift something off the table")

    def __init__(
        self,
        sim,
        robot,
        room,
        n_objects: int = 3,
        object_classes: tuple[str, ...] | list[str] | None = None,
        instances_per_class: int = 6,
        shapenet_dir: str | os.PathLike | None = None,
        texture_dir: str | os.PathLike | None = None,
        n_environments: int = 96,
        default_look_probability: float = 0.2,
        randomize_textures: bool = True,
    ):
        check_int("n_objects", n_objects, 1, 6)
        if isinstance(object_classes, str):
            raise ValueError(f"object_classes must be a list of names, got {object_classes!r}")
        classes = None if object_classes is None else tuple(object_classes)
        self.library = _library(
            classes, instances_per_class, None if shapenet_dir is None else str(shapenet_dir)
        )
        if n_objects > self.library.size:  # here, not at the first reset
            raise ValueError(
                f"n_objects {n_objects} exceeds the object library's {self.library.size} "
                "instances: add classes or instances_per_class"
            )
        self.n_objects = n_objects
        self.looks = None
        if randomize_textures:
            bank = TextureBank(image_dir=texture_dir)
            self.looks = LookSampler(bank, n_environments, default_look_probability)
        self._pool: dict[str, int] = {}  # instance key -> its body, created once
        self._rest_height: dict[int, float] = {}
        self.objects: list[tuple[int, ObjectInstance]] = []
        self.environment, self.look = -1, DEFAULT_LOOK
        super().__init__(sim, robot, room)

    def build(self) -> None:
        """Nothing static: objects are spawned per episode (their shapes are cached)."""

    def _layout(self, rng: np.random.Generator) -> list[tuple[np.ndarray, float]]:
        """Each object's spot and yaw, the spots at least ``CLEARANCE`` apart; a layout with no
        room left for its next object is drawn again."""
        for _ in range(LAYOUT_TRIES):
            layout: list[tuple[np.ndarray, float]] = []
            while len(layout) < self.n_objects:
                clear = far_from([xy for xy, _ in layout], CLEARANCE)
                xy = sample_where(rng, SPAWN_LOW, SPAWN_HIGH, clear)
                if not clear(xy):
                    break
                layout.append((xy, rng.uniform(-np.pi, np.pi)))
            else:
                return layout
        raise RuntimeError(f"no layout of {self.n_objects} objects {CLEARANCE} m apart found")

    def reset(self, rng: np.random.Generator) -> None:
        if self.looks is not None:
            self.environment, self.look = self.looks.sample(rng)
            self.room.apply_look(self._texture_paths(self.look))
        for body, instance in self.objects:
            self._park(body, instance)
        self.objects = []
        instances = self.library.sample(rng, self.n_objects)
        for instance, (xy, yaw) in zip(instances, self._layout(rng), strict=True):
            body = self._take(instance)
            self.sim.set_frame_pose(body, (*xy, 0.002), yaw_quaternion(yaw))
            self.objects.append((body, instance))
        self.sim.settle(SETTLE_SUBSTEPS)
        for body, _ in self.objects:
            self.sim.sleep(body)
        self._rest_height = {body: self.sim.position(body)[2] for body, _ in self.objects}

    def _take(self, instance: ObjectInstance) -> int:
        """The instance's body, created on first use, visible and awake."""
        body = self._pool.get(instance.key)
        if body is None:
            body = spawn_object(self.sim.client_id, instance, (0, 0, 0), (0, 0, 0, 1), {})
            self._pool[instance.key] = body
        self.sim.set_colour(body, instance.rgba)
        self.sim.wake(body)
        return body

    def _park(self, body: int, instance: ObjectInstance) -> None:
        """Put a body out of play: far away (each its own spot), asleep and invisible."""
        spot = list(self._pool).index(instance.key)
        self.sim.set_pose(body, (PARKING_X + 0.5 * spot, PARKING_Y, 0.0))
        self.sim.sleep(body)
        self.sim.set_colour(body, (0, 0, 0, 0))

    def parked_bodies(self) -> tuple[int, ...]:
        active = {body for body, _ in self.objects}
        return tuple(body for body in self._pool.values() if body not in active)

    def _texture_paths(self, look: SceneLook) -> dict[str, str | None]:
        bank = self.looks.bank
        return {
            surface: None if index is None else bank.path(index)
            for surface in SURFACES
            for index in [getattr(look, surface)]
        }

    def lifted(self, body: int) -> bool:
        return self.sim.position(body)[2] > self._rest_height[body] + LIFT_HEIGHT

    def is_success(self) -> bool:
        return any(self.grasped(b) and self.lifted(b) for b, _ in self.objects)

    def reward_terms(self) -> dict[str, float]:
        return {}

    @staticmethod
    def reward() -> float:
        return 0.0  # pretraining's reward is the VLM's (and its evaluation, eval_reward)

    def eval_reward(self) -> float:
        tip = self.tip()
        return max(
            float(np.clip(1.0 - distance(self.sim.position(b), tip) / EVAL_REACH_SCALE, 0, 1))
            + 3.0 * self.grasped(b)
            for b, _ in self.objects
        )

    def info(self) -> dict:
        return {
            "objects": [instance.class_name for _, instance in self.objects],
            "object_keys": [instance.key for _, instance in self.objects],
            "environment": self.environment,
            "eval_reward": self.eval_reward(),
        }

    def grasp_point(self, body: int, instance: ObjectInstance) -> np.ndarray:
        """The instance's grasp point in the world, from the body's current pose."""
        return self.sim.world_point(body, instance.grasp_point, base_frame=True)

    def expert_plan(self) -> list[Waypoint]:
        """Pick up the object nearest to the gripper: above it, down, close, lift."""
        tip = self.tip()
        body, instance = min(
            self.objects, key=lambda o: distance(self.grasp_point(*o)[:2], tip[:2])
        )
        at = functools.partial(self.grasp_point, body, instance)
        lifted = lambda: at() * (1, 1, 0) + (0.0, 0.0, 0.2)  # noqa: E731
        return [
            *pick_waypoints(at),
            Waypoint(lifted, gripper_open=False, tolerance=0.02, wait=5),
        ]
