"""Reach target: move the gripper tip into a red sphere floating above the table.

Layout: the target centre is uniform in x in [-0.15, 0.15], y in [-0.2, 0.2], z in [0.05, 0.25].
Success: the tip is within 3 cm of the centre (the sphere's radius is 2.5 cm; RLBench's detector is
about the sphere). Shaped reward: -d(target, tip).
"""

from __future__ import annotations

import numpy as np

from lamp_envs.tasks.base import Task, Waypoint, distance

RADIUS = 0.025
SUCCESS_DISTANCE = 0.03


class ReachTarget(Task):
    name = "reach_target"
    env_id = "LampReachTarget-v0"
    description = "reach the red target"
    instructions = (
        "reach the red target",
        "touch the red ball with the gripper",
        "move the gripper to the red sphere",
        "go to the red target",
    )

    def build(self) -> None:
        self.target = self.sim.create_sphere(RADIUS, (0, 0, 0.1), (0.9, 0.1, 0.1, 1), collide=False)

    def reset(self, rng: np.random.Generator) -> None:
        self.goal = rng.uniform((-0.15, -0.2, 0.05), (0.15, 0.2, 0.25))
        self.sim.set_pose(self.target, self.goal)

    def is_success(self) -> bool:
        return distance(self.tip(), self.goal) < SUCCESS_DISTANCE

    def reward_terms(self) -> dict[str, float]:
        return {"tip_to_target": distance(self.tip(), self.goal)}

    @staticmethod
    def reward(tip_to_target: float) -> float:
        return -tip_to_target

    def expert_plan(self) -> list[Waypoint]:
        return [Waypoint(self.goal, gripper_open=True, tolerance=0.01, wait=3)]
