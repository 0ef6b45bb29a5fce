"""One headless pybullet world per environment.

Every call goes through a private ``BulletClient`` so that several environments can live in one
process (or in subprocesses under an async vector env) without sharing pybullet's global state.
Rendering uses TinyRenderer (CPU, no display) with shadows off: its cost is per triangle, which is
why the robot and objects are low-poly.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet

from lamp_envs.cache import cached_obj

Vec3 = tuple[float, float, float]


_BOX_FACES = (
    ((0, 0, 1), (1, 0, 0)),
    ((0, 0, -1), (1, 0, 0)),
    ((1, 0, 0), (0, 1, 0)),
    ((-1, 0, 0), (0, -1, 0)),
    ((0, 1, 0), (-1, 0, 0)),
    ((0, -1, 0), (1, 0, 0)),
)


def box_mesh(
    half_extents: tuple[float, float, float], texture_size: float = 0.5
) -> dict[str, list]:
    """Keyword arguments (vertices, indices, uvs, normals) for
    ``createVisualShape(GEOM_MESH, **box_mesh(...))``: a box whose UVs are in units of
    `texture_size` metres, so one texture tile spans that many metres on every face and repeats
    (TinyRenderer wraps UVs), unlike ``GEOM_BOX``'s fixed atlas mapping."""
    half = np.asarray(half_extents, dtype=float)
    if texture_size <= 0 or half.shape != (3,) or (half <= 0).any():
        raise ValueError("half_extents must be 3 positive numbers and texture_size positive")
    vertices, indices, uvs, normals = [], [], [], []
    for normal, u_dir in _BOX_FACES:
        n, u = np.array(normal, float), np.array(u_dir, float)
        v = np.cross(n, u)
        hu, hv = abs(u @ half), abs(v @ half)
        start = len(vertices)
        for du, dv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):  # counter-clockwise from outside
            vertices.append((n * half + du * hu * u + dv * hv * v).tolist())
            uvs.append([(du + 1) * hu / texture_size, (dv + 1) * hv / texture_size])
            normals.append(list(normal))
        indices += [start, start + 1, start + 2, start, start + 2, start + 3]
    return {"vertices": vertices, "indices": indices, "uvs": uvs, "normals": normals}


def box_mesh_file(half_extents: tuple[float, float, float], texture_size: float = 0.5) -> Path:
    """:func:`box_mesh` as a cached OBJ file (``createVisualShape(GEOM_MESH, fileName=...)``):
    vertex lists handed to pybullet are never freed (see :mod:`lamp_envs.cache`)."""
    mesh = box_mesh(half_extents, texture_size)
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in mesh["vertices"]]
    lines += [f"vt {u:.6f} {v:.6f}" for u, v in mesh["uvs"]]
    lines += [f"vn {x:.1f} {y:.1f} {z:.1f}" for x, y, z in mesh["normals"]]
    corners = np.asarray(mesh["indices"]).reshape(-1, 3) + 1
    lines += [" ".join(["f"] + [f"{i}/{i}/{i}" for i in face]) for face in corners]
    return cached_obj("box", "\n".join(lines) + "\n")


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """The quaternion (xyzw) of a rotation by ``yaw`` radians about the vertical axis."""
    return (0.0, 0.0, float(np.sin(yaw / 2)), float(np.cos(yaw / 2)))


Rgba = tuple[float, float, float, float]


@dataclass(frozen=True)
class Part:
    """One primitive of a compound body, placed in the body's frame (see
    :meth:`Simulator.create_compound`; ``lamp_envs.tasks.parts`` builds them)."""

    shape: int  # pybullet.GEOM_BOX or GEOM_CYLINDER
    rgba: Rgba
    position: Vec3 = (0.0, 0.0, 0.0)
    half_extents: Vec3 = (0.0, 0.0, 0.0)  # boxes
    radius: float = 0.0  # cylinders
    height: float = 0.0  # cylinders
    yaw: float = 0.0
    collide: bool = True


class BulletClient:
    """pybullet's module API bound to one physics client (every call gets ``physicsClientId``).

    Like ``pybullet_utils.bullet_client`` without its connect options, which print to stdout.
    """

    def __init__(self) -> None:
        self._client = pybullet.connect(pybullet.DIRECT)

    def __getattr__(self, name: str):
        attribute = getattr(pybullet, name)
        if inspect.isbuiltin(attribute):
            return functools.partial(attribute, physicsClientId=self._client)
        return attribute


