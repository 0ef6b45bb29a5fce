"""A real (tiny) R3M checkpoint behind the language reward wrapper on our pretraining env."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import lamp_envs  # noqa: F401
from lamp_rewards import LanguageRewardWrapper, load_reward_model, relabel_episode


@pytest.fixture(scope="module")
def r3m(r3m_checkpoint):
    return load_reward_model("r3m", str(r3m_checkpoint), device="cpu")


def test_full_pretraining_episode_with_r3m_rewards(r3m):
    env = LanguageRewardWrapper(gym.make("LampPretrain-v0", image_size=32), r3m, prompt_style=2)
    obs, info = env.reset(seed=0)
    assert obs["lang_embedding"].shape == (r3m.text_dim,)
    assert isinstance(info["instruction"], str) and info["instruction"].endswith(".")
    frames, rewards, truncated = [obs["image_front"]], [], False
    while not truncated:
        obs, reward, _, truncated, info = env.step(env.action_space.sample())
        frames.append(obs["image_front"])
        rewards.append(reward)
        assert reward == info["vlm_reward"] and np.isfinite(reward)
    assert len(rewards) == 150 and np.std(rewards) > 0
    relabelled = relabel_episode(r3m, np.array(frames), info["instruction"])
    # bf16 rounds a frame's features a little differently in a batch than alone.
    np.testing.assert_allclose(relabelled[1:], rewards, atol=5e-3)
    env.close()


def test_env_checkers_pass_with_the_wrapper_on(r3m):
    env = LanguageRewardWrapper(gym.make("LampPretrain-v0", image_size=64), r3m)
    gym_check_env(env.unwrapped)
    gym_check_env(env, skip_render_check=True)
    sb3_check_env(env)
    env.close()


def test_wrapper_defaults_to_the_builtin_model():
    env = LanguageRewardWrapper(gym.make("LampPickAndLift-v0", image_size=32), prompt_style=6)
    obs, info = env.reset(seed=0)
    assert obs["lang_embedding"].shape == (384,)  # the built-in model's MiniLM embedding
    _, reward, *_ = env.step(env.action_space.sample())
    assert np.isfinite(reward)
    env.close()
