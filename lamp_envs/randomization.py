"""Visual domain randomization of the tabletop scene, after LAMP's pretraining setup.

LAMP pretrains in 96 fixed domain-randomized environments whose table, walls and floor are
overlaid with Ego4D textures, and keeps the default look with probability 0.2. Ego4D is not
available here, so the texture bank holds deterministic procedural textures (wood, tiles,
stripes, ...) plus, optionally, every image of a user folder (e.g. Ego4D crops).

Everything is a pure function of its seeds so that the bank and the environments are identical
in every subprocess of a vector env. pybullet's ``loadTexture`` needs a file, so textures are
written lazily as PNGs into a cache folder.

Textured surfaces need UVs in metres (:func:`lamp_envs.sim.box_mesh`): TinyRenderer maps a
``GEOM_BOX`` face to a fixed cell of the texture whatever the box's size.
"""

from __future__ import annotations

import colorsys
import hashlib
import operator
import os
import shutil
import tempfile
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

TEXTURE_KINDS: tuple[str, ...] = ("noise", "stripes", "checker", "tiles", "wood", "gradient")
SURFACES: tuple[str, ...] = ("table", "walls", "floor")
IMAGE_EXTENSIONS: tuple[str, ...] = (".png", ".jpg", ".jpeg", ".bmp")

Rgb = np.ndarray  # float colour(s) in [0, 1], last axis of length 3


# ---------------------------------------------------------------------------------------------
# Procedural textures: every generator maps (rng, x, y) with x, y in [0, 1) to a float RGB image.
# ---------------------------------------------------------------------------------------------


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
    if kind not in _GENERATORS:
        raise ValueError(f"unknown texture kind {kind!r}; expected one of {TEXTURE_KINDS}")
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


# ---------------------------------------------------------------------------------------------
# Texture bank
# ---------------------------------------------------------------------------------------------


def _load_square_image(path: Path, size: int) -> np.ndarray:
    """Centre-crop an image to a square and resize it, so photos of any shape can be used."""
    try:
        with Image.open(path) as im:
            im = im.convert("RGB")
    except (OSError, UnidentifiedImageError) as err:
        raise ValueError(f"cannot read texture image {path}: {err}") from err
    w, h = im.size
    side = min(w, h)
    left, top = (w - side) // 2, (h - side) // 2
    im = im.crop((left, top, left + side, top + side)).resize((size, size), Image.BILINEAR)
    return np.asarray(im, dtype=np.uint8)


def _image_files(image_dir: str | os.PathLike) -> list[Path]:
    """The sorted image files of `image_dir` (sorted so every process indexes them alike),
    checked to be readable images."""
    folder = Path(image_dir).expanduser()
    accepted = ", ".join(IMAGE_EXTENSIONS)
    if not folder.is_dir():
        raise ValueError(f"texture folder {folder} does not exist or is not a directory "
                         f"(expected a folder of {accepted} images)")
    files = sorted(p for p in folder.iterdir()
                   if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS)
    if not files:
        raise ValueError(f"texture folder {folder} contains no image with an accepted "
                         f"extension ({accepted})")
    for path in files:  # decoded once here: a truncated file must fail now, not at a reset
        try:
            with Image.open(path) as image:
                image.load()
        except (OSError, UnidentifiedImageError, SyntaxError) as err:
            raise ValueError(f"texture folder {folder}: cannot read image {path.name} "
                             f"(accepted extensions: {accepted}): {err}") from err
    return files


def _remove_own_dir(folder: str, owner_pid: int) -> None:
    """Delete a bank's private folder, but not from a forked child that inherited the bank."""
    if os.getpid() == owner_pid:
        shutil.rmtree(folder, ignore_errors=True)


