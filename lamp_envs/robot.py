"""The Franka Panda: low-poly visuals, LAMP's 4-D action, IK to joint targets, proprioception.

Action (as in the LAMP reference): ``a`` in [-1, 1]^4. ``a[:3] * max_delta`` is the displacement of
the gripper tip in metres (3 cm at most by default); the target is clipped to the workspace box,
whose top, 5 cm above the tip's height at reset, plays the part of LAMP's z guard (which keeps the
tip below its reset height; the extra 5 cm lets the umbrella clear its stand). The gripper keeps
a fixed downward orientation. ``a[3] > 0`` opens the gripper, ``a[3] <= 0`` closes it (LAMP maps
it to [0, 1] and opens above 0.5). Grasping is physical: the fingers squeeze the object and
friction holds it.
"""

from __future__ import annotations

import functools
import os
import re
from dataclasses import dataclass

import numpy as np
import pybullet_data

from lamp_envs.cache import cached_text
from lamp_envs.sim import Simulator

ARM_JOINTS = (0, 1, 2, 3, 4, 5, 6)
FINGER_JOINTS = (9, 10)
HAND_LINK = 8
TIP_LINK = 11  # panda_grasptarget: between the fingertips
DOWN = (1.0, 0.0, 0.0, 0.0)  # tip z axis pointing at the table; fingers close along world y
FINGER_OPEN = 0.04
ARM_FORCE = 240.0
FINGER_FORCE = 40.0
SQUEEZE_ANGLE = np.radians(60.0)  # a finger's contact normal this close to the closing axis
# A comfortable elbow-up posture that IK is pulled towards (null space).
REST_POSE = (0.0, 0.2, 0.0, -2.2, 0.0, 2.4, 0.785)


@dataclass(frozen=True)
class Workspace:
    """The box the gripper tip is kept in (world frame, metres; the table top is z = 0)."""

    low: tuple[float, float, float] = (-0.30, -0.35, 0.005)
    high: tuple[float, float, float] = (0.30, 0.35, 0.35)

    def clip(self, point: np.ndarray) -> np.ndarray:
        return np.clip(point, self.low, self.high)


VISUAL_MESHES = os.path.join(os.path.dirname(__file__), "assets", "panda")


def _lowpoly_visual(match: re.Match) -> str:
    name = os.path.basename(match.group(1))
    return f'filename="{os.path.join(VISUAL_MESHES, name)}"'


@functools.cache
def lowpoly_urdf() -> str:
    """Write (once per process) pybullet_data's Panda URDF with low-poly visual meshes.

    The stock visual meshes hold about 100k triangles, each of which TinyRenderer rasterises;
    ours (decimated collision meshes, ``scripts/make_lowpoly_panda.py``) hold about 1.1k and look
    like a Panda at 64x64. Collision meshes stay pybullet_data's.
    """
    root = os.path.join(pybullet_data.getDataPath(), "franka_panda")
    with open(os.path.join(root, "panda.urdf")) as f:
        text = f.read()
    text = re.sub(
        r"<visual>.*?</visual>",
        lambda visual: re.sub(r'filename="([^"]+)"', _lowpoly_visual, visual.group(0)),
        text,
        flags=re.DOTALL,
    )
    text = text.replace("package://meshes/", os.path.join(root, "meshes") + "/")
    # Light grey links and dark fingers read better than pure white on bright textures.
    text = re.sub(r'<color rgba="[^"]*"/>', '<color rgba="0.85 0.85 0.88 1"/>', text)
    return str(cached_text("urdf", text, ".urdf"))


