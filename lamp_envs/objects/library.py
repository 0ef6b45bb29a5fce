"""The object library (classes drawn uniformly, then instances) and spawning an instance in
pybullet."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path

import numpy as np
import pybullet
import trimesh

from lamp_envs.cache import cached_obj
from lamp_envs.checks import check_choice, check_choices
from lamp_envs.objects.instance import OBJECT_CLASSES, ObjectInstance, Vec
from lamp_envs.objects.procedural import make_procedural_instance
from lamp_envs.objects.shapenet import load_shapenet


class ObjectLibrary:
    """All instances available to the scene, and uniform sampling over classes then instances."""

    def __init__(self, classes: Sequence[str] | None = None, instances_per_class: int = 6,
                 shapenet_dir: str | os.PathLike | None = None, seed: int = 0) -> None:
        names = OBJECT_CLASSES if classes is None else tuple(classes)
        if not names:
            raise ValueError(f"no object classes; valid: {', '.join(OBJECT_CLASSES)}")
        check_choices("object class", names, OBJECT_CLASSES)
        if instances_per_class < 1:
            raise ValueError(f"instances_per_class must be >= 1, got {instances_per_class}")
        # Procedural instances are built when first drawn: a scene shows 3 of the 66, so a
        # process builds only the few its scenes draw.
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
        check_choice("object class", class_name, self.classes)
        return [self._instance(class_name, i) for i in range(len(self._by_class[class_name]))]

    @property
    def size(self) -> int:
        """How many instances the library holds (none is built to count them)."""
        return sum(len(entries) for entries in self._by_class.values())

    def sample(self, rng: np.random.Generator, n: int) -> list[ObjectInstance]:
        """n distinct instances: each draw picks a class uniformly, then one of its instances."""
        if not 0 <= n <= self.size:
            raise ValueError(f"cannot sample {n} distinct instances from a library of {self.size}")
        left = {c: list(range(len(v))) for c, v in self._by_class.items()}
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

    A file, not vertex lists (see :mod:`lamp_envs.cache`): pybullet keeps vertex lists for the
    life of the process, so every env built would grow it.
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