class TextureBank:
    """A fixed, indexable list of textures: `n_procedural` procedural ones (kinds cycled) first,
    then every image of `image_dir`.

    Textures are generated and written to PNG on first use, so construction is cheap. Without
    `cache_dir`, PNGs go to a private temporary folder removed when the bank is garbage
    collected or the process exits (a forked child never deletes it; an unpickled copy gets its
    own). With a shared `cache_dir`, file names are hashes of the pixels and files are written
    atomically, so concurrent processes never see partial files nor disagree about contents.
    """

    def __init__(
        self,
        n_procedural: int = 120,
        image_dir: str | os.PathLike | None = None,
        size: int = 128,
        seed: int = 0,
        cache_dir: str | os.PathLike | None = None,
    ) -> None:
        self.n_procedural, self.size, self.seed = map(operator.index, (n_procedural, size, seed))
        if self.n_procedural < 0:
            raise ValueError(f"n_procedural must be >= 0, got {n_procedural}")
        if self.size < 8:
            raise ValueError(f"size must be at least 8 pixels, got {size}")
        if self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed}")
        self.image_files: list[Path] = [] if image_dir is None else _image_files(image_dir)
        if len(self) == 0:
            raise ValueError("the texture bank is empty: set n_procedural > 0 or an image_dir")
        self._owns_cache = cache_dir is None
        self._init_cache(cache_dir)

    def _init_cache(self, cache_dir: str | os.PathLike | None) -> None:
        if cache_dir is None:
            cache_dir = tempfile.mkdtemp(prefix="lamp_textures_")
            weakref.finalize(self, _remove_own_dir, cache_dir, os.getpid())
        self.cache_dir = Path(cache_dir).expanduser()
        self.cache_dir.mkdir(parents=True, exist_ok=True)
        self._images: dict[int, np.ndarray] = {}
        self._paths: dict[int, str] = {}

    def __getstate__(self) -> dict:
        # Sent to a subprocess: drop the caches, and the private folder, which the parent deletes.
        state = self.__dict__ | {"_images": {}, "_paths": {}}
        if self._owns_cache:
            state["cache_dir"] = None
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._init_cache(state["cache_dir"])

    def __len__(self) -> int:
        return self.n_procedural + len(self.image_files)

    def kind(self, index: int) -> str:
        """The procedural kind of texture `index`, or ``"image"`` for a user image."""
        index = self._check(index)
        return TEXTURE_KINDS[index % len(TEXTURE_KINDS)] if index < self.n_procedural else "image"

    def texture_seed(self, index: int) -> int:
        """The seed of procedural texture `index`, derived from the bank seed and the index."""
        return int(np.random.SeedSequence([self.seed, self._check(index)]).generate_state(1)[0])

    def image(self, index: int) -> np.ndarray:
        """Texture `index` as ``uint8 (size, size, 3)`` (read-only; generated once, then cached)."""
        index = self._check(index)
        if index not in self._images:
            if index < self.n_procedural:
                img = procedural_texture(self.kind(index), self.texture_seed(index), self.size)
            else:
                img = _load_square_image(self.image_files[index - self.n_procedural], self.size)
            img.flags.writeable = False
            self._images[index] = img
        return self._images[index]

    def path(self, index: int) -> str:
        """Path of texture `index` as a PNG file, written on first request."""
        index = self._check(index)
        if index not in self._paths:
            img = self.image(index)
            digest = hashlib.sha1(img.tobytes() + repr(img.shape).encode()).hexdigest()[:20]
            target = self.cache_dir / f"{digest}.png"
            if not target.exists():
                fd, tmp = tempfile.mkstemp(dir=self.cache_dir, suffix=".png.tmp")
                try:
                    with os.fdopen(fd, "wb") as f:
                        Image.fromarray(img).save(f, format="PNG")
                    os.replace(tmp, target)
                except BaseException:
                    Path(tmp).unlink(missing_ok=True)
                    raise
            self._paths[index] = str(target)
        return self._paths[index]

    def _check(self, index: int) -> int:
        index = operator.index(index)
        if not 0 <= index < len(self):
            raise IndexError(f"texture index {index} out of range for a bank of {len(self)}")
        return index


# ---------------------------------------------------------------------------------------------
# Scene looks
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SceneLook:
    """Which bank texture covers each surface; ``None`` keeps that surface's default look."""

    table: int | None
    walls: int | None
    floor: int | None

    @property
    def is_default(self) -> bool:
        return self.table is None and self.walls is None and self.floor is None


DEFAULT_LOOK = SceneLook(None, None, None)


def fixed_environments(bank_size: int, n: int = 96, seed: int = 0) -> list[SceneLook]:
    """`n` distinct looks, each surface textured, drawn deterministically from `seed`
    (LAMP's fixed set of 96 randomized pretraining environments)."""
    bank_size, n = operator.index(bank_size), operator.index(n)
    if bank_size < 1:
        raise ValueError(f"bank_size must be >= 1, got {bank_size}")
    combinations = bank_size ** len(SURFACES)
    if not 0 <= n <= combinations:
        raise ValueError(f"cannot draw {n} distinct looks from a bank of {bank_size} textures "
                         f"({combinations} combinations)")
    codes = np.random.default_rng(seed).choice(combinations, size=n, replace=False)
    indices = np.unravel_index(codes, (bank_size,) * len(SURFACES))
    return [SceneLook(*(int(i[k]) for i in indices)) for k in range(n)]


class LookSampler:
    """Per-episode look: the default one with probability `default_probability`, otherwise one
    of `n_environments` fixed randomized environments, uniformly."""

    def __init__(
        self,
        bank: TextureBank,
        n_environments: int = 96,
        default_probability: float = 0.2,
        seed: int = 0,
    ) -> None:
        if len(bank) < 1:
            raise ValueError("the texture bank is empty")
        if operator.index(n_environments) < 1:
            raise ValueError(f"n_environments must be >= 1, got {n_environments}")
        if not 0.0 <= default_probability <= 1.0:
            raise ValueError(f"default_probability must be in [0, 1], got {default_probability}")
        self.bank = bank
        self.default_probability = float(default_probability)
        self.environments: list[SceneLook] = fixed_environments(len(bank), n_environments, seed)

    def sample(self, rng: np.random.Generator) -> tuple[int, SceneLook]:
        """``(-1, DEFAULT_LOOK)`` or ``(k, environments[k])``."""
        if rng.random() < self.default_probability:
            return -1, DEFAULT_LOOK
        k = int(rng.integers(len(self.environments)))
        return k, self.environments[k]


# ---------------------------------------------------------------------------------------------
# Geometry helper for textured surfaces
# ---------------------------------------------------------------------------------------------

# Per face: outward normal and u direction; v = normal x u, so that (u, v, normal) is right-handed:
# seen from outside, u points right and v up (v = +z on vertical faces, so images stand upright).
