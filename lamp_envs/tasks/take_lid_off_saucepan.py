"""Take lid off saucepan: grasp the knob of the lid and lift the lid off the pan.

Layout: a static saucepan (16 cm across, 6 cm tall walls, a 11 cm handle) centred uniform in
x in [-0.12, 0.08], y in [-0.15, 0.15], its handle at any yaw; the lid (a 17 cm disk, 0.15 kg)
rests on the rim with a 3 cm black knob on top.
Grasp: physical; the expert closes the fingers across the knob.
Success: the lid is grasped and its knob is more than 10 cm above its rest height.
Shaped reward: not grasped exp(-d(knob, tip)); grasped 1 + exp(-d(knob, goal)), with the goal
14 cm above the knob's rest position (above the pan).
"""

from __future__ import annotations

import numpy as np

from lamp_envs.sim import yaw_quaternion
from lamp_envs.tasks.lifting import LiftOutTask
from lamp_envs.tasks.parts import box, cylinder, ring

PAN_INNER = 0.075  # inner apothem of the 12-sided wall
PAN_WALL = 0.006
PAN_HEIGHT = 0.06
PAN_SIDES = 12
HANDLE_LENGTH = 0.11
LID_RADIUS = 0.085
LID_THICKNESS = 0.008
LID_MASS = 0.15
KNOB_RADIUS = 0.015
KNOB_HEIGHT = 0.03
ENAMEL = (0.16, 0.30, 0.48, 1.0)  # a blue pan, so the grey lid stands out
LID_GREY = (0.75, 0.76, 0.80, 1.0)
BLACK = (0.08, 0.08, 0.08, 1.0)


class TakeLidOffSaucepan(LiftOutTask):
    name = "take_lid_off_saucepan"
    env_id = "LampTakeLidOffSaucepan-v0"
    description = "take the lid off the saucepan"
    instructions = (
        "take the lid off the saucepan",
        "lift the lid off the pan",
        "grasp the knob and remove the saucepan's lid",
        "uncover the saucepan",
    )
    # The fingertips end 1 cm below the tip: grasping 2 cm above the lid keeps them off it.
    grip_offset = (0.0, 0.0, LID_THICKNESS / 2 + 0.02)
    goal_lift = 0.14
    success_lift = 0.10

    def build(self) -> None:
        outer = PAN_INNER + PAN_WALL
        parts = ring(PAN_INNER, PAN_WALL, PAN_HEIGHT, 0.0, PAN_SIDES, ENAMEL)
        parts.append(cylinder(outer, PAN_WALL, (0, 0, PAN_WALL / 2), ENAMEL))
        handle_half = (HANDLE_LENGTH / 2, 0.012, 0.006)
        parts.append(box(handle_half, (outer + HANDLE_LENGTH / 2, 0, PAN_HEIGHT - 0.012), BLACK))
        self.pan = self.sim.create_compound(parts)
        knob_z = LID_THICKNESS / 2 + KNOB_HEIGHT / 2
        lid = [
            cylinder(LID_RADIUS, LID_THICKNESS, (0, 0, 0), LID_GREY),
            cylinder(KNOB_RADIUS, KNOB_HEIGHT, (0, 0, knob_z), BLACK),
        ]
        self.item = self.sim.create_compound(lid, mass=LID_MASS)

    def reset(self, rng: np.random.Generator) -> None:
        xy = rng.uniform((-0.12, -0.15), (0.08, 0.15))
        orientation = yaw_quaternion(rng.uniform(-np.pi, np.pi))
        self.sim.set_pose(self.pan, (*xy, 0.0), orientation)
        self.place_item((*xy, PAN_HEIGHT + LID_THICKNESS / 2))
