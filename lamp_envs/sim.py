"""One headless pybullet world per environment.

Every call goes through a private ``BulletClient`` so that several environments can live in one
process (or in subprocesses under an async vector env) without sharing pybullet's global state.
Rendering uses TinyRenderer (CPU, no display) with shadows off: its cost is per triangle, which is
why the robot and objects are low-poly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient

Vec3 = tuple[float, float, float]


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
        self.bullet = BulletClient(connection_mode=pybullet.DIRECT)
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
        """Create a box, cylinder or sphere body; ``geometry`` holds its pybullet size arguments.

        pybullet names a cylinder's visual height ``length`` and its collision height ``height``;
        pass ``height`` and it is translated.
        """
        visual_geometry = dict(geometry)
        if "height" in visual_geometry:
            visual_geometry["length"] = visual_geometry.pop("height")
        visual = self.bullet.createVisualShape(shape, rgbaColor=rgba, **visual_geometry)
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

    def create_cylinder(self, radius: float, height: float, position: Vec3, rgba, **kwargs) -> int:
        return self.create_primitive(
            pybullet.GEOM_CYLINDER, position, rgba, radius=radius, height=height, **kwargs
        )

    def create_sphere(self, radius: float, position: Vec3, rgba, **kwargs) -> int:
        return self.create_primitive(pybullet.GEOM_SPHERE, position, rgba, radius=radius, **kwargs)

    def position(self, body: int, link: int = -1) -> np.ndarray:
        if link == -1:
            return np.array(self.bullet.getBasePositionAndOrientation(body)[0])
        return np.array(self.bullet.getLinkState(body, link, computeForwardKinematics=True)[4])

    def orientation(self, body: int) -> np.ndarray:
        return np.array(self.bullet.getBasePositionAndOrientation(body)[1])

    def set_pose(self, body: int, position, orientation=(0.0, 0.0, 0.0, 1.0)) -> None:
        """Teleport a body and zero its velocity."""
        self.bullet.resetBasePositionAndOrientation(body, position, orientation)
        self.bullet.resetBaseVelocity(body, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))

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
