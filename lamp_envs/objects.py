"""Object library of the domain-randomised pretraining scene (LAMP).

Every episode of the pretraining scene places a few objects drawn from 11 everyday classes. Each
class has procedurally varied instances (shape parameters, scale, colour) built as unions of
convex primitives with trimesh, so the collision model is exactly convex piece by piece and the
visual mesh is their concatenation (low-poly, because TinyRenderer cost grows per triangle).
A folder in ShapeNet's layout can add real models, decomposed into convex pieces once and cached.

Every instance carries a ``grasp_point``: the centre of a feature 1.5-5 cm across in every
horizontal direction (a knob, a post, a handle loop, a narrow rim) that stands clear of the rest
of the object, so a top-down Panda grasp closes on it whatever the object's yaw.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import sys
import tempfile
import zlib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
import pybullet
import trimesh

from lamp_envs.cache import cache_dir, cached_obj

OBJECT_CLASSES: tuple[str, ...] = (
    "bag", "bowl", "cap", "earphone", "faucet", "jar",
    "knife", "laptop", "mug", "pot", "telephone",
)

SHAPENET_SYNSETS: dict[str, str] = {
    "02773838": "bag",
    "02880940": "bowl",
    "02954340": "cap",
    "03261776": "earphone",
    "03325088": "faucet",
    "03593526": "jar",
    "03624134": "knife",
    "03642806": "laptop",
    "03797390": "mug",
    "03991062": "pot",
    "04401088": "telephone",
}

MAX_VISUAL_FACES = 400
SHAPENET_SIZE = 0.15  # longest side of a normalised ShapeNet model, metres
SHAPENET_LAYOUT = "<dir>/<synset id>/<model id>/models/model_normalized.obj"
_DENSITY = 400.0  # kg/m^3 over the convex pieces; light, hollow-ish household objects
_MASS_RANGE = (0.05, 0.3)
_CACHE_VERSION = "v1"

Vec = Sequence[float]


@dataclass(frozen=True)
class ObjectInstance:
    """One object: low-poly visual, convex collision pieces, appearance and grasp point.

    Geometry is in metres in the object frame: bottom at z=0, bounding box centred in xy.
    """

    key: str
    class_name: str
    visual: trimesh.Trimesh
    collision_parts: tuple[trimesh.Trimesh, ...]
    rgba: tuple[float, float, float, float]
    mass: float
    grasp_point: tuple[float, float, float]


# --------------------------------------------------------------------------------------------
# Convex primitive helpers: every builder composes these, so every piece is convex by design.
# --------------------------------------------------------------------------------------------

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


# --------------------------------------------------------------------------------------------
# Class builders: each draws shape parameters from rng and returns (convex parts, grasp point)
# in an arbitrary frame; _finish() moves them to the object frame.
# --------------------------------------------------------------------------------------------

Design = tuple[list[trimesh.Trimesh], np.ndarray]


def _build_mug(rng: np.random.Generator) -> Design:
    """Narrow cup (rim is the grasp feature) with a side handle kept below the rim."""
    r_out = rng.uniform(0.021, 0.0245)
    height = rng.uniform(0.07, 0.095)
    wall = rng.uniform(0.004, 0.0055)
    parts = _arc_bricks((0, 0, height / 2), r_out - wall / 2, wall, height, _X, _Y,
                        0.0, 2 * np.pi, 10)
    parts.append(_cylinder(r_out - wall / 2, 0.0, 0.006, sections=10))
    t_handle = rng.uniform(0.006, 0.008)
    reach = rng.uniform(0.014, 0.018)  # how far the handle sticks out
    top, bottom = height - rng.uniform(0.022, 0.028), rng.uniform(0.008, 0.014)
    half_h = (top - bottom - t_handle) / 2  # D-shaped: tall ellipse, kept below the rim
    parts += _arc_bricks((r_out - 0.003, 0, bottom + t_handle / 2 + half_h), (reach, half_h),
                         t_handle, rng.uniform(0.012, 0.016), _X, _Z, -np.pi / 2, np.pi / 2, 6)
    return parts, np.array([0.0, 0.0, height - 0.01])


def _build_bowl(rng: np.random.Generator) -> Design:
    """Open hemispherical shell on a flat foot, with a short rim post to grasp."""
    r_out = rng.uniform(0.05, 0.065)
    wall = rng.uniform(0.005, 0.007)
    els = np.radians([-45.0, rng.uniform(-25.0, -18.0), 0.0])
    parts = _sphere_bricks((0, 0, 0), r_out - wall, r_out, els, 10)
    foot_el, low_el = np.radians(-70.0), els[0]
    parts.append(_hull(np.vstack([
        _circle(r_out * np.cos(foot_el), r_out * np.cos(foot_el), r_out * np.sin(foot_el), 10),
        _circle(r_out * np.cos(low_el), r_out * np.cos(low_el), r_out * np.sin(low_el), 10),
        _circle((r_out - wall) * np.cos(low_el), (r_out - wall) * np.cos(low_el),
                (r_out - wall) * np.sin(low_el), 10)])))
    arm = rng.uniform(0.02, 0.026)
    post_r = rng.uniform(0.009, 0.012)
    post_h = rng.uniform(0.025, 0.03)
    x_post = r_out + arm
    parts.append(_box((r_out - wall + arm / 2 + wall / 2, 0, -0.003), (arm + wall, 0.016, 0.006)))
    parts.append(_cylinder(post_r, -0.006, post_h, (x_post, 0), sections=10))
    return parts, np.array([x_post, 0.0, post_h - 0.01])


def _build_cap(rng: np.random.Generator) -> Design:
    """Baseball cap: solid dome, flat D-shaped brim, and a tall top button to grasp."""
    rx = rng.uniform(0.04, 0.05)
    ry = rx * rng.uniform(0.88, 1.0)
    rz = rng.uniform(0.032, 0.042)
    brim = rng.uniform(0.035, 0.05)
    angles = np.linspace(-np.pi / 2, np.pi / 2, 9)
    brim_xy = np.column_stack([(rx + brim * 0.9) * np.cos(angles), ry * 0.97 * np.sin(angles)])
    parts = [_dome(rx, ry, rz, 0.0), _prism(brim_xy, 0.0, 0.004)]
    button_r = rng.uniform(0.009, 0.012)
    z_grasp = rz + 0.012
    if rng.random() < 0.5:
        parts.append(_cylinder(button_r, rz - 0.004, rz + 0.019, sections=10))
    else:
        parts.append(_cylinder(0.005, rz - 0.004, z_grasp, sections=8))
        parts.append(trimesh.creation.uv_sphere(button_r, count=[6, 8]).apply_translation(
            (0, 0, z_grasp + 0.002)))
    return parts, np.array([0.0, 0.0, z_grasp])


def _build_bag(rng: np.random.Generator) -> Design:
    """Handbag: tapered box body with a flap and one short upright handle loop on top."""
    w, d, h = rng.uniform(0.09, 0.13), rng.uniform(0.04, 0.06), rng.uniform(0.07, 0.1)
    taper = rng.uniform(0.75, 1.0)
    body = _hull(np.vstack([_rect(w, d, 0.0), _rect(w * taper, d * 0.85, h)]))
    flap = _box((0, -d * 0.45, h * 0.8), (w * taper * 0.9, 0.008, h * 0.4))
    span_r = rng.uniform(0.0145, 0.018)
    thickness = rng.uniform(0.007, 0.009)
    legs = rng.uniform(0.013, 0.02)
    loop = _arch((0, 0, h - 0.003), span_r, thickness, rng.uniform(0.016, 0.02), legs, _X)
    top = h - 0.003 + legs + span_r + thickness / 2
    return [body, flap] + loop, np.array([0.0, 0.0, top - 0.008])


def _build_knife(rng: np.random.Generator) -> Design:
    """Kitchen knife lying flat: thin pointed blade and a short chunky handle to grasp."""
    length, width, thick = rng.uniform(0.085, 0.105), rng.uniform(0.022, 0.032), 0.003
    blade_xy = np.array([[0.0, -width / 2], [0.0, width / 2], [length, width * 0.35],
                         [length * 0.75, -width * 0.25], [length * 0.4, -width / 2]])
    handle_l = rng.uniform(0.038, 0.043)
    handle_w = rng.uniform(0.017, 0.022)
    handle_h = rng.uniform(0.025, 0.029)
    mid = (-handle_l / 2, 0, handle_h / 2)
    handle = _hull(np.vstack([  # octagonal cross-section: wide low box + narrow tall box
        _box((mid[0], 0, handle_h * 0.4), (handle_l, handle_w, handle_h * 0.8)).vertices,
        _box(mid, (handle_l * 0.95, handle_w * 0.6, handle_h)).vertices,
    ]))
    bolster = _box((0.002, 0, 0.00225), (0.006, width * 0.85, 0.0045))
    parts = [_prism(blade_xy, 0.0, thick), handle, bolster]
    return parts, np.array([-handle_l / 2, 0.0, handle_h - 0.01])


def _build_laptop(rng: np.random.Generator) -> Design:
    """Open laptop: base slab, screen slab tilted back, a carry loop at the front to grasp."""
    w, d, t = rng.uniform(0.12, 0.15), rng.uniform(0.08, 0.1), rng.uniform(0.008, 0.012)
    base = _box((0, 0, t / 2), (w, d, t))
    screen_h, screen_t = d * rng.uniform(0.85, 0.95), rng.uniform(0.005, 0.007)
    tilt = np.radians(rng.uniform(8.0, 25.0))
    up = np.array([0.0, np.sin(tilt), np.cos(tilt)])
    out = np.cross(_X, up)
    hinge = np.array([0.0, d / 2 - screen_t / 2, t * 0.5])
    screen = _oriented_box(hinge + up * screen_h / 2, (_X, out, up),
                           (w / 2, screen_t / 2, screen_h / 2))
    span_r, thickness, legs = rng.uniform(0.0145, 0.018), 0.008, rng.uniform(0.014, 0.02)
    y_loop = -d / 2 + 0.012
    loop = _arch((0, y_loop, t - 0.002), span_r, thickness, 0.017, legs, _X)
    top = t - 0.002 + legs + span_r + thickness / 2
    return [base, screen] + loop, np.array([0.0, y_loop, top - 0.008])


def _build_telephone(rng: np.random.Generator) -> Design:
    """Cordless telephone: wedge-shaped dock holding an upright handset (grasp its top)."""
    w, d = rng.uniform(0.07, 0.09), rng.uniform(0.07, 0.09)
    h_front, h_back = rng.uniform(0.014, 0.02), rng.uniform(0.026, 0.034)
    dock = _hull(np.array([[x, y, z] for x in (-w / 2, w / 2)
                           for y, z in ((-d / 2, 0.0), (d / 2, 0.0),
                                        (-d / 2, h_front), (d / 2, h_back))]))
    hw, ht, hh = rng.uniform(0.036, 0.043), rng.uniform(0.018, 0.024), rng.uniform(0.1, 0.12)
    tilt = np.radians(rng.uniform(0.0, 12.0))
    up = np.array([0.0, np.sin(tilt), np.cos(tilt)])
    out = np.cross(_X, up)
    foot = np.array([0.0, d / 2 - ht / 2 - 0.01, 0.008])
    handset = _hull(np.vstack([
        _oriented_box(foot + up * hh * 0.47, (_X, out, up), (hw / 2, ht / 2, hh * 0.47)).vertices,
        _oriented_box(foot + up * hh / 2, (_X, out, up), (hw * 0.4, ht * 0.4, hh / 2)).vertices,
    ]))
    parts = [dock, handset]
    if rng.random() < 0.5:  # antenna stub of older cordless phones
        a0 = foot + up * hh * 0.9 + _X * hw * 0.3
        parts.append(_rod(a0, a0 + up * 0.03, 0.004, sections=6))
    return parts, foot + up * (hh - 0.008)


def _build_faucet(rng: np.random.Generator) -> Design:
    """Single-lever faucet: base plate, vertical pipe, spout with nozzle, top knob to grasp."""
    base_r, base_h = rng.uniform(0.026, 0.032), rng.uniform(0.01, 0.014)
    pipe_r, height = rng.uniform(0.011, 0.014), rng.uniform(0.1, 0.13)
    z_spout = height - rng.uniform(0.032, 0.042)
    spout_l, spout_r = rng.uniform(0.055, 0.075), rng.uniform(0.006, 0.008)
    knob_r = rng.uniform(0.013, 0.018)
    parts = [_cylinder(base_r, 0.0, base_h),
             _cylinder(pipe_r, 0.0, height, sections=10),
             _rod((0, 0, z_spout), (spout_l, 0, z_spout), spout_r),
             _rod((spout_l - spout_r, 0, z_spout + spout_r),
                  (spout_l - spout_r, 0, z_spout - 0.015), spout_r * 1.2)]
    if rng.random() < 0.5:
        parts.append(_cylinder(knob_r, height - 0.004, height + 0.014, sections=10))
    else:
        parts.append(_frustum(knob_r, knob_r * 0.75, height - 0.004, height + 0.016, sections=10))
    return parts, np.array([0.0, 0.0, height + 0.005])


def _build_earphone(rng: np.random.Generator) -> Design:
    """Headphones lying flat: a low band arc joining two tall ear cups (grasp one cup)."""
    cup_r, cup_h = rng.uniform(0.02, 0.024), rng.uniform(0.031, 0.036)
    sep = rng.uniform(0.09, 0.11)
    band_t, band_h = rng.uniform(0.011, 0.015), rng.uniform(0.009, 0.011)
    parts = _arc_bricks((0, 0, band_h / 2), sep / 2, band_t, band_h, _X, _Y, 0.0, np.pi, 7)
    for side in (-1.0, 1.0):
        parts.append(_cylinder(cup_r, 0.0, cup_h - 0.006, (side * sep / 2, 0)))
        parts.append(_cylinder(cup_r * 0.85, cup_h - 0.007, cup_h, (side * sep / 2, 0)))
    return parts, np.array([sep / 2, 0.0, cup_h - 0.009])


def _build_jar(rng: np.random.Generator) -> Design:
    """Jar: wide body, shoulder, short neck and a narrow screw lid (the grasp feature)."""
    body_r, body_h = rng.uniform(0.03, 0.04), rng.uniform(0.06, 0.09)
    neck_r = rng.uniform(0.015, 0.02)
    shoulder_h = rng.uniform(0.01, 0.02)
    lid_h = rng.uniform(0.014, 0.018)
    if rng.random() < 0.5:
        body = _cylinder(body_r, 0.0, body_h)
    else:  # slightly barrel-shaped body
        body = _hull(np.vstack([_circle(body_r * 0.9, body_r * 0.9, 0.0, 12),
                                _circle(body_r, body_r, body_h / 2, 12),
                                _circle(body_r * 0.92, body_r * 0.92, body_h, 12)]))
    z_neck = body_h + shoulder_h
    parts = [body,
             _frustum(body_r * 0.92, neck_r, body_h - 0.001, z_neck),
             _cylinder(neck_r, z_neck - 0.001, z_neck + 0.008, sections=10),
             _cylinder(neck_r + 0.003, z_neck + 0.008, z_neck + 0.008 + lid_h)]
    return parts, np.array([0.0, 0.0, z_neck + 0.008 + lid_h - 0.007])


def _build_pot(rng: np.random.Generator) -> Design:
    """Cooking pot: cylinder body, lid with a knob to grasp, two side handles below the lid."""
    radius, height = rng.uniform(0.045, 0.057), rng.uniform(0.05, 0.07)
    lid_top = height + 0.013
    knob_r = rng.uniform(0.01, 0.013)
    parts = [_cylinder(radius, 0.0, height),
             _cylinder(radius + 0.003, height, height + 0.005),
             _frustum(radius, radius * 0.5, height + 0.004, lid_top),
             _cylinder(knob_r, lid_top - 0.002, lid_top + 0.02, sections=10)]
    z_handle = height - 0.012
    loop_handles = rng.random() < 0.5
    for side in (-1.0, 1.0):
        if loop_handles:
            parts += _arc_bricks((side * radius, 0, z_handle), rng.uniform(0.012, 0.016), 0.005,
                                 0.008, side * _X, _Y, -np.pi / 2, np.pi / 2, 4)
        else:
            parts.append(_box((side * (radius + 0.012), 0, z_handle), (0.03, 0.03, 0.007)))
    return parts, np.array([0.0, 0.0, lid_top + 0.012])


_BUILDERS: dict[str, Callable[[np.random.Generator], Design]] = {
    "bag": _build_bag,
    "bowl": _build_bowl,
    "cap": _build_cap,
    "earphone": _build_earphone,
    "faucet": _build_faucet,
    "jar": _build_jar,
    "knife": _build_knife,
    "laptop": _build_laptop,
    "mug": _build_mug,
    "pot": _build_pot,
    "telephone": _build_telephone,
}

# Base colours per class (RGB); each instance picks one and jitters it.
_PALETTES: dict[str, tuple[tuple[float, float, float], ...]] = {
    "bag": ((0.45, 0.28, 0.15), (0.1, 0.1, 0.1), (0.65, 0.12, 0.15), (0.15, 0.2, 0.45)),
    "bowl": ((0.92, 0.9, 0.85), (0.25, 0.45, 0.75), (0.35, 0.65, 0.4), (0.85, 0.55, 0.2)),
    "cap": ((0.8, 0.1, 0.1), (0.1, 0.2, 0.6), (0.1, 0.1, 0.1), (0.9, 0.75, 0.1)),
    "earphone": ((0.08, 0.08, 0.08), (0.9, 0.9, 0.9), (0.5, 0.5, 0.55), (0.75, 0.1, 0.15)),
    "faucet": ((0.78, 0.78, 0.8), (0.75, 0.6, 0.25), (0.12, 0.12, 0.12)),
    "jar": ((0.55, 0.75, 0.6), (0.7, 0.45, 0.15), (0.6, 0.75, 0.9), (0.85, 0.85, 0.8)),
    "knife": ((0.75, 0.75, 0.78), (0.15, 0.15, 0.15), (0.5, 0.32, 0.18)),
    "laptop": ((0.7, 0.7, 0.72), (0.12, 0.12, 0.14), (0.35, 0.35, 0.4)),
    "mug": ((0.95, 0.95, 0.92), (0.8, 0.15, 0.15), (0.15, 0.35, 0.75), (0.95, 0.8, 0.15)),
    "pot": ((0.72, 0.72, 0.75), (0.75, 0.15, 0.1), (0.12, 0.12, 0.12), (0.2, 0.35, 0.6)),
    "telephone": ((0.1, 0.1, 0.1), (0.92, 0.92, 0.9), (0.85, 0.8, 0.65), (0.75, 0.1, 0.1)),
}


def _colour(rng: np.random.Generator, class_name: str) -> tuple[float, float, float, float]:
    """Class-plausible colour with some jitter; unknown (ShapeNet) classes get any colour."""
    palette = _PALETTES.get(class_name)
    base = np.array(palette[rng.integers(len(palette))]) if palette else rng.uniform(0.2, 0.9, 3)
    rgb = np.clip(base + rng.uniform(-0.06, 0.06, 3), 0.0, 1.0)
    return (float(rgb[0]), float(rgb[1]), float(rgb[2]), 1.0)


def _mass(parts: Sequence[trimesh.Trimesh], rng: np.random.Generator) -> float:
    """Light mass from the pieces' volume, kept in the range the controllers are tuned for."""
    volume = sum(float(p.volume) for p in parts)
    return float(np.clip(volume * _DENSITY * rng.uniform(0.8, 1.2), *_MASS_RANGE))


