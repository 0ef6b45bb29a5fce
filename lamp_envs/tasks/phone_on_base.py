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
"""

from __future__ import annotations

import numpy as np

from lamp_envs.sim import yaw_quaternion
from lamp_envs.tasks.base import Task, Waypoint, distance, pick_waypoints, staged_reward
from lamp_envs.tasks.parts import box

SCREEN = (0.55, 0.8, 0.95, 1.0)
SLOT_GREEN = (0.2, 0.75, 0.3, 1.0)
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
        self.phone = self.sim.create_compound(
            [
                box(PHONE_HALF, (0, 0, 0), (0.12, 0.12, 0.16, 1)),
                box((px * 0.75, py * 0.8, 0.001), (0.005, 0, pz), SCREEN, collide=False),
            ],
            mass=0.1,
        )
        stop_x = SLOT_HALF[0] + STOP_HALF[0]
        stop_z = 2 * PAD_HALF[2] + STOP_HALF[2]
        stop_colour = (0.45, 0.45, 0.5, 1)
        self.base = self.sim.create_compound(
            [
                box(PAD_HALF, (0, 0, PAD_HALF[2]), (0.92, 0.92, 0.9, 1)),
                box((*SLOT_HALF, 0.001), (0, 0, 2 * PAD_HALF[2]), SLOT_GREEN, collide=False),
                box(STOP_HALF, (stop_x, 0, stop_z), stop_colour),
                box(STOP_HALF, (-stop_x, 0, stop_z), stop_colour),
            ]
        )

    def reset(self, rng: np.random.Generator) -> None:
        base_xy = rng.uniform((-0.15, -0.2), (0.15, 0.2))
        phone_xy = self.sample_xy(rng, (-0.15, -0.2), (0.15, 0.2), [base_xy], clearance=0.17)
        base_yaw, yaw = rng.uniform(-YAW, YAW, size=2)
        self.sim.set_pose(self.base, (*base_xy, 0.0), yaw_quaternion(base_yaw))
        self.sim.set_pose(self.phone, (*phone_xy, PHONE_HALF[2]), yaw_quaternion(yaw))
        self.rest = np.array([*base_xy, 2 * PAD_HALF[2] + PHONE_HALF[2]])

    def phone_position(self) -> np.ndarray:
        return self.sim.position(self.phone)

    def on_base(self) -> bool:
        x, y, z = self.sim.local_point(self.base, self.phone_position())
        height = z - PHONE_HALF[2] - 2 * PAD_HALF[2]
        return abs(x) < ON_BASE_XY[0] and abs(y) < ON_BASE_XY[1] and height < ON_BASE_HEIGHT

    def is_success(self) -> bool:
        return self.on_base() and not self.grasped(self.phone)

    def reward_terms(self) -> dict[str, float]:
        phone = self.phone_position()
        return {"on_base": float(self.on_base()), "grasped": float(self.grasped(self.phone)),
                "tip_to_phone": distance(phone, self.tip()),
                "phone_to_base": distance(phone, self.rest)}  # fmt: skip

    @staticmethod
    def reward(on_base: float, grasped: float, tip_to_phone: float, phone_to_base: float) -> float:
        if on_base:
            return 3.0 if grasped else 4.0
        return staged_reward(bool(grasped), tip_to_phone, phone_to_base)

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
