"""Bodies built from a few primitives: cups, pans, bins, stands, buttons.

Tasks describe a body as a list of :class:`Part` (boxes and cylinders placed in the body's frame)
and get one rigid body (or one link's shapes) from :func:`compound_body` / :func:`compound_shapes`.
Primitives keep the triangle count low (TinyRenderer's cost) and give flat, stable contacts.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pybullet

from lamp_envs.sim import Simulator, Vec3, yaw_quaternion

Rgba = tuple[float, float, float, float]


@dataclass(frozen=True)
class Part:
    """One primitive of a compound body, placed in the body's frame."""

    shape: int  # pybullet.GEOM_BOX or GEOM_CYLINDER
    rgba: Rgba
    position: Vec3 = (0.0, 0.0, 0.0)
    half_extents: Vec3 = (0.0, 0.0, 0.0)  # boxes
    radius: float = 0.0  # cylinders
    height: float = 0.0  # cylinders
    yaw: float = 0.0
    collide: bool = True


def box(half_extents: Vec3, position: Vec3, rgba: Rgba, **kwargs) -> Part:
    return Part(pybullet.GEOM_BOX, rgba, position, half_extents=half_extents, **kwargs)


def cylinder(radius: float, height: float, position: Vec3, rgba: Rgba, **kwargs) -> Part:
    return Part(pybullet.GEOM_CYLINDER, rgba, position, radius=radius, height=height, **kwargs)


def ring(
    inner: float, thickness: float, height: float, z: float, sides: int, rgba: Rgba
) -> list[Part]:
    """A tube wall of ``sides`` boxes around the z axis (bottom at ``z``), inner apothem ``inner``.

    Boxes keep the triangle count low and give flat, stable contacts (a hollow cylinder is not a
    pybullet primitive).
    """
    half_length = (inner + thickness) * np.tan(np.pi / sides)
    half = (thickness / 2, half_length, height / 2)
    apothem = inner + thickness / 2
    angles = 2 * np.pi * np.arange(sides) / sides
    return [
        box(half, (apothem * np.cos(a), apothem * np.sin(a), z + height / 2), rgba, yaw=a)
        for a in angles
    ]


def compound_shapes(sim: Simulator, parts: Sequence[Part]) -> tuple[int, int]:
    """A collision and a visual shape made of ``parts``, for a multibody's base or a link.

    One body with several shapes keeps pybullet's tables and the contact queries small, where a
    body per primitive would not.
    """
    bullet = sim.bullet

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
    collision = bullet.createCollisionShapeArray(**arrays(solid, "collision"))
    visual = bullet.createVisualShapeArray(
        **arrays(parts, "visual"), rgbaColors=[p.rgba for p in parts]
    )
    return collision, visual


def compound_body(
    sim: Simulator, parts: Sequence[Part], mass: float = 0.0, friction: float = 1.0
) -> int:
    """One rigid body made of ``parts`` (a static one for ``mass=0``); its frame is the parts'.

    pybullet puts the centre of mass at the frame origin, so place the parts around it. Place the
    body later with ``Simulator.set_pose``.
    """
    collision, visual = compound_shapes(sim, parts)
    body = sim.bullet.createMultiBody(
        baseMass=mass, baseCollisionShapeIndex=collision, baseVisualShapeIndex=visual
    )
    sim.bullet.changeDynamics(body, -1, lateralFriction=friction)
    return body
