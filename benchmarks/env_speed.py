"""Env steps per second, single process, against panda-gym rendering pixels, in the same run.

    python benchmarks/env_speed.py [--steps 1500]

Measures ``LampPretrain-v0`` (3 objects, both 64x64 cameras, texture randomization on) and one
downstream task with random actions (resets included), and, when panda-gym is installed,
``PandaPickAndPlace-v3`` rendering one 64x64 ``rgb_array`` image per step (TinyRenderer): the
pixel rate a pybullet suite from PyPI gives. Target: ``LampPretrain-v0`` at 150 steps/s or more,
at least 4x panda-gym's pixel rate. It also times the procedural textures that randomize the
pretraining scenes, made once per texture and cached, against one ``LampPretrain-v0`` step.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym

import lamp_envs
from lamp_envs.randomization import TEXTURE_KINDS, procedural_texture


def steps_per_second(env: gym.Env, steps: int, render: bool = False, seed: int = 0) -> float:
    env.reset(seed=seed)
    env.action_space.seed(seed)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if render:
            env.render()
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def panda_gym_pixels(steps: int) -> float | None:
    try:
        import panda_gym  # noqa: F401
    except ImportError:
        return None
    env = gym.make(
        "PandaPickAndPlace-v3",
        render_mode="rgb_array",
        renderer="Tiny",
        render_width=64,
        render_height=64,
    )
    rate = steps_per_second(env, steps, render=True)
    env.close()
    return rate


def seconds_per_texture(count: int = 60) -> float:
    start = time.perf_counter()
    for i in range(count):
        procedural_texture(TEXTURE_KINDS[i % len(TEXTURE_KINDS)], i)
    return (time.perf_counter() - start) / count


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--task", default="LampPickAndLift-v0", help="the downstream task")
    args = parser.parse_args()
    rates = {}
    for env_id in (lamp_envs.PRETRAIN_ENV_ID, args.task):
        env = gym.make(env_id)
        rates[env_id] = steps_per_second(env, args.steps)
        env.close()
    baseline = panda_gym_pixels(args.steps)
    for env_id, rate in rates.items():
        print(f"{env_id:32s} {rate:7.1f} steps/s (front + wrist 64x64)")
    texture = seconds_per_texture()
    print(f"procedural texture (128 x 128): {1000 * texture:.1f} ms each, "
          f"{texture * rates[lamp_envs.PRETRAIN_ENV_ID]:.2f} {lamp_envs.PRETRAIN_ENV_ID} steps")
    if baseline is None:
        print("panda-gym not installed: pip install panda-gym for the baseline")
        return
    print(f"{'PandaPickAndPlace-v3':32s} {baseline:7.1f} steps/s (one 64x64 rgb_array)")
    for env_id, rate in rates.items():
        print(f"ratio {env_id} / panda-gym pixels: {rate / baseline:.1f}x")


if __name__ == "__main__":
    main()
