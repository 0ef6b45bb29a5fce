"""Episode videos of any policy: roll one episode out, collect ``render()`` frames, write a GIF.

Independent of the agent library (a policy is just ``obs -> action``): :func:`record_episode`
films any policy from a script, and the world-model agent writes its evaluation videos with
:func:`save_gif`. Animated GIF through Pillow, a dependency already, instead of an MP4 encoder
(imageio / ffmpeg) that would be a new heavy one.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from PIL import Image

from lamp_agents.common.files import replacing

Policy = Callable[[Any], Any]


def record_episode(
    env: gym.Env, policy_fn: Policy, seed: int | None = None, max_steps: int | None = None
) -> list[np.ndarray]:
    """The ``render()`` frames of one episode of ``policy_fn`` in ``env`` (made with
    ``render_mode="rgb_array"``): the reset frame, then one per step, until the episode ends or
    after ``max_steps`` steps."""
    if env.render_mode != "rgb_array":
        raise ValueError(f"the env needs render_mode='rgb_array', not {env.render_mode!r}")
    obs, _ = env.reset(seed=seed)
    frames = [env.render()]
    steps = 0
    while max_steps is None or steps < max_steps:
        obs, _, terminated, truncated, _ = env.step(policy_fn(obs))
        frames.append(env.render())
        steps += 1
        if terminated or truncated:
            break
    return frames


def save_gif(frames: Sequence[np.ndarray], path: str | os.PathLike, fps: float = 25) -> Path:
    """Write uint8 H x W x 3 frames as an endlessly looping GIF; returns the path.

    Written to a temporary name first, so a killed write never leaves a truncated GIF (nor do two
    processes filming the same run)."""
    if not len(frames):
        raise ValueError("no frames to save")
    images = [Image.fromarray(np.asarray(frame, dtype=np.uint8)) for frame in frames]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with replacing(path, per_process=True) as tmp:
        images[0].save(
            tmp,
            format="GIF",
            save_all=True,
            append_images=images[1:],
            duration=round(1000 / fps),  # GIF frame delays are whole hundredths of a second
            loop=0,
            optimize=True,
        )
    return path


__all__ = ["record_episode", "save_gif"]