@dataclass(frozen=True)
class Camera:
    """A pinhole camera: where it is, where it looks, and its image size."""

    eye: Vec3
    target: Vec3
    up: Vec3 = (0.0, 0.0, 1.0)
    fov: float = 60.0
    width: int = 64
    height: int = 64
    near: float = 0.02
    far: float = 5.0


class Simulator:
    """A pybullet client with the few operations the robot, the room and the tasks need."""

    def __init__(self, timestep: float = 0.002, substeps: int = 20, shadows: bool = False):
        self.bullet = BulletClient()
        self.timestep = timestep
        self.substeps = substeps
        self.shadows = shadows
        self.bullet.setTimeStep(timestep)
        self.bullet.setGravity(0.0, 0.0, -9.81)
        self.bullet.setPhysicsEngineParameter(
            numSolverIterations=50, deterministicOverlappingPairs=1
        )
        self._textures: dict[str, int] = {}

    @property
    def client_id(self) -> int:
        return self.bullet._client

    def step(self) -> None:
        """Advance one control step: a fixed budget of physics substeps."""
        for _ in range(self.substeps):
            self.bullet.stepSimulation()

    def settle(self, n: int) -> None:
        for _ in range(n):
            self.bullet.stepSimulation()

    def close(self) -> None:
        if self.bullet._client >= 0:
            self.bullet.disconnect()
            self.bullet._client = -1

    # --- bodies -----------------------------------------------------------------------------

    def create_primitive(
        self,
        shape: int,
        position: Vec3,
        rgba: tuple[float, float, float, float],
        mass: float = 0.0,
        orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0),
        collide: bool = True,
        friction: float = 1.0,
        **geometry: object,
    ) -> int:
        """Create a box or sphere body; ``geometry`` holds its pybullet size arguments."""
        visual_shape, visual_geometry = shape, dict(geometry)
        if shape == pybullet.GEOM_BOX:
            # A mesh with UVs in metres: image textures tile instead of stretching per face.
            visual_shape = pybullet.GEOM_MESH
            visual_geometry = {"fileName": str(box_mesh_file(visual_geometry["halfExtents"]))}
        visual = self.bullet.createVisualShape(visual_shape, rgbaColor=rgba, **visual_geometry)
        collision = self.bullet.createCollisionShape(shape, **geometry) if collide else -1
        body = self.bullet.createMultiBody(
            baseMass=mass,
            baseCollisionShapeIndex=collision,
            baseVisualShapeIndex=visual,
            basePosition=position,
            baseOrientation=orientation,
        )
        self.bullet.changeDynamics(body, -1, lateralFriction=friction)
        return body

    def create_box(self, half_extents: Vec3, position: Vec3, rgba, **kwargs) -> int:
        return self.create_primitive(
            pybullet.GEOM_BOX, position, rgba, halfExtents=half_extents, **kwargs
        )

    def create_sphere(self, radius: float, position: Vec3, rgba, **kwargs) -> int:
        return self.create_primitive(pybullet.GEOM_SPHERE, position, rgba, radius=radius, **kwargs)

    def compound_shapes(self, parts: Sequence[Part]) -> tuple[int, int]:
        """A collision and a visual shape made of ``parts``, for a multibody's base or a link.

        One body with several shapes keeps pybullet's tables and the contact queries small, where
        a body per primitive would not.
        """

        def arrays(selected: Sequence[Part], prefix: str) -> dict:
            return {
                "shapeTypes": [p.shape for p in selected],
                "halfExtents": [p.half_extents for p in selected],
                "radii": [p.radius for p in selected],
                "lengths": [p.height for p in selected],
                f"{prefix}FramePositions": [p.position for p in selected],
                f"{prefix}FrameOrientations": [yaw_quaternion(p.yaw) for p in selected],
            }

        solid = [p for p in parts if p.collide]
        collision = self.bullet.createCollisionShapeArray(**arrays(solid, "collision"))
        visual = self.bullet.createVisualShapeArray(
            **arrays(parts, "visual"), rgbaColors=[p.rgba for p in parts]
        )
        return collision, visual

    def create_compound(
        self, parts: Sequence[Part], mass: float = 0.0, friction: float = 1.0
    ) -> int:
        """One rigid body made of ``parts`` (a static one for ``mass=0``); its frame is the
        parts'. pybullet puts the centre of mass at the frame origin, so place the parts around
        it; place the body later with :meth:`set_pose`."""
        collision, visual = self.compound_shapes(parts)
        body = self.bullet.createMultiBody(
            baseMass=mass, baseCollisionShapeIndex=collision, baseVisualShapeIndex=visual
        )
        self.set_friction(body, lateral=friction)
        return body

    def create_slider(
        self,
        base: Sequence[Part],
        cylinder: Part,
        height: float,
        travel: float,
        mass: float,
        spring_force: float,
    ) -> int:
        """A fixed base of ``base`` parts with one link, the vertical ``cylinder`` centred
        ``height`` above the base frame, on a prismatic joint (joint 0) that slides from 0 down
        to ``-travel``; a position motor of ``spring_force`` newtons pushes it back to 0 (a
        button's spring)."""
        bullet = self.bullet
        base_collision, base_visual = self.compound_shapes(base)
        link_collision = bullet.createCollisionShape(
            pybullet.GEOM_CYLINDER, radius=cylinder.radius, height=cylinder.height
        )
        link_visual = bullet.createVisualShape(
            pybullet.GEOM_CYLINDER,
            radius=cylinder.radius,
            length=cylinder.height,
            rgbaColor=cylinder.rgba,
        )
        body = bullet.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=base_collision,
            baseVisualShapeIndex=base_visual,
            linkMasses=[mass],
            linkCollisionShapeIndices=[link_collision],
            linkVisualShapeIndices=[link_visual],
            linkPositions=[(0, 0, height)],
            linkOrientations=[(0, 0, 0, 1)],
            linkInertialFramePositions=[(0, 0, 0)],
            linkInertialFrameOrientations=[(0, 0, 0, 1)],
            linkParentIndices=[0],
            linkJointTypes=[pybullet.JOINT_PRISMATIC],
            linkJointAxis=[(0, 0, 1)],
        )
        bullet.changeDynamics(body, 0, jointLowerLimit=-travel, jointUpperLimit=0.0)
        bullet.setJointMotorControl2(
            body, 0, pybullet.POSITION_CONTROL, targetPosition=0.0, force=spring_force
        )
        return body

    def joint_position(self, body: int, joint: int) -> float:
        return float(self.bullet.getJointState(body, joint)[0])

    def reset_joint(self, body: int, joint: int, position: float) -> None:
        """Teleport a joint to ``position`` at rest."""
        self.bullet.resetJointState(body, joint, position, 0.0)

    def set_friction(
        self,
        body: int,
        lateral: float | None = None,
        rolling: float | None = None,
        spinning: float | None = None,
    ) -> None:
        """Friction coefficients of a body's base (the ones given)."""
        given = {"lateralFriction": lateral, "rollingFriction": rolling,
                 "spinningFriction": spinning}  # fmt: skip
        self.bullet.changeDynamics(body, -1, **{k: v for k, v in given.items() if v is not None})

    def position(self, body: int, link: int = -1) -> np.ndarray:
        if link == -1:
            return np.array(self.bullet.getBasePositionAndOrientation(body)[0])
        return np.array(self.bullet.getLinkState(body, link, computeForwardKinematics=True)[4])

    def sleep(self, body: int) -> None:
        """Deactivate a resting body until something touches it: resting objects cost nothing.

        Bullet wakes it on contact with an active body and puts it back to sleep once still.
        """
        enable = pybullet.ACTIVATION_STATE_ENABLE_SLEEPING
        self.bullet.changeDynamics(body, -1, activationState=enable)
        self.bullet.changeDynamics(body, -1, activationState=pybullet.ACTIVATION_STATE_SLEEP)

    def wake(self, body: int) -> None:
        self.bullet.changeDynamics(body, -1, activationState=pybullet.ACTIVATION_STATE_WAKE_UP)

    def frame_pose(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        """The pose of a body's base frame (pybullet's base pose is its centre of mass)."""
        bullet = self.bullet
        com_position, com_orientation = bullet.getBasePositionAndOrientation(body)
        local_position, local_orientation = bullet.getDynamicsInfo(body, -1)[3:5]
        inverse = bullet.invertTransform(local_position, local_orientation)
        position, orientation = bullet.multiplyTransforms(
            com_position, com_orientation, *inverse
        )
        return np.array(position), np.array(orientation)

    def world_point(self, body: int, offset: Vec3, base_frame: bool = False) -> np.ndarray:
        """The world position of ``offset``, given in the frame of ``body``'s centre of mass (or
        of its base frame, with ``base_frame``)."""
        if base_frame:
            position, orientation = self.frame_pose(body)
        else:
            position, orientation = self.bullet.getBasePositionAndOrientation(body)
        rotation = np.array(self.bullet.getMatrixFromQuaternion(orientation)).reshape(3, 3)
        return np.asarray(position) + rotation @ np.asarray(offset)

    def lowest_point(self, body: int) -> float:
        """The height of the bottom of ``body``'s bounding box."""
        return float(self.bullet.getAABB(body)[0][2])

    def local_point(self, body: int, point: np.ndarray) -> np.ndarray:
        """``point`` (world frame) in the frame of ``body``'s base (its centre of mass)."""
        bullet = self.bullet
        position, orientation = bullet.getBasePositionAndOrientation(body)
        inverse = bullet.invertTransform(position, orientation)
        return np.array(bullet.multiplyTransforms(*inverse, point, (0, 0, 0, 1))[0])

    def set_frame_pose(self, body: int, position, orientation=(0.0, 0.0, 0.0, 1.0)) -> None:
        """Teleport a body by its base frame (``set_pose`` places its centre of mass)."""
        bullet = self.bullet
        local_position, local_orientation = bullet.getDynamicsInfo(body, -1)[3:5]
        com = bullet.multiplyTransforms(position, orientation, local_position, local_orientation)
        self.set_pose(body, *com)

    def set_pose(self, body: int, position, orientation=(0.0, 0.0, 0.0, 1.0)) -> None:
        """Teleport a body and zero its velocity."""
        self.bullet.resetBasePositionAndOrientation(body, position, orientation)
        self.bullet.resetBaseVelocity(body, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))

    def forget_contacts(self, keep: tuple[int, ...] = ()) -> None:
        """Drop pybullet's cached contacts of every body not in ``keep``.

        Contact manifolds survive teleports and warm-start the solver, so without this an episode
        would depend on the episodes before it. Moving the bodies apart for one collision pass
        frees their manifolds; they are then put back where they were.
        """
        bullet = self.bullet
        bodies = [bullet.getBodyUniqueId(i) for i in range(bullet.getNumBodies())]
        moved = {b: bullet.getBasePositionAndOrientation(b) for b in bodies if b not in keep}
        for i, body in enumerate(moved):
            bullet.resetBasePositionAndOrientation(body, (0.0, 0.0, 100.0 + 10.0 * i), (0, 0, 0, 1))
        bullet.performCollisionDetection()
        for body, (position, orientation) in moved.items():
            self.set_pose(body, position, orientation)

    def in_contact(self, body_a: int, body_b: int, link_a: int | None = None) -> bool:
        if link_a is None:
            return bool(self.bullet.getContactPoints(bodyA=body_a, bodyB=body_b))
        return bool(self.bullet.getContactPoints(bodyA=body_a, bodyB=body_b, linkIndexA=link_a))

    def contact_normals(self, body_a: int, body_b: int, link_a: int) -> list[np.ndarray]:
        """The normals (on ``body_b``, pointing at ``body_a``) of a link's contacts with a body."""
        points = self.bullet.getContactPoints(bodyA=body_a, bodyB=body_b, linkIndexA=link_a)
        return [np.asarray(point[7]) for point in points]

    # --- looks ------------------------------------------------------------------------------

    def texture(self, path: str) -> int:
        """Load an image texture once per client and reuse its id (loading again leaks)."""
        if path not in self._textures:
            self._textures[path] = self.bullet.loadTexture(path)
        return self._textures[path]

    def set_colour(self, body: int, rgba) -> None:
        """Recolour a body (its texture, if any, stays); alpha 0 hides it."""
        self.bullet.changeVisualShape(body, -1, rgbaColor=rgba)

    def set_look(self, body: int, rgba, texture_path: str | None = None) -> None:
        """Give a body a flat colour, or an image texture (``-1`` texture id clears it)."""
        texture = self.texture(texture_path) if texture_path else -1
        self.bullet.changeVisualShape(body, -1, rgbaColor=rgba, textureUniqueId=texture)

    def render(self, camera: Camera) -> np.ndarray:
        """Render an RGB uint8 image (height, width, 3) with TinyRenderer."""
        view = self.bullet.computeViewMatrix(camera.eye, camera.target, camera.up)
        projection = self.bullet.computeProjectionMatrixFOV(
            camera.fov, camera.width / camera.height, camera.near, camera.far
        )
        _, _, rgba, _, _ = self.bullet.getCameraImage(
            camera.width,
            camera.height,
            viewMatrix=view,
            projectionMatrix=projection,
            renderer=pybullet.ER_TINY_RENDERER,
            shadow=int(self.shadows),
            lightDirection=(0.4, -0.3, 1.0),
            flags=pybullet.ER_NO_SEGMENTATION_MASK,
        )
        image = np.asarray(rgba, dtype=np.uint8).reshape(camera.height, camera.width, 4)
        return np.ascontiguousarray(image[..., :3])
