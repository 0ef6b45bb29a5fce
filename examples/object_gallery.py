"""Render every object class (a few variants each) into one labelled PNG grid, to eyeball shapes.

    python examples/object_gallery.py --out /tmp/object_gallery.png

Each row is a class: close-ups of the first variants, then the first variant at the agent's 64x64
resolution. The last row shows random 3-object scenes from a front-camera-like viewpoint at 64x64.
"""

from __future__ import annotations

import argparse

import numpy as np
import pybullet
from PIL import Image, ImageDraw

from lamp_envs.objects import ObjectInstance, ObjectLibrary, spawn_object

LABEL_WIDTH = 80


def _render(client: int, eye: tuple, target: tuple, size: int) -> Image.Image:
    view = pybullet.computeViewMatrix(eye, target, (0, 0, 1), physicsClientId=client)
    proj = pybullet.computeProjectionMatrixFOV(50.0, 1.0, 0.02, 3.0, physicsClientId=client)
    _, _, rgb, _, _ = pybullet.getCameraImage(
        size, size, view, proj, renderer=pybullet.ER_TINY_RENDERER,
        lightDirection=(0.4, -0.6, 1.0), shadow=0, physicsClientId=client)
    return Image.fromarray(np.asarray(rgb, dtype=np.uint8).reshape(size, size, 4)[:, :, :3])


def _close_up(client: int, instance: ObjectInstance, cache: dict, size: int) -> Image.Image:
    """The instance alone, seen from the front-right and above, framed by its size."""
    body = spawn_object(client, instance, (0, 0, 0), (0, 0, 0, 1), cache)
    height = instance.visual.extents[2]
    reach = 1.1 * float(np.max(instance.visual.extents)) + 0.04
    target = (0.0, 0.0, height * 0.4)
    eye = (reach * 0.75, -reach * 0.55, height * 0.4 + reach * 0.7)
    image = _render(client, eye, target, size)
    pybullet.removeBody(body, physicsClientId=client)
    return image


def _scene(client: int, instances: list[ObjectInstance], cache: dict, rng: np.random.Generator,
           size: int) -> Image.Image:
    """Three objects spread over a 30x40 cm region, seen like the env's front camera."""
    spots = [(-0.1, -0.13), (0.05, 0.0), (-0.08, 0.14)]
    bodies = [spawn_object(client, inst, (x, y, 0.0),
                           pybullet.getQuaternionFromEuler((0, 0, rng.uniform(0, 2 * np.pi))),
                           cache)
              for inst, (x, y) in zip(instances, spots, strict=False)]
    image = _render(client, (0.7, 0.0, 0.62), (-0.25, 0.0, 0.05), 64)
    for body in bodies:
        pybullet.removeBody(body, physicsClientId=client)
    return image.resize((size, size), Image.NEAREST)


def gallery(library: ObjectLibrary, variants: int = 3, size: int = 160, scenes: int = 4,
            seed: int = 0) -> Image.Image:
    """The labelled grid described in the module docstring."""
    client = pybullet.connect(pybullet.DIRECT)
    table = pybullet.createVisualShape(pybullet.GEOM_BOX, halfExtents=(1, 1, 0.01),
                                       rgbaColor=(0.62, 0.5, 0.38, 1), physicsClientId=client)
    pybullet.createMultiBody(0, -1, table, (0, 0, -0.01), physicsClientId=client)
    cache: dict = {}
    rows = []
    for name in library.classes:
        instances = library.instances(name)[:variants]
        cells = [_close_up(client, inst, cache, size) for inst in instances]
        small = _close_up(client, instances[0], cache, 64).resize((size, size), Image.NEAREST)
        rows.append((name, cells + [small]))
    rng = np.random.default_rng(seed)
    rows.append(("scenes", [_scene(client, library.sample(rng, 3), cache, rng, size)
                            for _ in range(scenes)]))
    pybullet.disconnect(client)

    columns = max(len(cells) for _, cells in rows)
    grid = Image.new("RGB", (LABEL_WIDTH + columns * (size + 2), len(rows) * (size + 2)), "white")
    draw = ImageDraw.Draw(grid)
    for r, (name, cells) in enumerate(rows):
        y = r * (size + 2)
        draw.text((4, y + size // 2), name, fill="black")
        for c, cell in enumerate(cells):
            grid.paste(cell, (LABEL_WIDTH + c * (size + 2), y))
    return grid


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", type=int, default=3)
    parser.add_argument("--size", type=int, default=160)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--shapenet-dir", default=None, help="optional ShapeNet-layout folder")
    parser.add_argument("--out", default="object_gallery.png")
    args = parser.parse_args()
    library = ObjectLibrary(instances_per_class=args.variants, shapenet_dir=args.shapenet_dir,
                            seed=args.seed)
    gallery(library, args.variants, args.size, seed=args.seed).save(args.out)
    print(f"saved {len(library.classes)} classes to {args.out}")


if __name__ == "__main__":
    main()
