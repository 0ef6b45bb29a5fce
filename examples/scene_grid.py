"""Save a PNG grid of randomized pretraining scenes and of every downstream task, both cameras.

    python examples/scene_grid.py [--out scenes.png] [--size 128]
"""

import argparse

import lamp_envs
from lamp_envs.demo import scene_grid

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--out", default="scenes.png")
parser.add_argument("--size", type=int, default=128, help="camera resolution")
parser.add_argument("--pretrain-scenes", type=int, default=6)
args = parser.parse_args()
scene_grid(lamp_envs.ENV_IDS, args.pretrain_scenes, args.size).save(args.out)
print(f"wrote {args.out}")