def _finish(key: str, class_name: str, parts: Sequence[trimesh.Trimesh], grasp: np.ndarray,
            rng: np.random.Generator, visual: trimesh.Trimesh | None = None) -> ObjectInstance:
    """Move geometry to the object frame (bottom at z=0, centred in xy) and wrap it up."""
    bounds = np.array([p.bounds for p in parts])
    lo, hi = bounds[:, 0].min(axis=0), bounds[:, 1].max(axis=0)
    shift = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    moved = tuple(p.copy().apply_translation(shift) for p in parts)
    if visual is None:
        visual = trimesh.util.concatenate(moved)
    else:
        visual = visual.copy().apply_translation(shift)
    return ObjectInstance(
        key=key, class_name=class_name, visual=visual, collision_parts=moved,
        rgba=_colour(rng, class_name), mass=_mass(moved, rng),
        grasp_point=tuple(float(x) for x in grasp + shift),
    )


def make_procedural_instance(class_name: str, index: int, seed: int = 0) -> ObjectInstance:
    """Build instance ``index`` of a class; the same (class, index, seed) gives the same object."""
    if class_name not in _BUILDERS:
        raise ValueError(f"unknown object class {class_name!r}; valid: {', '.join(OBJECT_CLASSES)}")
    # crc32, unlike hash(), is stable across processes.
    rng = np.random.default_rng([seed, zlib.crc32(class_name.encode()), index])
    parts, grasp = _BUILDERS[class_name](rng)
    return _finish(f"{class_name}/{index}", class_name, parts, grasp, rng)


