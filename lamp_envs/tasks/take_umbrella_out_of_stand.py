"""Take umbrella out of stand: grasp the umbrella's handle and pull it out of the umbrella stand.

Layout: a static square stand (7.2 cm inner width, rim 11 cm above the table) centred uniform in
x in [-0.15, 0.12], y in [-0.2, 0.2]; the umbrella (21 cm tall, shortened to fit under the
workspace top: a folded canopy, a shaft and a 2.5 cm thick grip with a crook, 0.1 kg) stands in
it on the stand's floor, its crook within 45 degrees of +x or -x (out of the fingers' way).
Grasp: physical; the expert closes the fingers across the grip, about 19 cm above the table.
Success: the umbrella's lowest point (its bounding box) is more than 1 cm above the stand's rim,
i.e. it is out of the stand volume (RLBench's detector; no grasp required).
Shaped reward: not grasped exp(-d(grip, tip)); grasped 1 + exp(-d(grip, goal)), with the goal
15 cm above the grip's rest position (above the stand).
"""

from __future__ import annotations

import numpy as np

from lamp_envs.tasks.lifting import LiftOutTask, side_yaw
from lamp_envs.tasks.parts import Part, box, cylinder, ring

STAND_INNER = 0.036  # inner half-width
STAND_WALL = 0.006
STAND_HEIGHT = 0.11  # the rim
STAND_FLOOR = 0.006
CANOPY_RADIUS = 0.02
CANOPY_LENGTH = 0.145  # folded, from 1.5 cm above the bottom to just under the grip
UMBRELLA_LENGTH = 0.21  # bottom to top of the grip
UMBRELLA_MASS = 0.1
GRIP_RADIUS = 0.0125
GRIP_LENGTH = 0.045
RIM_MARGIN = 0.01
STAND_GREEN = (0.15, 0.40, 0.25, 1.0)
CANOPY_BLUE = (0.10, 0.15, 0.55, 1.0)
SHAFT_GREY = (0.70, 0.70, 0.72, 1.0)
HANDLE_BROWN = (0.16, 0.09, 0.05, 1.0)  # dark, to stand out on the wooden table


def umbrella_parts() -> list[Part]:
    """Canopy, shaft, grip and crook along z, the frame at half the length (about the centre)."""
    half = UMBRELLA_LENGTH / 2
    grip_z = half - GRIP_LENGTH / 2
    shaft_length = UMBRELLA_LENGTH - GRIP_LENGTH
    crook_x = GRIP_RADIUS + 0.01
    canopy_z = -half + 0.015 + CANOPY_LENGTH / 2
    return [
        cylinder(0.005, shaft_length, (0, 0, -half + shaft_length / 2), SHAFT_GREY),
        cylinder(CANOPY_RADIUS, CANOPY_LENGTH, (0, 0, canopy_z), CANOPY_BLUE),
        cylinder(GRIP_RADIUS, GRIP_LENGTH, (0, 0, grip_z), HANDLE_BROWN),
        box((crook_x / 2 + 0.004, 0.006, 0.005), (crook_x / 2, 0, half - 0.005), HANDLE_BROWN),
        box((0.004, 0.006, 0.012), (crook_x, 0, half - 0.012), HANDLE_BROWN),
    ]


class TakeUmbrellaOutOfStand(LiftOutTask):
    name = "take_umbrella_out_of_umbrella_stand"
    env_id = "LampTakeUmbrellaOutOfStand-v0"
    description = "take the umbrella out of the umbrella stand"
    instructions = (
        "take the umbrella out of the umbrella stand",
        "pull the umbrella out of the stand",
        "grasp the umbrella by its handle and lift it out",
        "remove the umbrella from the umbrella stand",
    )
    grip_offset = (0.0, 0.0, UMBRELLA_LENGTH / 2 - GRIP_LENGTH / 2 - 0.005)
    goal_lift = 0.15

    def build(self) -> None:
        parts = ring(STAND_INNER, STAND_WALL, STAND_HEIGHT, 0.0, 4, STAND_GREEN)
        floor_half = STAND_INNER + STAND_WALL
        parts.append(
            box((floor_half, floor_half, STAND_FLOOR / 2), (0, 0, STAND_FLOOR / 2), STAND_GREEN)
        )
        self.stand = self.sim.create_compound(parts, friction=0.3)
        self.item = self.sim.create_compound(umbrella_parts(), mass=UMBRELLA_MASS)

    def reset(self, rng: np.random.Generator) -> None:
        xy = rng.uniform((-0.15, -0.2), (0.12, 0.2))
        self.sim.set_pose(self.stand, (*xy, 0.0))
        self.place_item((*xy, STAND_FLOOR + UMBRELLA_LENGTH / 2), side_yaw(rng))

    def lowest_point(self) -> float:
        return self.sim.lowest_point(self.item)

    def is_success(self) -> bool:
        return self.lowest_point() > STAND_HEIGHT + RIM_MARGIN
