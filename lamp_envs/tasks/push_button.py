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
from lamp_envs.tasks.parts import box, compound_shapes

BASE_HALF = (0.05, 0.05, 0.012)
BUTTON_RADIUS = 0.03
BUTTON_HALF_HEIGHT = 0.01
TRAVEL = 0.012  # also how far the button sticks out above the base
SPRING_FORCE = 3.0
BUTTON_MASS = 0.02
SUCCESS_DEPRESSION = 0.003
PUSH_DEPTH = 0.007  # how far below the button's rest top the expert aims the fingertips
FINGERTIP_BELOW_TIP = 0.009  # the closed fingertips reach this far below the tip point
BUTTON_JOINT = 0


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
        bullet = self.sim.bullet
        base_top = 2 * BASE_HALF[2]
        collar = box((0.037, 0.037, 0.001), (0, 0, base_top), (0.15, 0.15, 0.15, 1), collide=False)
        base_collision, base_visual = compound_shapes(
            self.sim, [box(BASE_HALF, (0, 0, BASE_HALF[2]), (0.55, 0.55, 0.58, 1)), collar]
        )
        button_collision = bullet.createCollisionShape(
            bullet.GEOM_CYLINDER, radius=BUTTON_RADIUS, height=2 * BUTTON_HALF_HEIGHT
        )
        button_visual = bullet.createVisualShape(
            bullet.GEOM_CYLINDER,
            radius=BUTTON_RADIUS,
            length=2 * BUTTON_HALF_HEIGHT,
            rgbaColor=(0.9, 0.08, 0.08, 1),
        )
        self.rest_top_height = base_top + TRAVEL
        self.body = bullet.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=base_collision,
            baseVisualShapeIndex=base_visual,
            linkMasses=[BUTTON_MASS],
            linkCollisionShapeIndices=[button_collision],
            linkVisualShapeIndices=[button_visual],
            linkPositions=[(0, 0, self.rest_top_height - BUTTON_HALF_HEIGHT)],
            linkOrientations=[(0, 0, 0, 1)],
            linkInertialFramePositions=[(0, 0, 0)],
            linkInertialFrameOrientations=[(0, 0, 0, 1)],
            linkParentIndices=[0],
            linkJointTypes=[bullet.JOINT_PRISMATIC],
            linkJointAxis=[(0, 0, 1)],
        )
        bullet.changeDynamics(self.body, BUTTON_JOINT, jointLowerLimit=-TRAVEL, jointUpperLimit=0.0)
        bullet.setJointMotorControl2(
            self.body, BUTTON_JOINT, bullet.POSITION_CONTROL, targetPosition=0.0, force=SPRING_FORCE
        )

    def reset(self, rng: np.random.Generator) -> None:
        xy = rng.uniform((-0.15, -0.2), (0.15, 0.2))
        yaw = rng.uniform(-np.pi / 4, np.pi / 4)
        self.sim.set_pose(self.body, (*xy, 0.0), yaw_quaternion(yaw))
        self.sim.bullet.resetJointState(self.body, BUTTON_JOINT, 0.0, 0.0)
        self.rest_top = np.array([*xy, self.rest_top_height])

    def depression(self) -> float:
        """How far the button is pushed in, in metres (0 at rest)."""
        return -self.sim.bullet.getJointState(self.body, BUTTON_JOINT)[0]

    def button_top(self) -> np.ndarray:
        return self.rest_top - (0.0, 0.0, self.depression())

    def is_success(self) -> bool:
        return self.depression() > SUCCESS_DEPRESSION

    def shaped_reward(self) -> float:
        pressed = 10.0 * min(self.depression() - SUCCESS_DEPRESSION, 0.0)
        return -distance(self.button_top(), self.tip()) + pressed

    def info(self) -> dict:
        return {"button_depression": self.depression()}

    def expert_plan(self) -> list[Waypoint]:
        above = self.rest_top + (0.0, 0.0, 0.06)
        push = self.rest_top + (0.0, 0.0, FINGERTIP_BELOW_TIP - PUSH_DEPTH)
        return [
            Waypoint(above, gripper_open=False, tolerance=0.015),
            Waypoint(push, gripper_open=False, tolerance=0.004, wait=3),
        ]