# --------------------------------------------------------------------------------------------
# ShapeNet models: normalised, simplified, convex-decomposed once and cached on disk.
# --------------------------------------------------------------------------------------------

def _layout_error(root: Path, problem: str) -> ValueError:
    return ValueError(f"ShapeNet folder {str(root)!r}: {problem}; expected the layout "
                      f"{SHAPENET_LAYOUT} (ShapeNetCore v2)")


def _low_poly(mesh: trimesh.Trimesh, max_faces: int = MAX_VISUAL_FACES) -> trimesh.Trimesh:
    """Decimate to at most ~max_faces (fast-simplification), else a coarse convex hull."""
    if len(mesh.faces) <= max_faces:
        return mesh
    try:
        small = mesh.simplify_quadric_decimation(face_count=max_faces)
        if 0 < len(small.faces) <= max_faces * 1.1:
            return small
    except Exception:  # fast-simplification missing or decimation failed
        pass
    hull = mesh.convex_hull
    if len(hull.faces) > max_faces:  # a hull of N points has at most 2N - 4 faces
        keep = np.linspace(0, len(hull.vertices) - 1, max_faces // 2 + 2).astype(int)
        hull = _hull(hull.vertices[keep])
    return hull


def _convex_pieces(meshes: Sequence[tuple[np.ndarray, np.ndarray]]) -> list[trimesh.Trimesh]:
    """Hulls of decomposition output, dropping degenerate (flat) pieces."""
    pieces = []
    for vertices, _faces in meshes:
        try:
            hull = _hull(vertices)
        except Exception:  # coplanar points: no volume to collide with
            continue
        if hull.volume > 1e-9:
            pieces.append(hull)
    return pieces


def _decompose_coacd(mesh: trimesh.Trimesh) -> list[trimesh.Trimesh]:
    import coacd

    coacd.set_log_level("error")
    result = coacd.run_coacd(coacd.Mesh(mesh.vertices, mesh.faces), threshold=0.08,
                             max_convex_hull=16, resolution=1000, mcts_iterations=60,
                             mcts_nodes=15, preprocess_resolution=30, seed=0)
    return _convex_pieces([(np.asarray(v), np.asarray(f)) for v, f in result])


def _read_obj_objects(path: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    """Split a multi-object OBJ (as V-HACD writes it) into (vertices, faces) per object."""
    objects: list[tuple[list, list]] = []
    vertices: list[list[float]] = []
    for line in path.read_text().splitlines():
        if line.startswith("o ") or (line.startswith("v ") and not objects):
            objects.append(([], []))
        if line.startswith("v "):
            vertices.append([float(x) for x in line.split()[1:4]])
            objects[-1][0].append(len(vertices) - 1)
    return [(np.array(vertices)[idx], np.empty((0, 3))) for idx, _ in objects if idx]


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Silence C-level stdout (V-HACD prints its progress there, not to its log file)."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def _decompose_vhacd(mesh: trimesh.Trimesh) -> list[trimesh.Trimesh]:
    # V-HACD crawls (seconds instead of a fraction) when faces lie on its voxel grid, as a flat
    # bottom at the bounding box always does: decompose a slightly turned copy, turn pieces back.
    turn = trimesh.transformations.euler_matrix(0.3, 0.2, 0.1)
    with tempfile.TemporaryDirectory() as tmp:
        src, dst, log = (Path(tmp) / name for name in ("in.obj", "out.obj", "log.txt"))
        mesh.copy().apply_transform(turn).export(src)
        with _quiet_stdout():
            pybullet.vhacd(str(src), str(dst), str(log), resolution=50000)
        pieces = _convex_pieces(_read_obj_objects(dst))
    return [piece.apply_transform(np.linalg.inv(turn)) for piece in pieces]


def _decompose(mesh: trimesh.Trimesh) -> list[trimesh.Trimesh]:
    """Convex decomposition: CoACD if installed, else pybullet's V-HACD, else the hull."""
    if mesh.is_convex:
        return [mesh.convex_hull]
    scale = 1.0 / float(np.max(mesh.extents))  # V-HACD is slow on metre-scale small meshes
    unit = mesh.copy().apply_scale(scale)
    for method in (_decompose_coacd, _decompose_vhacd):
        try:
            pieces = method(unit)
        except Exception:  # method unavailable or failed on this mesh: try the next one
            continue
        if pieces:
            return [piece.apply_scale(1.0 / scale) for piece in pieces]
    return [mesh.convex_hull]


def _normalise_shapenet(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """ShapeNet is y-up: turn to z-up, longest side SHAPENET_SIZE, bottom at z=0, xy-centred."""
    mesh = mesh.copy()
    mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, _X))
    mesh.apply_scale(SHAPENET_SIZE / float(np.max(mesh.extents)))
    lo, hi = mesh.bounds
    mesh.apply_translation([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    return mesh


def _pack(meshes: Sequence[trimesh.Trimesh]) -> dict[str, np.ndarray]:
    arrays = {}
    for i, m in enumerate(meshes):
        arrays[f"v{i}"], arrays[f"f{i}"] = np.asarray(m.vertices), np.asarray(m.faces)
    return arrays


def _unpack(data: np.lib.npyio.NpzFile) -> list[trimesh.Trimesh]:
    count = sum(1 for name in data.files if name.startswith("v"))
    return [trimesh.Trimesh(data[f"v{i}"], data[f"f{i}"], process=False) for i in range(count)]


def _processed_shapenet(path: Path, root: Path) -> tuple[trimesh.Trimesh, list[trimesh.Trimesh]]:
    """(visual, convex parts) of one model, computed once per file content and cached."""
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    cache = cache_dir() / "shapenet" / f"{digest}_{_CACHE_VERSION}.npz"
    if cache.exists():
        try:
            with np.load(cache) as data:
                meshes = _unpack(data)
            return meshes[0], meshes[1:]
        except Exception:  # truncated or stale cache file: recompute below
            pass
    try:
        mesh = trimesh.load(path, force="mesh", skip_materials=True)
    except Exception as exc:
        raise _layout_error(root, f"cannot read mesh {str(path)!r} ({exc})") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise _layout_error(root, f"mesh {str(path)!r} has no triangles")
    mesh = _normalise_shapenet(mesh)
    visual, parts = _low_poly(mesh), _decompose(mesh)
    cache.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile(dir=cache.parent, suffix=".npz", delete=False) as tmp:
        np.savez(tmp, **_pack([visual] + parts))
    os.replace(tmp.name, cache)  # atomic: parallel workers never read half a file
    return visual, parts


def load_shapenet(shapenet_dir: str | os.PathLike,
                  classes: Sequence[str] | None = None) -> list[ObjectInstance]:
    """Instances for every model under a ShapeNet-layout folder (optionally only some classes).

    Raises ValueError on a wrong layout or a synset outside the 11 classes (whose instances no
    prompt style could name), when the env is made rather than at the reset that draws one.
    """
    root = Path(shapenet_dir).expanduser()
    if not root.is_dir():
        raise _layout_error(root, "not an existing directory")
    paths = sorted(root.glob("*/*/models/model_normalized.obj"))
    if not paths:
        raise _layout_error(root, "no model_normalized.obj found")
    found = sorted({p.parts[-4] for p in paths})
    unknown = [synset for synset in found if synset not in SHAPENET_SYNSETS]
    if unknown:
        known = ", ".join(f"{k} ({v})" for k, v in SHAPENET_SYNSETS.items())
        raise _layout_error(root, f"synsets {unknown} are not among the 11 classes: {known}")
    if classes is not None:
        paths = [p for p in paths if SHAPENET_SYNSETS[p.parts[-4]] in classes]
        if not paths:
            raise _layout_error(root, f"no model of classes {list(classes)} (synsets found: "
                                      f"{found})")
    instances = []
    for path in paths:
        synset, model = path.parts[-4], path.parts[-3]
        key = f"shapenet/{synset}/{model}"
        visual, parts = _processed_shapenet(path, root)
        lo, hi = np.min([p.bounds[0] for p in parts], 0), np.max([p.bounds[1] for p in parts], 0)
        rng = np.random.default_rng(zlib.crc32(key.encode()))
        instances.append(_finish(key, SHAPENET_SYNSETS[synset], parts,
                                 np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, hi[2]]),
                                 rng, visual=visual))
    return instances


# --------------------------------------------------------------------------------------------
# Library and spawning.
# --------------------------------------------------------------------------------------------

class ObjectLibrary:
    """All instances available to the scene, and uniform sampling over classes then instances."""

    def __init__(self, classes: Sequence[str] | None = None, instances_per_class: int = 6,
                 shapenet_dir: str | os.PathLike | None = None, seed: int = 0) -> None:
        names = OBJECT_CLASSES if classes is None else tuple(classes)
        unknown = [c for c in names if c not in OBJECT_CLASSES]
        if unknown or not names:
            problem = f"unknown object classes {unknown}" if unknown else "no object classes"
            raise ValueError(f"{problem}; valid: {', '.join(OBJECT_CLASSES)}")
        if instances_per_class < 1:
            raise ValueError(f"instances_per_class must be >= 1, got {instances_per_class}")
        # Procedural instances are built when first drawn: a scene shows 3 of the 66, and
        # building them all took about 2 s of every process that made the env.
        self._by_class: dict[str, list[ObjectInstance | Callable[[], ObjectInstance]]] = {
            c: [partial(make_procedural_instance, c, i, seed) for i in range(instances_per_class)]
            for c in sorted(set(names))
        }
        if shapenet_dir is not None:
            for inst in load_shapenet(shapenet_dir, None if classes is None else names):
                self._by_class.setdefault(inst.class_name, []).append(inst)
        self.classes: list[str] = sorted(self._by_class)

    def _instance(self, class_name: str, index: int) -> ObjectInstance:
        entry = self._by_class[class_name][index]
        if not isinstance(entry, ObjectInstance):
            entry = self._by_class[class_name][index] = entry()
        return entry

    def instances(self, class_name: str | None = None) -> list[ObjectInstance]:
        """Instances of one class, or of all classes in class order."""
        if class_name is None:
            return [inst for c in self.classes for inst in self.instances(c)]
        if class_name not in self._by_class:
            raise ValueError(f"unknown object class {class_name!r}; "
                             f"this library has: {', '.join(self.classes)}")
        return [self._instance(class_name, i) for i in range(len(self._by_class[class_name]))]

    def sample(self, rng: np.random.Generator, n: int) -> list[ObjectInstance]:
        """n distinct instances: each draw picks a class uniformly, then one of its instances."""
        left = {c: list(range(len(v))) for c, v in self._by_class.items()}
        total = sum(len(v) for v in left.values())
        if not 0 <= n <= total:
            raise ValueError(f"cannot sample {n} distinct instances from a library of {total}")
        chosen = []
        for _ in range(n):
            open_classes = [c for c in self.classes if left[c]]
            class_name = open_classes[rng.integers(len(open_classes))]
            pool = left[class_name]
            chosen.append(self._instance(class_name, pool.pop(rng.integers(len(pool)))))
        return chosen


def _write_parts_obj(parts: Sequence[trimesh.Trimesh]) -> Path:
    """One OBJ with an ``o`` group per convex part (pybullet hulls each group separately).

    Named by content hash, so every process and reset reuses the same file.
    """
    lines, offset = [], 1
    for i, part in enumerate(parts):
        lines.append(f"o part{i}")
        lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in part.vertices]
        lines += [f"f {a} {b} {c}" for a, b, c in part.faces + offset]
        offset += len(part.vertices)
    return cached_obj("collision", "\n".join(lines) + "\n")


