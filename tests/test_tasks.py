"""Every downstream task: language, scripted expert, shaped reward, random baseline, layout seeding.

Rollouts render 16x16 images: the experts read privileged state and the physics is the same at any
image size, so small images only make the tests faster. (The env checkers run at full size in
``test_env.py``.)
"""

import gymnasium as gym
import numpy as np
import pytest

import lamp_envs
from lamp_envs.demo import expert_episode

DOWNSTREAM = tuple(e for e in lamp_envs.ENV_IDS if e != "LampPretrain-v0")
SMALL = 16


@pytest.fixture(scope="module", params=DOWNSTREAM)
def env(request):
    env = gym.make(request.param, image_size=SMALL)
    yield env
    env.close()


def layout(env) -> np.ndarray:
    """Every body's base pose and every joint position."""
    bullet = env.unwrapped.sim.bullet
    values = []
    for body in range(bullet.getNumBodies()):
        position, orientation = bullet.getBasePositionAndOrientation(body)
        values += [*position, *orientation]
        values += [bullet.getJointState(body, j)[0] for j in range(bullet.getNumJoints(body))]
    return np.array(values)


def test_all_eight_downstream_tasks_are_registered():
    assert len(DOWNSTREAM) == 8


def test_task_has_language(env):
    task = env.unwrapped.task
    assert task.description and len(task.instructions) >= 3
    assert all(isinstance(text, str) and text for text in task.instructions)


def test_expert_succeeds(env):
    successes = sum(expert_episode(env, seed, until_success=True)[0] for seed in range(8))
    assert successes >= 7


def test_shaped_reward_rises_over_expert_episode(env):
    expert = lamp_envs.make_expert(env)
    obs, info = env.reset(seed=100)
    start = env.unwrapped.task.shaped_reward()
    assert not info["is_success"]
    truncated = False
    while not truncated:
        obs, reward, _, truncated, info = env.step(expert(obs))
    assert info["is_success"]
    assert reward > start + 0.05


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


def test_resets_create_no_bodies(env):
    env.reset(seed=0)
    bodies = env.unwrapped.sim.bullet.getNumBodies()
    for seed in range(20):
        env.reset(seed=seed)
    assert env.unwrapped.sim.bullet.getNumBodies() == bodies


def test_pretrain_expert_picks_up_an_object():
    env = gym.make("LampPretrain-v0", image_size=SMALL)
    successes = sum(expert_episode(env, seed, until_success=True)[0] for seed in range(8))
    assert successes >= 7
    env.close()


@pytest.mark.slow
@pytest.mark.parametrize("env_id", lamp_envs.ENV_IDS)
def test_expert_succeeds_in_90_percent_of_50_episodes(env_id):
    env = gym.make(env_id, image_size=SMALL)
    successes = sum(expert_episode(env, seed, until_success=True)[0] for seed in range(50))
    assert successes >= 45
    env.close()
