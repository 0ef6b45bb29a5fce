"""The env's cameras: a fixed front view, a wrist view that follows the hand, a video view."""

from __future__ import annotations

import numpy as np

from lamp_envs.robot import Panda
from lamp_envs.sim import Camera


def front_camera(size: int) -> Camera:
    """Facing the robot from across the table, like RLBench's front camera."""
    return Camera(
        eye=(0.62, 0.0, 0.55), target=(-0.15, 0.0, 0.0), fov=48.0, width=size, height=size
    )


def video_camera(size: int) -> Camera:
    """A three-quarter view of the whole scene for episode videos (``render_mode="rgb_array"``)."""
    return Camera(
        eye=(0.55, 0.75, 0.65), target=(-0.2, 0.0, 0.05), fov=55.0, width=size, height=size
    )


def wrist_camera(robot: Panda, size: int) -> Camera:
    """Mounted on the hand behind the fingers, looking along the gripper at what it will grasp."""
    position, orientation = robot.tip_pose()
    rotation = np.array(robot.sim.bullet.getMatrixFromQuaternion(orientation)).reshape(3, 3)
    forward, side = rotation[:, 2], rotation[:, 0]
    eye = position - 0.10 * forward + 0.09 * side
    target = position + 0.30 * forward
    return Camera(
        eye=tuple(eye), target=tuple(target), up=tuple(side), fov=70.0, width=size, height=size,
        near=0.01,
    )
