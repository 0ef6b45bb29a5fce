"""Class builders: each draws shape parameters from rng and returns (convex parts, grasp
point) in an arbitrary frame; ``_finish()`` moves them to the object frame."""

from __future__ import annotations

import zlib
from collections.abc import Callable

import numpy as np
import trimesh

from lamp_envs.checks import check_choice
from lamp_envs.objects.instance import OBJECT_CLASSES, ObjectInstance, _finish
from lamp_envs.objects.primitives import (
    _X,
    _Y,
    _Z,
    _arc_bricks,
    _arch,
    _box,
    _circle,
    _cylinder,
    _dome,
    _frustum,
    _hull,
    _oriented_box,
    _prism,
    _rect,
    _rod,
    _sphere_bricks,
)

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


def make_procedural_instance(class_name: str, index: int, seed: int = 0) -> ObjectInstance:
    """Build instance ``index`` of a class; the same (class, index, seed) gives the same object."""
    check_choice("object class", class_name, OBJECT_CLASSES)
    # crc32, unlike hash(), is stable across processes.
    rng = np.random.default_rng([seed, zlib.crc32(class_name.encode()), index])
    parts, grasp = _BUILDERS[class_name](rng)
    return _finish(f"{class_name}/{index}", class_name, parts, grasp, rng)
