"""An object instance (geometry, appearance, mass, grasp point), the constants of the
library, and how convex parts become an instance in the object frame."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import trimesh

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
