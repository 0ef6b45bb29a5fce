"""Phone on base: pick up the phone handset and put it down on its base.

Layout: the handset (a dark 9 x 4.4 x 2.4 cm box with a light screen, 0.1 kg) and the base (a white
15 x 9 cm pad, 1.6 cm thick, with a green slot area between two grey end stops) are placed with
their centres uniform in x in [-0.15, 0.15], y in [-0.2, 0.2], at least 17 cm apart, each with a
yaw in [-0.2, 0.2] rad (the gripper cannot turn, so the handset stays about aligned with the slot
and 4.4-5.3 cm wide across the fingers).
Grasp: physical; the expert closes the fingers on the handset's long sides (friction holds it).
Success: the handset rests on the base and is released: its centre lies within 3 cm (along the
slot) and 2 cm (across) of the slot centre, in the base's frame, its bottom at most 1 cm above the
pad, and it is not grasped.
Shaped reward: 4 if on the base and released, 3 if on the base but grasped; otherwise not grasped
exp(-d(phone, tip)), grasped 1 + exp(-d(phone, resting point on the base)).

This module also holds the small helpers the other pick-and-place tasks share: compound bodies
built from boxes, world-to-body coordinates, and the expert's pick-up waypoints.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from lamp_envs.sim import Simulator, Vec3
from lamp_envs.tasks.base import Task, Waypoint, distance, staged_reward

Rgba = tuple[float, float, float, float]


@dataclass(frozen=True)
class BoxPart:
    """One box of a compound body: half extents, centre in the body frame, colour."""

    half: Vec3
    offset: Vec3
    rgba: Rgba
    collide: bool = True


def compound_shapes(sim: Simulator, parts: Sequence[BoxPart]) -> tuple[int, int]:
    """A collision and a visual shape made of boxes, for ``createMultiBody`` bases or links.

    One body with several shapes keeps pybullet's tables and the contact queries small, where a
    body per box would not.
    """
    bullet = sim.bullet
    solid = [part for part in parts if part.collide]
    collision = bullet.createCollisionShapeArray(
        [bullet.GEOM_BOX] * len(solid),
        halfExtents=[part.half for part in solid],
        collisionFramePositions=[part.offset for part in solid],
    )
    visual = bullet.createVisualShapeArray(
        [bullet.GEOM_BOX] * len(parts),
        halfExtents=[part.half for part in parts],
        visualFramePositions=[part.offset for part in parts],
        rgbaColors=[part.rgba for part in parts],
    )
    return collision, visual


def create_compound(
    sim: Simulator, parts: Sequence[BoxPart], mass: float = 0.0, friction: float = 1.0
) -> int:
    """A rigid body made of boxes (fixed when ``mass`` is 0), placed later with ``set_pose``."""
    collision, visual = compound_shapes(sim, parts)
    body = sim.bullet.createMultiBody(
        baseMass=mass, baseCollisionShapeIndex=collision, baseVisualShapeIndex=visual
    )
    sim.bullet.changeDynamics(body, -1, lateralFriction=friction)
    return body


def yaw_quaternion(sim: Simulator, yaw: float) -> tuple[float, float, float, float]:
    return sim.bullet.getQuaternionFromEuler((0.0, 0.0, yaw))


def local_point(sim: Simulator, body: int, point: np.ndarray) -> np.ndarray:
    """``point`` (world frame) in the frame of ``body``'s base."""
    position, orientation = sim.bullet.getBasePositionAndOrientation(body)
    inverse = sim.bullet.invertTransform(position, orientation)
    return np.array(sim.bullet.multiplyTransforms(*inverse, point, (0, 0, 0, 1))[0])


def pick_waypoints(
    grasp_point: Callable[[], np.ndarray], approach: float = 0.08, wait: int = 6
) -> list[Waypoint]:
    """Come down on the object from above with the fingers open, then close them on it."""
    above = lambda: grasp_point() + (0.0, 0.0, approach)  # noqa: E731
    return [
        Waypoint(above, gripper_open=True, tolerance=0.015),
        Waypoint(grasp_point, gripper_open=True, tolerance=0.008),
        Waypoint(grasp_point, gripper_open=False, tolerance=0.05, wait=wait),
    ]


