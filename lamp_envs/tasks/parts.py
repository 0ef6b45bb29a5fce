"""Bodies built from a few primitives: cups, pans, bins, stands, buttons.

Tasks describe a body as a list of :class:`~lamp_envs.sim.Part` (boxes and cylinders placed in
the body's frame) and get one rigid body from ``Simulator.create_compound`` (a button from
``Simulator.create_slider``). Primitives keep the triangle count low (TinyRenderer's cost) and
give flat, stable contacts.
"""

from __future__ import annotations

import numpy as np
import pybullet

from lamp_envs.sim import Part, Rgba, Vec3

__all__ = ["Part", "Rgba", "box", "cylinder", "ring"]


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
