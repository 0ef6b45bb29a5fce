"""Procedural textures of the randomized scene: every generator maps (rng, x, y), with x, y in
[0, 1), to a float RGB image; :func:`procedural_texture` turns one into a deterministic uint8
texture of a kind and seed (:mod:`lamp_envs.randomization` banks them)."""

from __future__ import annotations

import colorsys
import operator
from collections.abc import Callable

import numpy as np

from lamp_envs.checks import check_choice

TEXTURE_KINDS: tuple[str, ...] = ("noise", "stripes", "checker", "tiles", "wood", "gradient")

Rgb = np.ndarray  # float colour(s) in [0, 1], last axis of length 3


def _colour(
    rng: np.random.Generator,
    hue: float | None = None,
    sat: tuple[float, float] = (0.15, 0.8),
    val: tuple[float, float] = (0.25, 0.95),
) -> Rgb:
    """A random colour; hue, saturation and value ranges let callers keep it plausible."""
    h = rng.random() if hue is None else hue % 1.0
    return np.array(colorsys.hsv_to_rgb(h, rng.uniform(*sat), rng.uniform(*val)), np.float32)


def _palette(rng: np.random.Generator, n: int) -> list[Rgb]:
    """n colours around one random hue (analogous or complementary) whose brightness alternates
    between light and dark, so patterns stay visible."""
    hue, spread = rng.random(), rng.choice([0.03, 0.1, 0.5])
    light = rng.random() < 0.5
    colours = []
    for i in range(n):
        val = (0.65, 0.95) if (i % 2 == 0) == light else (0.2, 0.5)
        colours.append(_colour(rng, hue + spread * i, val=val))
    return colours


def _mix(t: np.ndarray, c0: Rgb, c1: Rgb) -> np.ndarray:
    """Blend two colours with a [0, 1] field."""
    return c0 + t[..., None] * (c1 - c0)


def _rotate(x: np.ndarray, y: np.ndarray, angle: float) -> tuple[np.ndarray, np.ndarray]:
    c, s = float(np.cos(angle)), float(np.sin(angle))
    return c * x + s * y, c * y - s * x


def _smooth_noise(rng: np.random.Generator, size: int, cells: tuple[float, float]) -> np.ndarray:
    """Value noise in [0, 1] with about `cells` (rows, columns) features, by separable lerp."""
    out = rng.random((int(np.ceil(cells[0])) + 2, int(np.ceil(cells[1])) + 2), np.float32)
    for axis, n in enumerate(cells):
        t = (np.arange(size, dtype=np.float32) + 0.5) * np.float32(n / size)
        i = t.astype(int)
        f = t - np.floor(t)
        f = f * f * (3.0 - 2.0 * f)
        shape = (-1, 1) if axis == 0 else (1, -1)
        lo, hi = np.take(out, i, axis=axis), np.take(out, i + 1, axis=axis)
        out = lo + (hi - lo) * f.reshape(shape)
    return out


def _fractal_noise(
    rng: np.random.Generator, size: int, cells: float, octaves: int = 4, aspect: float = 1.0
) -> np.ndarray:
    """Sum of octaves of value noise, normalised to [0, 1]; `aspect` stretches it along x."""
    total = np.zeros((size, size), np.float32)
    for octave in range(octaves):
        scale = cells * 2.0**octave
        total += 0.5**octave * _smooth_noise(rng, size, (scale, max(scale / aspect, 1.0)))
    total -= total.min()
    return total / max(total.max(), 1e-9)


def _grain(rng: np.random.Generator, size: int, amount: float) -> np.ndarray:
    """Per-pixel brightness jitter, so flat regions don't look computer-generated."""
    return 1.0 + amount * (rng.random((size, size, 1), np.float32) - 0.5)


