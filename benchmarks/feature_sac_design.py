"""Why feature-SAC looks the way it does: two measurements behind its design, in one run.

1. **Which frozen features say where things are?** Frames of ``LampReachTarget-v0`` under
   random actions (60 layouts; the first 45 to fit, the last 15 held out), a ridge probe from
   each candidate's features (+ proprio) to the target's xyz. The target position is read from
   the simulator for this probe only; no agent sees it. Candidates: the built-in reward
   model's frame tower (the default encoder), the same tower untrained, raw pixels pooled to
   8 x 8 and 16 x 16.
2. **What an update costs.** SB3 SAC, batch 256, one thread: on frozen features (the agent as
   shipped: 256-d features, proprio, a 32-d projection of the instruction) against on pixels
   (SB3's NatureCNN per camera, two 64 x 64 views), the alternative that trains its encoder.

    python benchmarks/feature_sac_design.py
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.vec_env import DummyVecEnv

import lamp_envs  # noqa: F401
from lamp_agents.feature_sac.config import get_config
from lamp_agents.feature_sac.policy import FeatureSACPolicy
from lamp_rewards import load_reward_model
from lamp_rewards.models.builtin import FrameEncoder

LAYOUTS, FIT_LAYOUTS, STEPS, EVERY = 60, 45, 40, 4


def collect(
    every: int = EVERY, image_size: int = 64
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Front and wrist frames (``image_size`` pixels square), proprio and target xyz of every
    ``every``-th random-action step on ``LAYOUTS`` layouts, layout by layout (the first
    ``FIT_LAYOUTS`` are the probe's fit)."""
    env = gym.make("LampReachTarget-v0", image_size=image_size)
    env.action_space.seed(0)
    front, wrist, state, goal = [], [], [], []
    for layout in range(LAYOUTS):
        obs, _ = env.reset(seed=layout)
        for step in range(STEPS):
            obs, *_ = env.step(env.action_space.sample())
            if step % every == 0:
                front.append(obs["image_front"])
                wrist.append(obs["image_wrist"])
                state.append(obs["state"])
                goal.append(env.unwrapped.task.goal.copy())
    return np.stack(front), np.stack(wrist), np.stack(state), np.stack(goal)


def probe_error(
    features: np.ndarray, state: np.ndarray, goal: np.ndarray, every: int = EVERY
) -> float:
    """Held-out mean distance (m) of the best ridge fit of the goal from features + proprio."""
    x = np.concatenate([features, state], axis=1)
    n = FIT_LAYOUTS * (STEPS // every)
    x = (x - x[:n].mean(0)) / (x[:n].std(0) + 1e-6)
    centre = goal[:n].mean(0)
    best = np.inf
    for lam in (0.1, 1.0, 10.0, 100.0, 1000.0):
        a = x[:n]
        w = np.linalg.solve(a.T @ a + lam * np.eye(a.shape[1]), a.T @ (goal[:n] - centre))
        best = min(best, float(np.linalg.norm(x[n:] @ w + centre - goal[n:], axis=1).mean()))
    return best


class FeatureEnv(gym.Env):
    """Random observations of a given Dict space: only the update's cost is measured."""

    def __init__(self, space: spaces.Dict) -> None:
        self.observation_space = space
        self.action_space = spaces.Box(-1, 1, (4,), np.float32)

    def reset(self, seed=None, options=None):
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, False, False, {}


def update_ms(space: spaces.Dict, **kwargs) -> float:
    agent = SAC(FeatureSACPolicy, DummyVecEnv([lambda: FeatureEnv(space)]),
                learning_starts=0, batch_size=256, buffer_size=2_000, **kwargs)  # fmt: skip
    agent.learn(300)
    start = time.perf_counter()
    agent.train(gradient_steps=100, batch_size=256)
    return (time.perf_counter() - start) / 100 * 1000


def main() -> None:
    torch.set_num_threads(1)
    front, wrist, state, goal = collect()
    model = load_reward_model()
    spread = float(
        np.linalg.norm(goal[FIT_LAYOUTS * (STEPS // EVERY) :] - goal.mean(0), axis=1).mean()
    )
    print(f"1. target position from frozen features, held-out error (guessing the mean: "
          f"{100 * spread:.1f} cm; success needs < 3 cm)")  # fmt: skip

    def tower(frames: np.ndarray) -> np.ndarray:
        return model.encode_frames(frames).numpy()

    untrained = FrameEncoder().eval()

    def untrained_tower(frames: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return untrained(torch.tensor(frames).permute(0, 3, 1, 2).float()).numpy()

    def pooled(size: int):
        def pool(frames: np.ndarray) -> np.ndarray:
            x = torch.tensor(frames).permute(0, 3, 1, 2).float()
            return torch.nn.functional.adaptive_avg_pool2d(x, size).flatten(1).numpy()

        return pool

    candidates = {
        "built-in reward model's frame tower (default)": tower,
        "the same tower, untrained": untrained_tower,
        "raw pixels pooled to 8 x 8": pooled(8),
        "raw pixels pooled to 16 x 16": pooled(16),
    }
    for name, encode in candidates.items():
        features = np.concatenate([encode(front), encode(wrist)], axis=1)
        error = probe_error(features, state, goal)
        print(f"   {name:48s} {features.shape[1]:5d}-d  {100 * error:5.1f} cm")

    config = get_config("default")
    box = lambda n: spaces.Box(-np.inf, np.inf, (n,), np.float32)  # noqa: E731
    image = spaces.Box(0, 255, (64, 64, 3), np.uint8)
    text = model.text_dim
    feature_space = spaces.Dict(
        {"features": box(256), "state": box(10), "lang_embedding": box(text)}
    )
    pixel_space = spaces.Dict({"image_front": image, "image_wrist": image, "state": box(10),
                               "lang_embedding": box(text)})  # fmt: skip
    feature_ms = update_ms(feature_space, policy_kwargs=config.policy_kwargs())
    pixel_ms = update_ms(pixel_space)
    print("2. one SAC update, batch 256, 1 thread")
    print(f"   frozen features (as shipped)   {feature_ms:7.1f} ms")
    print(f"   pixels, NatureCNN per view     {pixel_ms:7.1f} ms   ({pixel_ms / feature_ms:.1f}x)")


if __name__ == "__main__":
    main()