class Panda:
    """A fixed-base Panda driven by end-effector displacement targets."""

    def __init__(
        self,
        sim: Simulator,
        base_position: tuple[float, float, float] = (-0.62, 0.0, 0.0),
        max_delta: float = 0.03,
        workspace: Workspace | None = None,
        home_tip: tuple[float, float, float] = (-0.05, 0.0, 0.30),
    ):
        self.sim = sim
        self.max_delta = max_delta
        self.workspace = workspace or Workspace()
        self.home_tip = np.asarray(home_tip)
        bullet = sim.bullet
        self.body = bullet.loadURDF(
            lowpoly_urdf(), base_position, useFixedBase=True
        )
        for joint in range(bullet.getNumJoints(self.body)):
            bullet.changeDynamics(self.body, joint, linearDamping=0.0, angularDamping=0.0)
        for finger in FINGER_JOINTS:
            bullet.changeDynamics(
                self.body, finger, lateralFriction=1.5, spinningFriction=0.01, frictionAnchor=1
            )
        info = [bullet.getJointInfo(self.body, j) for j in ARM_JOINTS]
        self._lower = [i[8] for i in info]
        self._upper = [i[9] for i in info]
        self._ranges = [u - lo for lo, u in zip(self._lower, self._upper, strict=True)]
        self._home_joints = self._solve_ik(self.home_tip, seed=REST_POSE)
        self.gripper_open = True

    # --- control ----------------------------------------------------------------------------

    def _solve_ik(self, target: np.ndarray, seed=None) -> list[float]:
        bullet = self.sim.bullet
        if seed is not None:
            for joint, angle in zip(ARM_JOINTS, seed, strict=True):
                bullet.resetJointState(self.body, joint, angle)
        solution = bullet.calculateInverseKinematics(
            self.body,
            TIP_LINK,
            list(target),
            DOWN,
            lowerLimits=self._lower,
            upperLimits=self._upper,
            jointRanges=self._ranges,
            restPoses=list(REST_POSE),
            maxNumIterations=50 if seed is not None else 10,
            residualThreshold=1e-4,
        )
        return list(solution[: len(ARM_JOINTS)])

    def reset(self) -> None:
        """Put the arm at its home posture with the gripper open, motors holding it there."""
        bullet = self.sim.bullet
        for joint, angle in zip(ARM_JOINTS, self._home_joints, strict=True):
            bullet.resetJointState(self.body, joint, angle)
        for finger in FINGER_JOINTS:
            bullet.resetJointState(self.body, finger, FINGER_OPEN)
        self.gripper_open = True
        self._drive(self._home_joints)

    def apply_action(self, action: np.ndarray) -> None:
        """Set joint targets for one control step (the caller steps the simulation)."""
        target = self.workspace.clip(self.tip_position() + action[:3] * self.max_delta)
        self.gripper_open = bool(action[3] > 0.0)  # before the drive: the fingers obey this step
        self._drive(self._solve_ik(target))

    def _drive(self, arm_targets: list[float]) -> None:
        bullet = self.sim.bullet
        finger = FINGER_OPEN if self.gripper_open else 0.0
        bullet.setJointMotorControlArray(
            self.body,
            list(ARM_JOINTS) + list(FINGER_JOINTS),
            bullet.POSITION_CONTROL,
            targetPositions=arm_targets + [finger, finger],
            forces=[ARM_FORCE] * len(ARM_JOINTS) + [FINGER_FORCE] * 2,
        )

    # --- state ------------------------------------------------------------------------------

    def tip_position(self) -> np.ndarray:
        return self.sim.position(self.body, TIP_LINK)

    def tip_pose(self) -> tuple[np.ndarray, np.ndarray]:
        state = self.sim.bullet.getLinkState(self.body, TIP_LINK, computeForwardKinematics=True)
        return np.array(state[4]), np.array(state[5])

    def finger_positions(self) -> np.ndarray:
        states = self.sim.bullet.getJointStates(self.body, list(FINGER_JOINTS))
        return np.array([s[0] for s in states])

    def proprio(self) -> np.ndarray:
        """LAMP's 10-D state: gripper open (1), tip pose xyz + quaternion xyzw (7), fingers (2)."""
        position, orientation = self.tip_pose()
        return np.concatenate(
            [[float(self.gripper_open)], position, orientation, self.finger_positions()]
        ).astype(np.float32)

    def is_grasping(self, body: int) -> bool:
        """The fingers squeeze the body from both sides while the gripper is commanded closed.

        Each finger must press on the body along the closing axis (a contact normal within
        :data:`SQUEEZE_ANGLE` of it), the two from opposite sides, as a body between the fingers
        is (RLBench counts an object as grasped only when its sensor finds it between them).
        Fingertips resting on top of a body touch it too, but along the vertical: no grasp.
        """
        if self.gripper_open:
            return False
        closing = self.closing_axis()
        sides = []
        for finger in FINGER_JOINTS:
            normals = self.sim.contact_normals(self.body, body, link_a=finger)
            along = [float(np.dot(n, closing)) for n in normals]
            pressing = [a for a in along if abs(a) >= np.cos(SQUEEZE_ANGLE)]
            if not pressing:
                return False
            sides.append(np.sign(max(pressing, key=abs)))
        return sides[0] != sides[1]

    def closing_axis(self) -> np.ndarray:
        """The world direction the fingers move along (the hand frame's y axis)."""
        state = self.sim.bullet.getLinkState(self.body, HAND_LINK, computeForwardKinematics=True)
        matrix = np.array(self.sim.bullet.getMatrixFromQuaternion(state[5])).reshape(3, 3)
        return matrix[:, 1]
