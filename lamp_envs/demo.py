"""The suite at a glance: roll out every scripted expert, save a picture of the scenes and a table.

``lamp-envs-demo`` (or ``python -m lamp_envs.demo``) writes into ``--out`` (default
``lamp_demo/``): ``scenes.png``, a grid of every env from the front and wrist cameras (several
randomized pretraining scenes first), and ``expert_success.csv`` / ``.md``, each expert's success
rate over seeded episodes.
"""

from __future__ import annotations

import argparse
import csv
import os
import time
from collections.abc import Sequence

import gymnasium as gym
import numpy as np
from PIL import Image, ImageDraw
from tqdm import tqdm

import lamp_envs
from lamp_envs.arguments import positive_int
from lamp_envs.checks import check_choices


def expert_episode(env: gym.Env, seed: int, until_success: bool = False) -> tuple[bool, int]:
    """Run the scripted expert for one episode; returns (success, steps)."""
    expert = lamp_envs.make_expert(env)
    obs, info = env.reset(seed=seed)
    steps, done = 0, False
    while not done and not (until_success and info["is_success"]):
        obs, _, terminated, truncated, info = env.step(expert(obs))
        steps += 1
        done = terminated or truncated
    return bool(info["is_success"]), steps


def expert_success_rate(
    env_id: str, episodes: int, first_seed: int = 1000, progress: tqdm | None = None
) -> dict:
    """Success rate of ``env_id``'s expert over seeds ``first_seed, first_seed + 1, ...``."""
    env = gym.make(env_id)
    successes, steps, start = 0, 0, time.perf_counter()
    for seed in range(first_seed, first_seed + episodes):
        success, n = expert_episode(env, seed)
        successes += success
        steps += n
        if progress is not None:
            progress.update(1)
    env.close()
    seconds = time.perf_counter() - start
    return {
        "env_id": env_id,
        "episodes": episodes,
        "success_rate": successes / episodes,
        "steps_per_second": steps / seconds,
    }


def scene_views(
    env_id: str, seed: int, image_size: int = 128, expert_steps: int = 12
) -> np.ndarray:
    """Front and wrist images side by side, a few expert steps into a seeded episode."""
    env = gym.make(env_id, image_size=image_size)
    expert = lamp_envs.make_expert(env)
    obs, _ = env.reset(seed=seed)
    for _ in range(expert_steps):
        obs, *_ = env.step(expert(obs))
    env.close()
    return np.concatenate([obs["image_front"], obs["image_wrist"]], axis=1)


def scene_grid(
    env_ids: Sequence[str], pretrain_scenes: int = 4, image_size: int = 128, columns: int = 3
) -> Image.Image:
    """A labelled grid: randomized pretraining scenes, then every other env (front | wrist)."""
    tiles = []
    for env_id in env_ids:
        seeds = range(pretrain_scenes) if env_id == lamp_envs.PRETRAIN_ENV_ID else [0]
        tiles += [(f"{env_id} seed {s}", scene_views(env_id, s, image_size)) for s in seeds]
    label_height = 16
    tile_w, tile_h = 2 * image_size, image_size + label_height
    rows = -(-len(tiles) // columns)
    grid = Image.new("RGB", (columns * tile_w, rows * tile_h), "white")
    draw = ImageDraw.Draw(grid)
    for i, (label, image) in enumerate(tiles):
        x, y = (i % columns) * tile_w, (i // columns) * tile_h
        draw.text((x + 4, y + 2), label, fill="black")
        grid.paste(Image.fromarray(image), (x, y + label_height))
    return grid


def write_table(rows: list[dict], out: str) -> str:
    """Write the success table as CSV and Markdown; returns the Markdown."""
    with open(os.path.join(out, "expert_success.csv"), "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    lines = ["| env | episodes | expert success | steps/s |", "|---|---|---|---|"]
    lines += [
        f"| {r['env_id']} | {r['episodes']} | {r['success_rate']:.0%} | "
        f"{r['steps_per_second']:.0f} |"
        for r in rows
    ]
    markdown = "\n".join(lines) + "\n"
    with open(os.path.join(out, "expert_success.md"), "w") as f:
        f.write(markdown)
    return markdown


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="lamp_demo", help="output folder (default lamp_demo)")
    parser.add_argument(
        "--episodes", type=positive_int, default=10, help="expert episodes per env (default 10)"
    )
    parser.add_argument(
        "--envs", nargs="+", default=list(lamp_envs.ENV_IDS), help="env ids (default: all)"
    )
    args = parser.parse_args(argv)
    try:
        check_choices("env id", args.envs, lamp_envs.ENV_IDS)
    except ValueError as error:
        parser.error(str(error))
    if os.path.exists(args.out) and not os.path.isdir(args.out):
        parser.error(f"--out {args.out} is a file: give a folder (made if missing)")
    try:
        os.makedirs(args.out, exist_ok=True)
    except OSError as error:  # no right to write, a file above it
        parser.error(f"--out {args.out}: {error.strerror or error}")
    scene_grid(args.envs).save(os.path.join(args.out, "scenes.png"))
    with tqdm(total=args.episodes * len(args.envs), desc="expert episodes") as progress:
        rows = [expert_success_rate(e, args.episodes, progress=progress) for e in args.envs]
    print(write_table(rows, args.out))
    print(f"wrote {args.out}/scenes.png, {args.out}/expert_success.csv and .md")


if __name__ == "__main__":
    main()
