"""The Gymnasium contract of every registered env: checkers, seeding, bad input, vectorization."""

import copy
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest

import lamp_envs
from lamp_envs.env import LampEnv


@pytest.fixture(scope="module")
def reach():
    env = gym.make("LampReachTarget-v0", render_mode="rgb_array")
    yield env
    env.close()


def test_ids_registered_on_import():
    assert len(lamp_envs.ENV_IDS) == len(set(lamp_envs.ENV_IDS))
    assert "LampReachTarget-v0" in lamp_envs.ENV_IDS
    for env_id in lamp_envs.ENV_IDS:
        assert env_id in gym.registry
        assert gym.registry[env_id].max_episode_steps == 150


def test_make_with_module_prefix():
    env = gym.make("lamp_envs:LampReachTarget-v0")
    obs, _ = env.reset(seed=0)
    assert set(obs) == {"image_front", "image_wrist", "state"}
    env.close()


@pytest.mark.parametrize("env_id", lamp_envs.ENV_IDS)
def test_gymnasium_and_sb3_checkers(env_id):
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    env = LampEnv(task=lamp_envs.TASK_OF_ENV_ID[env_id])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check(env, skip_render_check=True)
    sb3_check(env, warn=True)
    env.close()


def test_observation_layout(reach):
    obs, info = reach.reset(seed=1)
    assert obs["image_front"].shape == (64, 64, 3) and obs["image_front"].dtype == np.uint8
    assert obs["image_wrist"].shape == (64, 64, 3)
    assert obs["state"].shape == (10,) and obs["state"].dtype == np.float32
    assert obs["state"][0] == 1.0  # the gripper starts open
    assert np.isclose(np.linalg.norm(obs["state"][4:8]), 1.0, atol=1e-4)  # a unit quaternion
    assert not info["is_success"]
    frame = reach.render()
    assert frame.shape == (256, 256, 3) and frame.dtype == np.uint8


@pytest.mark.parametrize("size", [128, 224])
def test_image_size_configurable(size):
    env = gym.make("LampReachTarget-v0", image_size=size)
    obs, _ = env.reset(seed=0)
    assert obs["image_front"].shape == obs["image_wrist"].shape == (size, size, 3)
    env.close()


