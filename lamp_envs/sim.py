"""One headless pybullet world per environment.

Every call goes through a private ``BulletClient`` so that several environments can live in one
process (or in subprocesses under an async vector env) without sharing pybullet's global state.
Rendering uses TinyRenderer (CPU, no display) with shadows off: its cost is per triangle, which is
why the robot and objects are low-poly.
"""

from __future__ import annotations

import functools
import inspect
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

    # --- looks ------------------------------------------------------------------------------

    def texture(self, path: str) -> int:
        """Load an image texture once per client and reuse its id (loading again leaks)."""
        if path not in self._textures:
            self._textures[path] = self.bullet.loadTexture(path)
        return self._textures[path]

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
