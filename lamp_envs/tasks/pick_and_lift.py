"""Pick and lift: grasp the red block and lift it into the green goal zone above the table.

Layout: a 4 cm red cube uniform in x in [-0.15, 0.15], y in [-0.2, 0.2], any yaw; the goal (a
green ghost sphere, no collision) 0.15-0.25 m above a second random point.
Grasp: physical; the expert closes the fingers on the cube's sides (friction holds it).
Success: the cube is grasped and within 5 cm of the goal (the lift volume).
Shaped reward: not grasped exp(-d(block, tip)); grasped 1 + exp(-d(block, goal)).
"""

from __future__ import annotations

import numpy as np

from lamp_envs.sim import yaw_quaternion
from lamp_envs.tasks.base import Task, Waypoint, distance, pick_waypoints, staged_reward

HALF = 0.02
SUCCESS_DISTANCE = 0.05


class PickAndLift(Task):
    name = "pick_and_lift"
    env_id = "LampPickAndLift-v0"
    description = "pick up the red block and lift it up to the target"
    instructions = (
        "pick up the red block and lift it up to the target",
        "grasp the red cube and raise it to the green ball",
        "lift the red block",
        "pick up the red cube",
    )

    def build(self) -> None:
        self.block = self.sim.create_box((HALF,) * 3, (0, 0, HALF), (0.85, 0.1, 0.1, 1), mass=0.1)
        self.target = self.sim.create_sphere(0.02, (0, 0, 0.2), (0.1, 0.8, 0.2, 0.5), collide=False)

    def reset(self, rng: np.random.Generator) -> None:
        xy = rng.uniform((-0.15, -0.2), (0.15, 0.2))
        yaw = rng.uniform(-np.pi, np.pi)
        self.sim.set_pose(self.block, (*xy, HALF), yaw_quaternion(yaw))
        goal_xy = self.sample_xy(rng, (-0.15, -0.2), (0.15, 0.2))
        self.goal = np.array([*goal_xy, rng.uniform(0.15, 0.25)])
        self.sim.set_pose(self.target, self.goal)

    def block_position(self) -> np.ndarray:
        return self.sim.position(self.block)

    def is_success(self) -> bool:
        grasped = self.grasped(self.block)
        return grasped and distance(self.block_position(), self.goal) < SUCCESS_DISTANCE

    def reward_terms(self) -> dict[str, float]:
        block = self.block_position()
        return {"grasped": float(self.grasped(self.block)),
                "tip_to_block": distance(block, self.tip()),
                "block_to_goal": distance(block, self.goal)}  # fmt: skip

    @staticmethod
    def reward(grasped: float, tip_to_block: float, block_to_goal: float) -> float:
        return staged_reward(bool(grasped), tip_to_block, block_to_goal)

    def expert_plan(self) -> list[Waypoint]:
        return [
            *pick_waypoints(self.block_position),
            Waypoint(self.goal, gripper_open=False, tolerance=0.015, wait=5),
        ]