def _rollout(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    states, images = [obs["state"]], [obs["image_front"]]
    for action in actions:
        obs, *_ = env.step(action)
        states.append(obs["state"])
        images.append(obs["image_front"])
    return np.array(states), np.array(images)


def test_same_seed_same_rollout():
    actions = np.random.default_rng(0).uniform(-1, 1, (30, 4))
    a, b = gym.make("LampPickAndLift-v0"), gym.make("LampPickAndLift-v0")
    states_a, images_a = _rollout(a, 3, actions)
    states_b, images_b = _rollout(b, 3, actions)
    np.testing.assert_array_equal(states_a, states_b)
    np.testing.assert_array_equal(images_a, images_b)
    _rollout(a, 4, actions)  # another episode in between changes nothing
    states_c, _ = _rollout(a, 3, actions)
    np.testing.assert_array_equal(states_a, states_c)
    _, images_other = _rollout(b, 4, actions[:1])
    assert not np.array_equal(images_a[:2], images_other)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_is_refused(reach, bad):
    reach.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        reach.step(np.array([0.0, bad, 0.0, 1.0]))


def test_wrong_action_shape_is_refused(reach):
    reach.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        reach.unwrapped.step(np.zeros(3))


def test_out_of_range_action_is_clipped():
    big, clipped = gym.make("LampReachTarget-v0"), gym.make("LampReachTarget-v0")
    big.reset(seed=2)
    clipped.reset(seed=2)
    obs_big, *_ = big.step(np.array([7.0, -3.0, 2.0, 5.0]))
    obs_clipped, *_ = clipped.step(np.array([1.0, -1.0, 1.0, 1.0]))
    np.testing.assert_array_equal(obs_big["state"], obs_clipped["state"])


def test_tip_moves_at_most_max_delta_and_stays_in_workspace(reach):
    env = reach.unwrapped
    reach.reset(seed=0)
    workspace = env.robot.workspace
    previous = env.robot.tip_position()
    for _ in range(40):
        reach.step(np.array([1.0, 1.0, 1.0, 1.0]))
        tip = env.robot.tip_position()
        assert np.linalg.norm(tip - previous) <= np.sqrt(3) * 0.03 + 0.005
        assert np.all(tip <= np.array(workspace.high) + 0.01)
        previous = tip


def test_gripper_command(reach):
    reach.reset(seed=0)
    for _ in range(8):
        obs, *_ = reach.step(np.array([0.0, 0.0, 0.0, -1.0]))
    assert obs["state"][0] == 0.0 and obs["state"][8:].max() < 0.005
    for _ in range(8):
        obs, *_ = reach.step(np.array([0.0, 0.0, 0.0, 1.0]))
    assert obs["state"][0] == 1.0 and obs["state"][8:].min() > 0.035


def test_gripper_obeys_the_step_that_commands_it(reach):
    """The fingers start moving on the step whose action commands them, not one step later."""
    reach.reset(seed=0)
    obs, *_ = reach.step(np.array([0.0, 0.0, 0.0, -1.0]))
    assert obs["state"][0] == 0.0 and obs["state"][8:].max() < 0.03  # open is 0.04
    for _ in range(4):
        obs, *_ = reach.step(np.array([0.0, 0.0, 0.0, -1.0]))
    obs, *_ = reach.step(np.array([0.0, 0.0, 0.0, 1.0]))
    assert obs["state"][0] == 1.0 and obs["state"][8:].min() > 0.01


def test_bad_arguments_name_what_is_valid():
    with pytest.raises(ValueError, match="reach_target"):
        LampEnv(task="fly_to_the_moon")
    with pytest.raises(ValueError, match="sparse"):
        LampEnv(task="reach_target", reward_type="dense")
    with pytest.raises(ValueError, match="rgb_array"):
        LampEnv(task="reach_target", render_mode="human")
    for size in (-5, 0, 100_000):  # used to abort the interpreter (bad_alloc) or divide by 0
        with pytest.raises(ValueError, match="render_size must be an integer from 16 to 2048"):
            LampEnv(task="reach_target", render_mode="rgb_array", render_size=size)


@pytest.mark.parametrize(
    ("setting", "value", "message"),
    [
        ("substeps", 0, "substeps must be an integer from 1 to 10000, got 0"),
        ("substeps", -3, "substeps must be an integer from 1 to 10000, got -3"),
        ("substeps", 2.5, "substeps must be an integer from 1 to 10000, got 2.5"),
        ("timestep", 0.0, r"timestep must be a number in \(0, 0.1\], got 0.0"),
        ("timestep", float("nan"), r"timestep must be a number in \(0, 0.1\], got nan"),
        ("timestep", -0.002, r"timestep must be a number in \(0, 0.1\], got -0.002"),
        ("max_delta", 0, r"max_delta must be a number in \(0, 1.0\], got 0"),
        ("max_delta", float("inf"), r"max_delta must be a number in \(0, 1.0\], got inf"),
        ("image_size", 32.7, "image_size must be an integer from 16 to 512, got 32.7"),
        ("image_size", "64", "image_size must be an integer from 16 to 512, got '64'"),
        ("shadows", "no", "shadows must be True or False, got 'no'"),
    ],
)
def test_physics_and_image_settings_that_cannot_make_sense_are_refused(setting, value, message):
    # each used to build an env that stepped (substeps <= 0: time stood still; NaN timestep:
    # NaN states) or failed later with an unrelated error
    with pytest.raises(ValueError, match=f"^{message}$"):
        gym.make("lamp_envs:LampReachTarget-v0", **{setting: value})


@pytest.mark.parametrize("copier", [copy.deepcopy, pickle.dumps])
def test_an_env_refuses_to_be_copied(reach, copier):
    # a deepcopy used to share the original's pybullet client: stepping one moved the other
    for env in (reach, reach.unwrapped):
        with pytest.raises(TypeError, match="cannot be copied or pickled: it drives a pybullet"):
            copier(env)
    with pytest.raises(TypeError, match="cannot be copied or pickled"):
        copy.copy(reach.unwrapped)  # (a wrapper's shallow copy shares its env, as in Python)


def test_sparse_reward_is_latched_success():
    env = gym.make("LampReachTarget-v0", reward_type="sparse")
    expert = lamp_envs.make_expert(env)
    obs, _ = env.reset(seed=0)
    rewards, successes = [], []
    for _ in range(60):
        obs, reward, terminated, truncated, info = env.step(expert(obs))
        rewards.append(reward)
        successes.append(info["is_success"])
        assert not terminated
    assert set(rewards) <= {0.0, 1.0} and rewards[-1] == 1.0
    first = successes.index(True)
    assert all(successes[first:]) and rewards == [float(s) for s in successes]


def test_time_limit_is_150_steps(reach):
    reach.reset(seed=0)
    for step in range(1, 151):
        *_, terminated, truncated, _ = reach.step(np.zeros(4))
        assert not terminated
        assert truncated == (step == 150)


@pytest.mark.parametrize("env_id", ["LampReachTarget-v0", "LampPretrain-v0"])
def test_async_vector_env(env_id):
    envs = gym.make_vec(env_id, num_envs=2, vectorization_mode="async")
    obs, _ = envs.reset(seed=[0, 1])
    assert obs["image_front"].shape == (2, 64, 64, 3)
    assert not np.array_equal(obs["image_front"][0], obs["image_front"][1])
    obs, reward, *_ = envs.step(np.zeros((2, 4), np.float32))
    assert reward.shape == (2,)
    envs.close()


def test_expert_works_through_wrappers():
    env = gym.wrappers.RecordEpisodeStatistics(gym.make("LampReachTarget-v0"))
    expert = lamp_envs.make_expert(env)
    obs, _ = env.reset(seed=5)
    for _ in range(80):
        obs, _, _, _, info = env.step(expert(obs))
    assert info["is_success"]


def test_instructions_of_an_env_id():
    expected = lamp_envs.TASKS["reach_target"].instructions
    assert lamp_envs.instructions("LampReachTarget-v0") == expected
    with pytest.raises(ValueError, match="not a lamp task"):
        lamp_envs.instructions("CartPole-v1")


def test_numeric_info_entries_are_numpy_scalars():
    """TorchRL's info reader takes dtypes from numpy scalars; Python bool/float fail it."""
    for env_id in ("LampReachTarget-v0", "LampPretrain-v0"):
        env = gym.make(env_id)
        _, info = env.reset(seed=0)
        _, _, _, _, step_info = env.step(env.action_space.sample())
        for entries in (info, step_info):
            assert isinstance(entries["is_success"], np.bool_)
            for key, value in entries.items():
                assert not isinstance(value, bool | int | float), (env_id, key, type(value))
        if env_id == "LampPretrain-v0":
            assert isinstance(step_info["eval_reward"], np.float32)
            assert all(isinstance(name, str) for name in step_info["objects"])
        env.close()
