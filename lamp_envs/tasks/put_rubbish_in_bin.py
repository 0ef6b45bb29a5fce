"""Put rubbish in bin: pick up the crumpled paper ball and drop it into the open bin.

Layout: the rubbish (an off-white ball of paper, 5 cm across, 0.05 kg) uniform in x in
[-0.15, 0.15], y in [-0.2, 0.2]; the bin (a blue open box, 15 cm square outside, 8 cm tall, any
yaw) with its centre in x in [-0.2, 0.1], y in [-0.25, 0.25] (within easy reach of the arm) and
its footprint clear of where the open hand comes down on the rubbish; two red tomatoes (4 cm
balls, the distractors of RLBench's task) in the rubbish's rectangle, also clear of the hand,
outside the bin and at least 2 cm from the other items.
Grasp: physical; the expert closes the fingers on the ball's sides (friction holds it; rolling
friction keeps it from rolling off when touched).
Success: the rubbish's centre is inside the bin: within the inner walls (6.5 cm of the centre along
the bin's axes) and below the rim (8 cm).
Shaped reward: 4 if in the bin; otherwise not grasped exp(-d(rubbish, tip)); grasped
1 + lift + reach, with lift = exp(-d(rubbish, 20 cm above its start)), latched at 1 once above 0.9,
and reach = exp(-d(rubbish, 16 cm above the bin's centre)) counted only once lift is latched.
"""

from __future__ import annotations

import numpy as np

from lamp_envs.sim import yaw_quaternion
from lamp_envs.tasks.base import Task, Waypoint, distance, pick_waypoints, sample_where
from lamp_envs.tasks.parts import Part, Rgba, box

RUBBISH_RADIUS = 0.025
TOMATO_RADIUS = 0.02
GAP = 0.02  # between the balls
BIN_INNER = 0.065  # half width inside the walls
BIN_WALL = 0.005  # half thickness
BIN_RADIUS = (BIN_INNER + 2 * BIN_WALL) * np.sqrt(2)  # of the footprint, at any yaw
BIN_HEIGHT = 0.08
BIN_FLOOR = 0.005  # half thickness
LIFT_HEIGHT = 0.20
LIFT_LATCH = 0.9
DROP_HEIGHT = 0.16  # the tip's height over the bin when the expert lets go
LOW, HIGH = (-0.15, -0.2), (0.15, 0.2)
BIN_LOW, BIN_HIGH = (-0.2, -0.25), (0.1, 0.25)  # all within easy reach of the arm
HAND_HALF = (0.045, 0.115)  # the hand's xy footprint about the tip, with a margin


def bin_parts(wall: Rgba, floor: Rgba) -> list[Part]:
    """A floor and four walls around a square opening, the body frame at the floor's bottom.

    A darker floor shows the opening from the cameras.
    """
    wall_z = BIN_HEIGHT / 2
    side = BIN_INNER + BIN_WALL
    parts = [box((side + BIN_WALL, side + BIN_WALL, BIN_FLOOR), (0, 0, BIN_FLOOR), floor)]
    for sign in (-1, 1):
        parts.append(box((BIN_WALL, side + BIN_WALL, wall_z), (sign * side, 0, wall_z), wall))
        parts.append(box((BIN_INNER, BIN_WALL, wall_z), (0, sign * side, wall_z), wall))
    return parts


