"""Visual domain randomization of the tabletop scene, after LAMP's pretraining setup.

LAMP pretrains in 96 fixed domain-randomized environments whose table, walls and floor are
overlaid with Ego4D textures, and keeps the default look with probability 0.2. Ego4D is not
available here, so the texture bank holds deterministic procedural textures (wood, tiles,
stripes, ...: :mod:`lamp_envs.textures`) plus, optionally, every image of a user folder (e.g.
Ego4D crops).

Everything is a pure function of its seeds so that the bank and the environments are identical
in every subprocess of a vector env. pybullet's ``loadTexture`` needs a file, so textures are
written lazily as PNGs into a cache folder.

Textured surfaces need UVs in metres (:func:`lamp_envs.sim.box_mesh`): TinyRenderer maps a
``GEOM_BOX`` face to a fixed cell of the texture whatever the box's size.
"""

from __future__ import annotations

import hashlib
import operator
import os
import shutil
import tempfile
import weakref
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from lamp_envs.cache import write_atomically
from lamp_envs.textures import TEXTURE_KINDS, procedural_texture

SURFACES: tuple[str, ...] = ("table", "walls", "floor")
IMAGE_EXTENSIONS: tuple[str, ...] = (".png", ".jpg", ".jpeg", ".bmp")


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
                write_atomically(target, lambda f: Image.fromarray(img).save(f, format="PNG"))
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
