"""What the lift-out tasks share (cup, saucepan lid, umbrella): grasp a body at a point, lift it."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from lamp_envs.sim import Vec3, yaw_quaternion
from lamp_envs.tasks.base import Task, Waypoint, distance, pick_waypoints, staged_reward


def side_yaw(rng: np.random.Generator) -> float:
    """A yaw that points a body's +x feature (a handle) within 45 degrees of +x or -x.

    The fingers close along world y, so such a feature never sits between them.
    """
    return float(rng.uniform(-np.pi / 4, np.pi / 4) + np.pi * rng.integers(2))


class LiftOutTask(Task):
    """Grasp ``item`` at a point fixed in its frame and lift it out of where it starts.

    The grasp point is where the expert closes the fingers and what the shaped reward reaches
    for; the goal is ``goal_lift`` above its rest position. Subclasses build ``item`` and call
    :meth:`place_item` in ``reset``.
    """

    grip_offset: ClassVar[Vec3]  # the grasp point in the item's frame
    goal_lift: ClassVar[float]  # the goal's height above the grasp point's rest position
    success_lift: ClassVar[float] = 0.0  # success: grasped and lifted by more than this
    approach: ClassVar[float] = 0.08  # the expert comes down from this far above the grasp point
    item: int

    def place_item(self, position: Vec3, yaw: float = 0.0) -> None:
        self.sim.set_pose(self.item, position, yaw_quaternion(yaw))
        self.rest = self.grip_point()
        self.goal = self.rest + (0.0, 0.0, self.goal_lift)

    def grip_point(self) -> np.ndarray:
        return self.sim.world_point(self.item, self.grip_offset)

    def lifted(self) -> float:
        return float(self.grip_point()[2] - self.rest[2])

    def is_success(self) -> bool:
        return self.grasped(self.item) and self.lifted() > self.success_lift

    def reward_terms(self) -> dict[str, float]:
        grip = self.grip_point()
        return {"grasped": float(self.grasped(self.item)),
                "tip_to_item": distance(grip, self.tip()),
                "item_to_goal": distance(grip, self.goal)}  # fmt: skip

    @staticmethod
    def reward(grasped: float, tip_to_item: float, item_to_goal: float) -> float:
        return staged_reward(bool(grasped), tip_to_item, item_to_goal)

    def expert_plan(self) -> list[Waypoint]:
        return [
            *pick_waypoints(self.grip_point, self.approach),
            Waypoint(self.goal, gripper_open=False, tolerance=0.015, wait=5),
        ]
