"""Convex primitive helpers: every class builder composes these, so every piece is convex
by design."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import trimesh

from lamp_envs.objects.instance import Vec

_X = np.array([1.0, 0.0, 0.0])
_Y = np.array([0.0, 1.0, 0.0])
_Z = np.array([0.0, 0.0, 1.0])


def _hull(points: np.ndarray) -> trimesh.Trimesh:
    """Convex hull of a point set: the one way convex pieces are made."""
    return trimesh.convex.convex_hull(np.asarray(points, dtype=float))


def _circle(radius_x: float, radius_y: float, z: float, sections: int,
            center: Vec = (0.0, 0.0)) -> np.ndarray:
    """Points of a horizontal ellipse (a circle when both radii match)."""
    angles = np.linspace(0.0, 2.0 * np.pi, sections, endpoint=False)
    return np.column_stack([center[0] + radius_x * np.cos(angles),
                            center[1] + radius_y * np.sin(angles),
                            np.full(sections, z)])


def _cylinder(radius: float, z0: float, z1: float, center: Vec = (0.0, 0.0),
              sections: int = 12) -> trimesh.Trimesh:
    """Vertical cylinder from z0 to z1."""
    return _frustum(radius, radius, z0, z1, center, sections)


def _frustum(r0: float, r1: float, z0: float, z1: float, center: Vec = (0.0, 0.0),
             sections: int = 12) -> trimesh.Trimesh:
    """Vertical truncated cone with radius r0 at z0 and r1 at z1."""
    return _hull(np.vstack([_circle(r0, r0, z0, sections, center),
                            _circle(r1, r1, z1, sections, center)]))


def _rod(p0: Vec, p1: Vec, radius: float, sections: int = 8) -> trimesh.Trimesh:
    """Cylinder between two points (pipes, spouts, antennas)."""
    return trimesh.creation.cylinder(radius=radius, segment=np.array([p0, p1], dtype=float),
                                     sections=sections)


def _oriented_box(center: Vec, axes: Sequence[np.ndarray], half: Vec) -> trimesh.Trimesh:
    """Box with the given centre, three orthonormal axes and half extents along them."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    frame = np.array(axes, dtype=float) * np.asarray(half, dtype=float)[:, None]
    return _hull(np.asarray(center, dtype=float) + signs @ frame)


def _box(center: Vec, size: Vec) -> trimesh.Trimesh:
    """Axis-aligned box."""
    return _oriented_box(center, (_X, _Y, _Z), np.asarray(size, dtype=float) / 2.0)


def _rect(size_x: float, size_y: float, z: float) -> np.ndarray:
    """Corners of a horizontal, xy-centred rectangle (to hull into tapered boxes)."""
    return np.array([[sx * size_x / 2, sy * size_y / 2, z] for sx in (-1, 1) for sy in (-1, 1)])


def _prism(polygon_xy: np.ndarray, z0: float, z1: float) -> trimesh.Trimesh:
    """Vertical extrusion of a convex polygon (blades, brims)."""
    polygon_xy = np.asarray(polygon_xy, dtype=float)
    low = np.column_stack([polygon_xy, np.full(len(polygon_xy), z0)])
    high = np.column_stack([polygon_xy, np.full(len(polygon_xy), z1)])
    return _hull(np.vstack([low, high]))


def _arc_bricks(center: Vec, radius: float | tuple[float, float], thickness: float,
                width: float, u: np.ndarray, v: np.ndarray, a0: float, a1: float,
                n: int) -> list[trimesh.Trimesh]:
    """A circular (or elliptical) band as n convex bricks: cup walls, handles, headphone bands.

    The arc lies in the plane spanned by u and v around ``center``, from angle a0 to a1, with
    ``radius`` either one number or the semi-axes along (u, v); the band is ``thickness`` across
    radially and ``width`` along u x v. Neighbouring bricks share faces.
    """
    c, u, v = (np.asarray(x, dtype=float) for x in (center, u, v))
    ru, rv = (radius, radius) if np.isscalar(radius) else radius
    normal = np.cross(u, v) * width / 2.0
    angles = np.linspace(a0, a1, n + 1)
    bricks = []
    for t0, t1 in zip(angles[:-1], angles[1:], strict=True):
        corners = [c + (ru + dr) * np.cos(t) * u + (rv + dr) * np.sin(t) * v + s * normal
                   for dr in (-thickness / 2.0, thickness / 2.0)
                   for t in (t0, t1) for s in (-1.0, 1.0)]
        bricks.append(_hull(np.array(corners)))
    return bricks


def _arch(center: Vec, span_radius: float, thickness: float, width: float, leg_height: float,
          along: np.ndarray, n: int = 6) -> list[trimesh.Trimesh]:
    """Upright handle loop: two legs rising from ``center`` plus a semicircular top.

    ``center`` is the middle of the loop's foot line; ``along`` is the horizontal span direction.
    """
    along = np.asarray(along, dtype=float)
    across = np.cross(_Z, along)
    c = np.asarray(center, dtype=float)
    top_center = c + _Z * leg_height
    legs = [_oriented_box(c + side * span_radius * along + _Z * leg_height / 2.0,
                          (along, across, _Z), (thickness / 2.0, width / 2.0, leg_height / 2.0))
            for side in (-1.0, 1.0)]
    return legs + _arc_bricks(top_center, span_radius, thickness, width, along, _Z, 0.0, np.pi, n)


def _sphere_bricks(center: Vec, r_in: float, r_out: float, elevations: Sequence[float],
                   n_az: int) -> list[trimesh.Trimesh]:
    """Spherical shell zone as bricks, one per (elevation band, azimuth sector)."""
    c = np.asarray(center, dtype=float)

    def point(r: float, el: float, az: float) -> np.ndarray:
        return c + r * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])

    azimuths = np.linspace(0.0, 2.0 * np.pi, n_az + 1)
    bricks = []
    for e0, e1 in zip(elevations[:-1], elevations[1:], strict=True):
        for a0, a1 in zip(azimuths[:-1], azimuths[1:], strict=True):
            corners = [point(r, e, a) for r in (r_in, r_out) for e in (e0, e1) for a in (a0, a1)]
            bricks.append(_hull(np.array(corners)))
    return bricks


def _dome(rx: float, ry: float, rz: float, z0: float, rings: int = 4,
          sections: int = 12) -> trimesh.Trimesh:
    """Solid upper half-ellipsoid standing on z0."""
    rings_pts = [_circle(rx * np.cos(el), ry * np.cos(el), z0 + rz * np.sin(el), sections)
                 for el in np.linspace(0.0, np.pi / 2.0, rings, endpoint=False)]
    return _hull(np.vstack(rings_pts + [np.array([[0.0, 0.0, z0 + rz]])]))
