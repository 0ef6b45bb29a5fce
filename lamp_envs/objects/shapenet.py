"""ShapeNet models: normalised, simplified, convex-decomposed once and cached on disk."""

from __future__ import annotations

import hashlib
import os
import tempfile
import zlib
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pybullet
import trimesh

from lamp_envs.cache import cache_dir, write_atomically
from lamp_envs.objects.instance import (
    _CACHE_VERSION,
    MAX_VISUAL_FACES,
    SHAPENET_LAYOUT,
    SHAPENET_SIZE,
    SHAPENET_SYNSETS,
    ObjectInstance,
    _finish,
)
from lamp_envs.objects.primitives import _X, _hull
from lamp_envs.quiet import quiet_fds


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


def _decompose_vhacd(mesh: trimesh.Trimesh) -> list[trimesh.Trimesh]:
    # V-HACD crawls (seconds instead of a fraction) when faces lie on its voxel grid, as a flat
    # bottom at the bounding box always does: decompose a slightly turned copy, turn pieces back.
    turn = trimesh.transformations.euler_matrix(0.3, 0.2, 0.1)
    with tempfile.TemporaryDirectory() as tmp:
        src, dst, log = (Path(tmp) / name for name in ("in.obj", "out.obj", "log.txt"))
        mesh.copy().apply_transform(turn).export(src)
        with quiet_fds((1,)):  # V-HACD prints to stdout, not its log file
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
    write_atomically(cache, lambda file: np.savez(file, **_pack([visual] + parts)))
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