def _write_visual_obj(mesh: trimesh.Trimesh) -> Path:
    """The visual mesh as an OBJ with one normal per face (crisp low-poly shading).

    A file, not vertex lists (see :mod:`lamp_envs.cache`): the lists leaked about 0.7 MiB per
    ``LampPretrain-v0`` env.
    """
    flat = mesh.copy()
    flat.unmerge_vertices()
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in flat.vertices]
    lines += [f"vn {x:.6f} {y:.6f} {z:.6f}" for x, y, z in flat.face_normals]
    lines += [
        f"f {a}//{n} {b}//{n} {c}//{n}" for n, (a, b, c) in enumerate(flat.faces + 1, start=1)
    ]
    return cached_obj("visual", "\n".join(lines) + "\n")


def _inertia(instance: ObjectInstance) -> tuple[list[float], list[float]]:
    """(centre of mass, inertia diagonal in the object axes) of the convex pieces.

    The inertial frame keeps the object frame's axes, so the orientation pybullet reports for the
    base is the object's own; off-diagonal terms are dropped (small for these shapes).
    """
    volumes = np.array([p.volume for p in instance.collision_parts])
    centres = np.array([p.center_mass for p in instance.collision_parts])
    com = volumes @ centres / volumes.sum()
    inertia = np.zeros((3, 3))
    for part, vol, c in zip(instance.collision_parts, volumes, centres, strict=True):
        d = c - com  # parallel-axis theorem, unit density
        inertia += part.moment_inertia + vol * (d @ d * np.eye(3) - np.outer(d, d))
    inertia *= instance.mass / volumes.sum()
    return com.tolist(), np.maximum(np.diag(inertia), 1e-9).tolist()


