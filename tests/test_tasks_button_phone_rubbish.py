"""The push-button, phone-on-base and put-rubbish-in-bin tasks: API, experts, rewards, seeding.

The behaviour tests render 16x16 images: the experts read privileged state, and the physics is the
same at any image size, so the small images only make the tests faster.
"""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import lamp_envs
from lamp_envs.env import LampEnv

ENV_IDS = ("LampPushButton-v0", "LampPhoneOnBase-v0", "LampPutRubbishInBin-v0")
SMALL = 16


@pytest.fixture(scope="module", params=ENV_IDS)
def env(request):
    env = gym.make(request.param, image_size=SMALL)
    yield env
    env.close()


def layout(env) -> np.ndarray:
    """Every body's base pose and every joint position of the task's bodies."""
    bullet = env.unwrapped.sim.bullet
    values = []
    for body in range(bullet.getNumBodies()):
        position, orientation = bullet.getBasePositionAndOrientation(body)
        values += [*position, *orientation]
        values += [bullet.getJointState(body, j)[0] for j in range(bullet.getNumJoints(body))]
    return np.array(values)


def run_expert(env, seed: int, stop_on_success: bool = True) -> tuple[bool, float, float]:
    """One expert episode: whether it succeeded, and the shaped reward at reset and at the end."""
    expert = lamp_envs.make_expert(env)
    obs, info = env.reset(seed=seed)
    start = env.unwrapped.task.shaped_reward()
    reward, truncated = start, False
    while not truncated:
        obs, reward, _, truncated, info = env.step(expert(obs))
        if stop_on_success and info["is_success"]:
            break
    return info["is_success"], start, reward


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_registered_with_language(env_id):
    task = lamp_envs.TASKS[lamp_envs.TASK_OF_ENV_ID[env_id]]
    assert task.description and len(task.instructions) == 4
    assert all(isinstance(text, str) and text for text in task.instructions)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_checker(env_id):
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_expert_succeeds(env):
    successes = sum(run_expert(env, seed)[0] for seed in range(10))
    assert successes >= 9


def test_shaped_reward_rises_over_expert_episode(env):
    succeeded, start, end = run_expert(env, seed=100, stop_on_success=False)
    assert succeeded
    assert end > start + 0.05


def test_random_actions_rarely_succeed(env):
    env.action_space.seed(0)
    successes = 0
    for seed in range(5):
        env.reset(seed=seed)
        truncated = False
        while not truncated:
            _, _, _, truncated, info = env.step(env.action_space.sample())
        successes += info["is_success"]
    assert successes <= 2


def test_reset_seed_fixes_layout(env):
    env.reset(seed=7)
    first = layout(env)
    env.step(env.action_space.sample())
    env.reset(seed=7)
    np.testing.assert_allclose(layout(env), first, atol=1e-6)
    env.reset(seed=8)
    assert not np.allclose(layout(env), first, atol=1e-3)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_resets_create_no_bodies(env_id):
    env = LampEnv(task=lamp_envs.TASK_OF_ENV_ID[env_id], image_size=SMALL)
    env.reset(seed=0)
    bodies = env.sim.bullet.getNumBodies()
    for seed in range(20):
        env.reset(seed=seed)
    assert env.sim.bullet.getNumBodies() == bodies
    env.close()
