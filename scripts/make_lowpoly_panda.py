"""Regenerate ``lamp_envs/assets/panda/*.obj``: the Panda's visual meshes for TinyRenderer.

TinyRenderer's cost is per triangle: the stock visual meshes hold about 100k triangles, the
convex collision meshes about 3.5k. This replaces each collision mesh of pybullet_data's Panda
(Apache-2.0, see ``LICENSE.txt`` beside the meshes) by the convex hull of a farthest-point
subset of its vertices: convex, closed and consistently wound, so TinyRenderer draws it whole.

    python scripts/make_lowpoly_panda.py
"""

from __future__ import annotations

import argparse
import os

import numpy as np
import pybullet_data
import trimesh

OUT = os.path.join(os.path.dirname(__file__), "..", "lamp_envs", "assets", "panda")


def farthest_points(points: np.ndarray, n: int) -> np.ndarray:
    """``n`` points spread over the set: each the farthest from those already chosen."""
    chosen = [int(np.argmax(np.linalg.norm(points - points.mean(0), axis=1)))]
    distance = np.linalg.norm(points - points[chosen[0]], axis=1)
    while len(chosen) < min(n, len(points)):
        chosen.append(int(np.argmax(distance)))
        distance = np.minimum(distance, np.linalg.norm(points - points[chosen[-1]], axis=1))
    return points[chosen]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vertices", type=int, default=64, help="hull vertices per link")
    args = parser.parse_args()
    source = os.path.join(pybullet_data.getDataPath(), "franka_panda", "meshes", "collision")
    total = 0
    for name in sorted(os.listdir(source)):
        if not name.endswith(".obj"):
            continue
        mesh = trimesh.load(os.path.join(source, name), force="mesh")
        mesh = trimesh.convex.convex_hull(farthest_points(mesh.vertices, args.vertices))
        mesh.export(os.path.join(OUT, name), include_normals=False)
        total += len(mesh.faces)
        print(f"{name}: {len(mesh.faces)} triangles")
    print(f"total {total} triangles")


if __name__ == "__main__":
    main()