def _noise_texture(rng: np.random.Generator, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Plaster, concrete, marble or speckled-stone looks."""
    size = x.shape[0]
    c0, c1 = _palette(rng, 2)
    style = rng.integers(3)
    field = _fractal_noise(rng, size, rng.uniform(2, 8), octaves=5)
    if style == 1:  # marble veins: sharp sine of a noise-warped coordinate
        u, _ = _rotate(x, y, rng.uniform(0, np.pi))
        field = np.abs(np.sin(np.pi * (rng.uniform(2, 6) * u + rng.uniform(2, 5) * field))) ** 0.3
    img = _mix(field, c0, c1)
    if style == 2:  # terrazzo / carpet speckles
        speckle = rng.random(x.shape) < rng.uniform(0.02, 0.12)
        img[speckle] = _colour(rng)
    return img * _grain(rng, size, 0.1)


def _stripes_texture(rng: np.random.Generator, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Wallpaper-like bands: several colours, random widths, direction and sharpness."""
    size = x.shape[0]
    u, _ = _rotate(x, y, rng.choice([0.0, np.pi / 2, np.pi / 4, rng.uniform(0, np.pi)]))
    colours = np.array(_palette(rng, int(rng.integers(2, 5))))
    widths = rng.uniform(0.3, 1.0, len(colours))
    edges = np.cumsum(widths) / widths.sum()
    phase = (u * int(rng.integers(2, 14))) % 1.0
    band = np.searchsorted(edges, phase, side="right").clip(max=len(colours) - 1)
    img = colours[band]
    if rng.random() < 0.4:  # soft stripes: blend towards a sinusoid
        soft = 0.5 + 0.5 * np.sin(2 * np.pi * phase)
        img = 0.5 * img + 0.5 * _mix(soft, colours[0], colours[-1])
    return img * _grain(rng, size, 0.08)


def _checker_texture(rng: np.random.Generator, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Checkerboard floors: cell count, rotation and contrast vary."""
    size = x.shape[0]
    u, v = _rotate(x, y, rng.choice([0.0, 0.0, np.pi / 4, rng.uniform(0, np.pi)]))
    cells = int(rng.integers(2, 12))
    parity = (np.floor(u * cells) + np.floor(v * cells)) % 2
    c0, c1 = _palette(rng, 2)
    if rng.random() < 0.5:  # classic high-contrast light/dark checker
        c0, c1 = c0 * 0.35, np.clip(c1 * 1.6, 0, 1)
    shading = 0.85 + 0.3 * _fractal_noise(rng, size, 4, octaves=3)
    return _mix(parity, c0, c1) * shading[..., None] * _grain(rng, size, 0.06)


def _tiles_texture(rng: np.random.Generator, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Square tiles or bricks separated by grout, each tile with its own tint."""
    size = x.shape[0]
    if rng.random() < 0.5:
        x, y = y, x
    rows = int(rng.integers(3, 12))
    cols = rows if rng.random() < 0.5 else max(1, rows // 2)  # square tiles or bricks
    row = np.floor(y * rows)
    xs = x * cols + (row % 2) * float(rng.choice([0.0, 0.5]))
    col = np.floor(xs)
    grout_width = rng.uniform(0.03, 0.1)
    grout = ((xs % 1.0) < grout_width * cols / rows) | ((y * rows % 1.0) < grout_width)
    base = _colour(rng)
    tint = rng.uniform(0.75, 1.15, (rows + 1, cols + 2)).astype(np.float32)
    tint = tint[row.astype(int), col.astype(int)]
    mottle = 0.9 + 0.2 * _fractal_noise(rng, size, 6, octaves=3)
    img = base * (tint * mottle)[..., None]
    img[grout] = _colour(rng, sat=(0.0, 0.15), val=(0.2, 0.9))
    return img * _grain(rng, size, 0.08)


def _wood_texture(rng: np.random.Generator, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Wood grain, optionally as planks: noise-warped growth rings stretched along the grain."""
    size = x.shape[0]
    if rng.random() < 0.5:
        x, y = y, x  # grain vertical or horizontal
    planks = int(rng.choice([1, 1, 2, 3, 4, 6]))
    plank = np.floor(y * planks).astype(int)
    offset = rng.uniform(0, 10, planks + 1).astype(np.float32)[plank]
    warp = _fractal_noise(rng, size, 2, octaves=3, aspect=4.0)
    rings = (rng.uniform(5, 18) * y + rng.uniform(0.5, 2.0) * warp + offset) % 1.0
    rings = rings ** rng.uniform(2, 5)  # thin dark late-wood, wide light early-wood
    streaks = _fractal_noise(rng, size, 24, octaves=2, aspect=12.0)
    light = _colour(rng, rng.uniform(0.04, 0.11), sat=(0.35, 0.75), val=(0.5, 0.95))
    if rng.random() < 0.1:  # painted / bleached wood
        light = _colour(rng, sat=(0.0, 0.25), val=(0.6, 0.95))
    dark = light * rng.uniform(0.4, 0.7)
    img = _mix(np.clip(0.75 * rings + 0.35 * streaks, 0, 1), light, dark)
    img *= rng.uniform(0.85, 1.1, planks + 1).astype(np.float32)[plank][..., None]
    if planks > 1:  # dark seams between planks
        img[(y * planks % 1.0) < 0.012 * planks] *= 0.4
    return img * _grain(rng, size, 0.05)


def _gradient_texture(rng: np.random.Generator, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Linear or radial colour ramps with a faint cloudy variation, like lit or painted walls."""
    size = x.shape[0]
    if rng.random() < 0.6:
        t, _ = _rotate(x - 0.5, y - 0.5, rng.uniform(0, 2 * np.pi))
        t = t + 0.5
    else:
        cx, cy = rng.uniform(0, 1), rng.uniform(0, 1)
        t = np.hypot(x - cx, y - cy) / rng.uniform(0.5, 1.2)
    t = np.clip(t + 0.15 * (_fractal_noise(rng, size, 3, octaves=3) - 0.5), 0, 1)
    stops = np.array(_palette(rng, int(rng.integers(2, 4))))
    pos = t * (len(stops) - 1)
    i = np.minimum(pos.astype(int), len(stops) - 2)
    frac = pos - i.astype(np.float32)
    img = stops[i] + frac[..., None] * (stops[i + 1] - stops[i])
    return img * _grain(rng, size, 0.06)


_GENERATORS: dict[str, Callable[[np.random.Generator, np.ndarray, np.ndarray], np.ndarray]] = {
    "noise": _noise_texture,
    "stripes": _stripes_texture,
    "checker": _checker_texture,
    "tiles": _tiles_texture,
    "wood": _wood_texture,
    "gradient": _gradient_texture,
}
assert tuple(_GENERATORS) == TEXTURE_KINDS


def procedural_texture(kind: str, seed: int, size: int = 128) -> np.ndarray:
    """A deterministic ``uint8 (size, size, 3)`` texture of `kind`; colours, scale and
    orientation vary with `seed`. Seeding does not use ``hash()``, so it is stable across
    processes."""
    check_choice("texture kind", kind, TEXTURE_KINDS)
    seed, size = operator.index(seed), operator.index(size)
    if seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed}")
    if size < 8:
        raise ValueError(f"size must be at least 8 pixels, got {size}")
    rng = np.random.default_rng([TEXTURE_KINDS.index(kind), seed])
    coords = (np.arange(size, dtype=np.float32) + 0.5) / size
    x, y = np.meshgrid(coords, coords)
    img = _GENERATORS[kind](rng, x, y)
    return (np.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


__all__ = ["TEXTURE_KINDS", "procedural_texture"]
