"""Every scripted expert solves its task through the public 4-D action interface."""

import gymnasium as gym
import pytest

import lamp_envs
from lamp_envs.demo import expert_episode


def _success_rate(env_id: str, episodes: int) -> float:
    env = gym.make(env_id)
    successes = sum(expert_episode(env, seed, until_success=True)[0] for seed in range(episodes))
    env.close()
    return successes / episodes


@pytest.mark.parametrize("env_id", lamp_envs.ENV_IDS)
def test_expert_succeeds(env_id):
    assert _success_rate(env_id, episodes=5) >= 0.8


@pytest.mark.slow
@pytest.mark.parametrize("env_id", lamp_envs.ENV_IDS)
def test_expert_succeeds_in_90_percent_of_50_episodes(env_id):
    assert _success_rate(env_id, episodes=50) >= 0.9
