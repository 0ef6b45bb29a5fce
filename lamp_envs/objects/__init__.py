"""Object library of the domain-randomised pretraining scene (LAMP).

Every episode of the pretraining scene places a few objects drawn from 11 everyday classes. Each
class has procedurally varied instances (shape parameters, scale, colour) built as unions of
convex primitives with trimesh, so the collision model is exactly convex piece by piece and the
visual mesh is their concatenation (low-poly, because TinyRenderer cost grows per triangle).
A folder in ShapeNet's layout can add real models, decomposed into convex pieces once and cached.

Every instance carries a ``grasp_point``: the centre of a feature 1.5-5 cm across in every
horizontal direction (a knob, a post, a handle loop, a narrow rim) that stands clear of the rest
of the object, so a top-down Panda grasp closes on it whatever the object's yaw.

    instance.py    ObjectInstance, the classes and constants, parts -> an instance
    primitives.py  the convex primitives every builder composes
    procedural.py  the 11 classes' builders, make_procedural_instance
    shapenet.py    ShapeNet models, decomposed and cached (load_shapenet)
    library.py     ObjectLibrary and spawn_object
"""

from lamp_envs.objects.instance import (
    MAX_VISUAL_FACES,
    OBJECT_CLASSES,
    SHAPENET_LAYOUT,
    SHAPENET_SIZE,
    SHAPENET_SYNSETS,
    ObjectInstance,
)
from lamp_envs.objects.library import ObjectLibrary, spawn_object
from lamp_envs.objects.procedural import make_procedural_instance
from lamp_envs.objects.shapenet import load_shapenet

__all__ = [
    "MAX_VISUAL_FACES",
    "OBJECT_CLASSES",
    "SHAPENET_LAYOUT",
    "SHAPENET_SIZE",
    "SHAPENET_SYNSETS",
    "ObjectInstance",
    "ObjectLibrary",
    "load_shapenet",
    "make_procedural_instance",
    "spawn_object",
]