def spawn_object(client_id: int, instance: ObjectInstance, position: Vec,
                 orientation_xyzw: Vec, shape_cache: dict) -> int:
    """Create a multibody for ``instance``; its object frame (bottom centre) goes to ``position``.

    Shapes are created once per (client, instance.key) and kept in ``shape_cache``, so resets
    never grow pybullet's shape tables. Clear the cache after ``resetSimulation``.
    Note that ``getBasePositionAndOrientation`` reports the centre of mass (the object frame's
    orientation, but its position offset by the instance's centre of mass).
    """
    entry_key = (client_id, instance.key)
    entry = shape_cache.get(entry_key)
    if entry is None:
        collision = pybullet.createCollisionShape(
            pybullet.GEOM_MESH, fileName=str(_write_parts_obj(instance.collision_parts)),
            physicsClientId=client_id)
        visual = pybullet.createVisualShape(
            pybullet.GEOM_MESH, fileName=str(_write_visual_obj(instance.visual)),
            rgbaColor=list(instance.rgba), physicsClientId=client_id)
        if collision < 0 or visual < 0:
            raise RuntimeError(f"pybullet could not create shapes for {instance.key}")
        entry = shape_cache[entry_key] = (collision, visual, _inertia(instance))
    collision, visual, (com, inertia) = entry
    body = pybullet.createMultiBody(
        baseMass=instance.mass, baseCollisionShapeIndex=collision,
        baseVisualShapeIndex=visual, basePosition=list(position),
        baseOrientation=list(orientation_xyzw), baseInertialFramePosition=com,
        physicsClientId=client_id)
    pybullet.changeDynamics(body, -1, lateralFriction=1.0, spinningFriction=0.001,
                            rollingFriction=0.0001, localInertiaDiagonal=inertia,
                            physicsClientId=client_id)
    return body
