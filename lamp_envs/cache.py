"""The envs' disk cache (``LAMP_ENVS_CACHE_DIR``, default ``~/.cache/lamp_envs``): ShapeNet
decompositions and the mesh files pybullet loads.

Meshes go to pybullet as files, never as vertex lists: ``createVisualShape(vertices=...)`` keeps
the Python lists it is given for the life of the process, which leaked memory with every env
built. A file named by its content is written once and shared by every process and reset.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path


def cache_dir() -> Path:
    """The cache's root folder."""
    root = os.environ.get("LAMP_ENVS_CACHE_DIR") or Path.home() / ".cache" / "lamp_envs"
    return Path(root)


def cached_obj(kind: str, text: str) -> Path:
    """``text`` in the cache as ``KIND/<content hash>.obj``, written atomically once."""
    path = cache_dir() / kind / f"{hashlib.sha1(text.encode()).hexdigest()}.obj"
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile("w", dir=path.parent, suffix=".obj", delete=False) as f:
            f.write(text)
        os.replace(f.name, path)
    return path


__all__ = ["cache_dir", "cached_obj"]