PHONE_HALF = (0.045, 0.022, 0.012)
PAD_HALF = (0.075, 0.045, 0.008)
STOP_HALF = (0.006, 0.035, 0.008)
SLOT_HALF = (0.056, 0.035)  # the green area between the end stops
ON_BASE_XY = (0.03, 0.02)  # how far the handset's centre may be from the slot centre
ON_BASE_HEIGHT = 0.01  # how far its bottom may float above the pad
YAW = 0.2
CARRY_HEIGHT = 0.10  # above the resting point, to clear the end stops


class PhoneOnBase(Task):
    name = "phone_on_base"
    env_id = "LampPhoneOnBase-v0"
    description = "put the phone on the base"
    instructions = (
        "put the phone on the base",
        "place the phone on its stand",
        "pick up the phone and put it back on the base",
        "hang up the phone on the base",
    )

    def build(self) -> None:
        px, py, pz = PHONE_HALF
        self.phone = create_compound(
            self.sim,
            [
                BoxPart(PHONE_HALF, (0, 0, 0), (0.12, 0.12, 0.16, 1)),
                BoxPart((px * 0.75, py * 0.8, 0.001), (0.005, 0, pz), (0.55, 0.8, 0.95, 1), False),
            ],
            mass=0.1,
        )
        stop_x = SLOT_HALF[0] + STOP_HALF[0]
        stop_z = 2 * PAD_HALF[2] + STOP_HALF[2]
        stop_colour = (0.45, 0.45, 0.5, 1)
        self.base = create_compound(
            self.sim,
            [
                BoxPart(PAD_HALF, (0, 0, PAD_HALF[2]), (0.92, 0.92, 0.9, 1)),
                BoxPart((*SLOT_HALF, 0.001), (0, 0, 2 * PAD_HALF[2]), (0.2, 0.75, 0.3, 1), False),
                BoxPart(STOP_HALF, (stop_x, 0, stop_z), stop_colour),
                BoxPart(STOP_HALF, (-stop_x, 0, stop_z), stop_colour),
            ],
        )

    def reset(self, rng: np.random.Generator) -> None:
        base_xy = rng.uniform((-0.15, -0.2), (0.15, 0.2))
        phone_xy = self.sample_xy(rng, (-0.15, -0.2), (0.15, 0.2), [base_xy], clearance=0.17)
        base_yaw, yaw = rng.uniform(-YAW, YAW, size=2)
        self.sim.set_pose(self.base, (*base_xy, 0.0), yaw_quaternion(self.sim, base_yaw))
        self.sim.set_pose(self.phone, (*phone_xy, PHONE_HALF[2]), yaw_quaternion(self.sim, yaw))
        self.rest = np.array([*base_xy, 2 * PAD_HALF[2] + PHONE_HALF[2]])

    def phone_position(self) -> np.ndarray:
        return self.sim.position(self.phone)

    def on_base(self) -> bool:
        x, y, z = local_point(self.sim, self.base, self.phone_position())
        height = z - PHONE_HALF[2] - 2 * PAD_HALF[2]
        return abs(x) < ON_BASE_XY[0] and abs(y) < ON_BASE_XY[1] and height < ON_BASE_HEIGHT

    def is_success(self) -> bool:
        return self.on_base() and not self.grasped(self.phone)

    def shaped_reward(self) -> float:
        grasped = self.grasped(self.phone)
        if self.on_base():
            return 3.0 if grasped else 4.0
        phone = self.phone_position()
        return staged_reward(grasped, distance(phone, self.tip()), distance(phone, self.rest))

    def expert_plan(self) -> list[Waypoint]:
        above_rest = self.rest + (0.0, 0.0, CARRY_HEIGHT)
        place = self.rest + (0.0, 0.0, 0.004)
        return [
            *pick_waypoints(self.phone_position),
            Waypoint(self.phone_position() + (0, 0, CARRY_HEIGHT), False, tolerance=0.03),
            Waypoint(above_rest, gripper_open=False, tolerance=0.015),
            Waypoint(place, gripper_open=False, tolerance=0.008, wait=2),
            Waypoint(place, gripper_open=True, tolerance=0.05, wait=6),
            Waypoint(above_rest, gripper_open=True, tolerance=0.02),
        ]