class PutRubbishInBin(Task):
    name = "put_rubbish_in_bin"
    env_id = "LampPutRubbishInBin-v0"
    description = "put the rubbish in the bin"
    instructions = (
        "put the rubbish in the bin",
        "throw the crumpled paper into the bin",
        "pick up the rubbish and drop it in the bin",
        "put the paper ball in the trash can",
    )

    def build(self) -> None:
        self.rubbish = self._ball(RUBBISH_RADIUS, (0.93, 0.93, 0.86, 1), mass=0.05)
        self.tomatoes = [self._ball(TOMATO_RADIUS, (0.85, 0.12, 0.08, 1), 0.08) for _ in range(2)]
        self.bin = self.sim.create_compound(bin_parts((0.15, 0.3, 0.65, 1), (0.05, 0.08, 0.2, 1)))
        self.lifted = False

    def _ball(self, radius: float, rgba: Rgba, mass: float) -> int:
        body = self.sim.create_sphere(radius, (0, 0, radius), rgba, mass=mass)
        self.sim.set_friction(body, rolling=0.002, spinning=0.002)
        return body

    def reset(self, rng: np.random.Generator) -> None:
        rubbish = rng.uniform(LOW, HIGH)

        def clear(xy: np.ndarray, radius: float) -> bool:
            """The open hand, wide across the fingers and low when grasping, misses the disc."""
            dx, dy = np.abs(xy - rubbish)
            return dx > HAND_HALF[0] + radius or dy > HAND_HALF[1] + radius

        bin_xy = sample_where(rng, BIN_LOW, BIN_HIGH, lambda xy: clear(xy, BIN_RADIUS))
        yaw = rng.uniform(-np.pi, np.pi)
        self.sim.set_pose(self.rubbish, (*rubbish, RUBBISH_RADIUS))
        self.sim.set_pose(self.bin, (*bin_xy, 0.0), yaw_quaternion(yaw))
        placed = [rubbish]
        for tomato in self.tomatoes:
            xy = sample_where(
                rng,
                LOW,
                HIGH,
                lambda xy: (
                    clear(xy, TOMATO_RADIUS)
                    and distance(xy, bin_xy) > BIN_RADIUS + TOMATO_RADIUS
                    and min(distance(xy, other) for other in placed)
                    > RUBBISH_RADIUS + TOMATO_RADIUS + GAP
                ),
            )
            self.sim.set_pose(tomato, (*xy, TOMATO_RADIUS))
            placed.append(xy)
        self.lift_goal = np.array([*rubbish, RUBBISH_RADIUS + LIFT_HEIGHT])
        self.drop_point = np.array([*bin_xy, DROP_HEIGHT])
        self.lifted = False

    def rubbish_position(self) -> np.ndarray:
        return self.sim.position(self.rubbish)

    def in_bin(self) -> bool:
        x, y, z = self.sim.local_point(self.bin, self.rubbish_position())
        return max(abs(x), abs(y)) < BIN_INNER and z < BIN_HEIGHT

    def is_success(self) -> bool:
        return self.in_bin()

    def reward_terms(self) -> dict[str, float]:
        """RLBench's stages; reading them also latches the lift stage (read every step)."""
        rubbish = self.rubbish_position()
        terms = {"in_bin": float(self.in_bin()), "grasped": float(self.grasped(self.rubbish)),
                 "tip_to_rubbish": distance(rubbish, self.tip()),
                 "rubbish_to_lift": distance(rubbish, self.lift_goal),
                 "rubbish_to_drop": distance(rubbish, self.drop_point)}  # fmt: skip
        if not terms["in_bin"] and terms["grasped"]:
            self.lifted = self.lifted or np.exp(-terms["rubbish_to_lift"]) > LIFT_LATCH
        return {**terms, "lifted": float(self.lifted)}

    @staticmethod
    def reward(
        in_bin: float,
        grasped: float,
        tip_to_rubbish: float,
        rubbish_to_lift: float,
        rubbish_to_drop: float,
        lifted: float,
    ) -> float:
        if in_bin:
            return 4.0
        if not grasped:
            return float(np.exp(-tip_to_rubbish))
        if not lifted:
            return 1.0 + float(np.exp(-rubbish_to_lift))
        return 2.0 + float(np.exp(-rubbish_to_drop))

    def expert_plan(self) -> list[Waypoint]:
        return [
            *pick_waypoints(self.rubbish_position),
            Waypoint(self.lift_goal, gripper_open=False, tolerance=0.02),
            Waypoint(self.drop_point, gripper_open=False, tolerance=0.015),
            Waypoint(self.drop_point, gripper_open=True, tolerance=0.05, wait=10),
        ]
