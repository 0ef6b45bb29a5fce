"""The envs' disk cache (``LAMP_ENVS_CACHE_DIR``, default ``~/.cache/lamp_envs``): ShapeNet
decompositions, textures, and the mesh and URDF files pybullet loads.

Meshes go to pybullet as files, never as vertex lists: ``createVisualShape(vertices=...)`` keeps
the Python lists it is given for the life of the process, which leaked memory with every env
built. A file named by its content is written once and shared by every process and reset.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO


def cache_dir() -> Path:
    """The cache's root folder."""
    root = os.environ.get("LAMP_ENVS_CACHE_DIR") or Path.home() / ".cache" / "lamp_envs"
    return Path(root)


def write_atomically(path: Path, write: Callable[[IO[bytes]], object]) -> None:
    """``write(file)`` into a temporary sibling of ``path``, then rename it over ``path``:
    processes sharing the cache never read half a file, and a failed write leaves none."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as file:
            write(file)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def cached_text(kind: str, text: str, suffix: str) -> Path:
    """``text`` in the cache as ``KIND/<content hash><suffix>``, written once."""
    path = cache_dir() / kind / f"{hashlib.sha1(text.encode()).hexdigest()}{suffix}"
    if not path.exists():
        write_atomically(path, lambda file: file.write(text.encode()))
    return path


def cached_obj(kind: str, text: str) -> Path:
    """A mesh file's ``text`` in the cache as ``KIND/<content hash>.obj``, written once."""
    return cached_text(kind, text, ".obj")


__all__ = ["cache_dir", "cached_obj", "cached_text", "write_atomically"]
