"""Push button: press the red button on its base down with the gripper.

Layout: a grey 10 x 10 cm base, 2.4 cm tall, with a red button (6 cm across) sticking out 1.2 cm
above it; the base centre is uniform in x in [-0.15, 0.15], y in [-0.2, 0.2], yaw in
[-pi/4, pi/4].
Mechanism: the button is the one link of a fixed-base multibody on a vertical prismatic joint with
12 mm of travel (at the bottom it is flush with the base). A joint motor in position control
towards 0 with a 3 N force limit acts as the spring that pops it back up; the closed gripper
pushes through it easily.
Grasp: none; the expert closes the fingers and pushes the button with the fingertips.
Success: the button is depressed by more than 3 mm.
Shaped reward: -d(button top, tip) + 10 * min(dq - 0.003, 0), dq the depression in metres.
"""

from __future__ import annotations

import numpy as np

from lamp_envs.sim import yaw_quaternion
from lamp_envs.tasks.base import Task, Waypoint, distance
from lamp_envs.tasks.parts import box, cylinder

BASE_HALF = (0.05, 0.05, 0.012)
BUTTON_RADIUS = 0.03
BUTTON_HALF_HEIGHT = 0.01
TRAVEL = 0.012  # also how far the button sticks out above the base
SPRING_FORCE = 3.0
BUTTON_MASS = 0.02
SUCCESS_DEPRESSION = 0.003
PUSH_DEPTH = 0.007  # how far below the button's rest top the expert aims the fingertips
FINGERTIP_BELOW_TIP = 0.009  # the closed fingertips reach this far below the tip point
BUTTON_JOINT = 0  # the slider's one joint


class PushButton(Task):
    name = "push_button"
    env_id = "LampPushButton-v0"
    description = "push the red button"
    instructions = (
        "push the red button",
        "press the button",
        "push down the red button on the grey base",
        "press the red button with the gripper",
    )

    def build(self) -> None:
        base_top = 2 * BASE_HALF[2]
        collar = box((0.037, 0.037, 0.001), (0, 0, base_top), (0.15, 0.15, 0.15, 1), collide=False)
        base = [box(BASE_HALF, (0, 0, BASE_HALF[2]), (0.55, 0.55, 0.58, 1)), collar]
        button = cylinder(BUTTON_RADIUS, 2 * BUTTON_HALF_HEIGHT, (0, 0, 0), (0.9, 0.08, 0.08, 1))
        self.rest_top_height = base_top + TRAVEL
        self.body = self.sim.create_slider(
            base, button, self.rest_top_height - BUTTON_HALF_HEIGHT, TRAVEL, BUTTON_MASS,
            SPRING_FORCE,
        )  # fmt: skip

    def reset(self, rng: np.random.Generator) -> None:
        xy = rng.uniform((-0.15, -0.2), (0.15, 0.2))
        yaw = rng.uniform(-np.pi / 4, np.pi / 4)
        self.sim.set_pose(self.body, (*xy, 0.0), yaw_quaternion(yaw))
        self.sim.reset_joint(self.body, BUTTON_JOINT, 0.0)
        self.rest_top = np.array([*xy, self.rest_top_height])

    def depression(self) -> float:
        """How far the button is pushed in, in metres (0 at rest)."""
        return -self.sim.joint_position(self.body, BUTTON_JOINT)

    def button_top(self) -> np.ndarray:
        return self.rest_top - (0.0, 0.0, self.depression())

    def is_success(self) -> bool:
        return self.depression() > SUCCESS_DEPRESSION

    def reward_terms(self) -> dict[str, float]:
        return {"tip_to_button": distance(self.button_top(), self.tip()),
                "depression": self.depression()}  # fmt: skip

    @staticmethod
    def reward(tip_to_button: float, depression: float) -> float:
        return -tip_to_button + 10.0 * min(depression - SUCCESS_DEPRESSION, 0.0)

    def info(self) -> dict:
        return {"button_depression": self.depression()}

    def expert_plan(self) -> list[Waypoint]:
        above = self.rest_top + (0.0, 0.0, 0.06)
        push = self.rest_top + (0.0, 0.0, FINGERTIP_BELOW_TIP - PUSH_DEPTH)
        return [
            Waypoint(above, gripper_open=False, tolerance=0.015),
            Waypoint(push, gripper_open=False, tolerance=0.004, wait=3),
        ]
