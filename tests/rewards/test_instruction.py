import gymnasium as gym
import numpy as np
import pytest

import lamp_envs
from lamp_rewards import LANG_KEY, InstructionWrapper, load_reward_model


@pytest.fixture(scope="module")
def model():
    return load_reward_model(bf16=False)


def test_a_fixed_instruction_is_embedded_in_every_observation(model):
    env = InstructionWrapper(gym.make("LampReachTarget-v0", image_size=16), model, "reach it")
    want = model.encode_text(["reach it"])[0].numpy()
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    np.testing.assert_array_equal(obs[LANG_KEY], want)
    obs, *_, info = env.step(env.action_space.sample())
    np.testing.assert_array_equal(obs[LANG_KEY], want)
    assert info["instruction"] == "reach it"


def test_sampled_instructions_follow_the_reset_seed(model):
    def instructions(seed):
        env = InstructionWrapper(gym.make(lamp_envs.PRETRAIN_ENV_ID, image_size=16), model)
        return [env.reset(seed=seed + k)[1]["instruction"] for k in range(4)]

    first = instructions(0)
    assert first == instructions(0)
    assert len(set(first)) > 1


def test_a_box_observation_is_nested_and_a_blank_instruction_refused(model):
    env = gym.make("LampReachTarget-v0", image_size=16)
    nested = InstructionWrapper(gym.wrappers.FilterObservation(env, ["state"]), model, "go")
    obs, _ = nested.reset(seed=0)
    assert set(obs) == {"state", LANG_KEY}
    with pytest.raises(ValueError, match="non-empty"):
        InstructionWrapper(env, model, "  ")


def test_a_task_env_without_an_instruction_samples_the_tasks_own(model):
    """A downstream task's scene lists no objects for a prompt style to describe: its own
    instructions are sampled instead, as the reward wrappers do."""
    env = InstructionWrapper(gym.make("LampPickUpCup-v0", image_size=16), model, prompt_style=2)
    sampled = {env.reset(seed=k)[1]["instruction"] for k in range(6)}
    assert sampled <= set(lamp_envs.instructions("LampPickUpCup-v0"))
