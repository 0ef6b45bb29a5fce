"""The cup, saucepan-lid and umbrella tasks: API, expert, shaping, random baseline, determinism."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import lamp_envs

ENV_IDS = (
    "LampPickUpCup-v0",
    "LampTakeLidOffSaucepan-v0",
    "LampTakeUmbrellaOutOfStand-v0",
)
# Rollouts render small images: the cameras do not affect the physics, and it keeps tests fast.
FAST = {"image_size": 16}


@pytest.fixture(scope="module", params=ENV_IDS)
def env(request):
    env = gym.make(request.param, **FAST)
    yield env
    env.close()


def layout(env: gym.Env) -> list[tuple[float, ...]]:
    """The positions and orientations of every body of the task (the robot and room excluded)."""
    sim = env.unwrapped.sim
    bodies = range(env.unwrapped.robot.body + 1, sim.bullet.getNumBodies())
    return [tuple(np.concatenate(sim.bullet.getBasePositionAndOrientation(b))) for b in bodies]


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_check_env(env_id: str) -> None:
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_registered_with_language(env) -> None:
    task = env.unwrapped.task
    assert env.spec.id in lamp_envs.ENV_IDS
    assert task.description and len(task.instructions) == 4


def test_expert_succeeds_and_shaping_rises(env) -> None:
    expert = lamp_envs.make_expert(env)
    successes = 0
    for seed in range(10):
        obs, info = env.reset(seed=seed)
        start = env.unwrapped.task.shaped_reward()
        assert not info["is_success"]
        for _ in range(lamp_envs.MAX_EPISODE_STEPS):
            obs, reward, terminated, truncated, info = env.step(expert(obs))
            if info["is_success"] or terminated or truncated:
                break
        successes += info["is_success"]
        assert reward > start
    assert successes >= 9


def test_random_actions_rarely_succeed(env) -> None:
    env.action_space.seed(0)
    successes = 0
    for seed in range(5):
        env.reset(seed=seed)
        for _ in range(lamp_envs.MAX_EPISODE_STEPS):
            *_, terminated, truncated, info = env.step(env.action_space.sample())
            if info["is_success"] or terminated or truncated:
                break
        successes += info["is_success"]
    assert successes <= 2


def test_reset_with_seed_is_reproducible(env) -> None:
    env.reset(seed=7)
    first = layout(env)
    env.reset(seed=8)
    assert layout(env) != first
    env.reset(seed=7)
    assert layout(env) == first
