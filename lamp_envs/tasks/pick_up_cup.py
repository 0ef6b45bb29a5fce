"""Pick up cup: grasp the red cup and lift it out of its start volume; a blue cup is a distractor.

Layout: two cups (5.6 cm across, 8 cm tall, with a handle) upright on the table; the red target
uniform in x in [-0.15, 0.12], y in [-0.2, 0.2], the blue distractor in the same rectangle at
least 12 cm away (centres). Each handle points within 45 degrees of +x or -x (random side), so it
stays out of the fingers, which close along world y.
Grasp: physical; the expert closes the fingers across the cup's wall 2 cm below the rim.
Success: the red cup is grasped and its grasp point is more than 8 cm above its rest height.
Shaped reward: not grasped exp(-d(grasp point, tip)); grasped 1 + exp(-d(grasp point, goal)),
with the goal 12 cm above the grasp point's rest position.
"""

from __future__ import annotations

import numpy as np

from lamp_envs.sim import yaw_quaternion
from lamp_envs.tasks.lifting import LiftOutTask, side_yaw
from lamp_envs.tasks.parts import Part, Rgba, box, cylinder

CUP_RADIUS = 0.028
CUP_HEIGHT = 0.08
CUP_MASS = 0.1
RED: Rgba = (0.85, 0.1, 0.1, 1.0)
BLUE: Rgba = (0.15, 0.3, 0.85, 1.0)
LOW, HIGH = (-0.15, -0.2), (0.12, 0.2)
CLEARANCE = 0.12


def cup_parts(rgba: Rgba) -> list[Part]:
    """A cylinder with a darker mouth on top and a handle on +x (frame at the cup's centre)."""
    half = CUP_HEIGHT / 2
    mouth = tuple(0.45 * c for c in rgba[:3]) + (1.0,)
    outer = CUP_RADIUS + 0.014
    return [
        cylinder(CUP_RADIUS, CUP_HEIGHT, (0, 0, 0), rgba),
        cylinder(CUP_RADIUS - 0.004, 0.002, (0, 0, half), mouth, collide=False),
        box((0.004, 0.005, 0.022), (outer, 0, -0.002), rgba),
        box((0.009, 0.005, 0.004), (outer - 0.008, 0, 0.022), rgba),
        box((0.009, 0.005, 0.004), (outer - 0.008, 0, -0.022), rgba),
    ]


class PickUpCup(LiftOutTask):
    name = "pick_up_cup"
    env_id = "LampPickUpCup-v0"
    description = "pick up the red cup"
    instructions = (
        "pick up the red cup",
        "grasp the red cup and lift it",
        "lift the red cup off the table",
        "take the red mug, not the blue one",
    )
    grip_offset = (0.0, 0.0, CUP_HEIGHT / 2 - 0.02)
    goal_lift = 0.12
    success_lift = 0.08

    def build(self) -> None:
        self.item = self.sim.create_compound(cup_parts(RED), mass=CUP_MASS)
        self.distractor = self.sim.create_compound(cup_parts(BLUE), mass=CUP_MASS)

    def reset(self, rng: np.random.Generator) -> None:
        xy = rng.uniform(LOW, HIGH)
        self.place_item((*xy, CUP_HEIGHT / 2), side_yaw(rng))
        other = self.sample_xy(rng, LOW, HIGH, avoid=[xy], clearance=CLEARANCE)
        orientation = yaw_quaternion(side_yaw(rng))
        self.sim.set_pose(self.distractor, (*other, CUP_HEIGHT / 2), orientation)
