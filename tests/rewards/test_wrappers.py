"""The language reward wrappers' plumbing, checked with a deterministic test-double model.

The per-step path (cached features, one frame encoded per step) must give exactly what the
batched ``score_episode`` pass gives for the same frames, in the single-env, vector and deferred
(replay relabelling) paths alike.
"""

from __future__ import annotations

import hashlib
import importlib.util
from collections.abc import Sequence

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env as gym_check_env
from gymnasium.vector import AutoresetMode

import lamp_envs  # noqa: F401  (registers the Lamp env ids)
from lamp_rewards.models.base import RewardModel
from lamp_rewards.wrappers import (
    LANG_KEY,
    LanguageRewardWrapper,
    VectorLanguageRewardWrapper,
    relabel_episode,
)
from lamp_rewards.wrappers.scoring import _RewardShaper

EPISODE = 150
PROMPTS = [f"instruction number {i}" for i in range(50)]


class ColourTestDouble(RewardModel):
    """A test double for the wrappers' plumbing, not a vision-language model.

    - frame features: each frame's mean colour per channel, in [0, 1] (``F = 3``);
    - text embedding: a unit vector from a normal draw seeded by the text's sha256 (``D = 8``);
    - ``score(features, context, steps)[k] = (f_t - f_0) . c + 0.1 * mean(f_0..f_t) . c`` for
      ``t = steps[k]`` and ``c = context[:3]``, so reward ``t`` depends on frames ``0..t``.

    It records the batch size of every image forward and counts ``score`` calls.
    """

    name = "colour-test-double"
    text_dim = 8

    def __init__(self) -> None:
        super().__init__(device="cpu", bf16=False)
        self.frame_batches: list[int] = []
        self.score_calls = 0

    def _encode_frames(self, pixels: torch.Tensor) -> torch.Tensor:
        self.frame_batches.append(len(pixels))
        return pixels.mean(dim=(2, 3)) / 255.0

    def _encode_text(self, texts: list[str]) -> torch.Tensor:
        rows = []
        for text in texts:
            seed = int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little")
            row = torch.randn(self.text_dim, generator=torch.Generator().manual_seed(seed))
            rows.append(row / row.norm())
        return torch.stack(rows)

    def score(
        self, frame_features: torch.Tensor, context: torch.Tensor, steps: Sequence[int]
    ) -> torch.Tensor:
        self.score_calls += 1
        direction = context[:3]
        counts = torch.arange(1, len(frame_features) + 1, dtype=frame_features.dtype)
        running_mean = frame_features.cumsum(0) / counts[:, None]
        rewards = (frame_features - frame_features[0]) @ direction + 0.1 * (
            running_mean @ direction
        )
        return rewards[list(steps)]


class NaNTestDouble(ColourTestDouble):
    """A test double whose rewards are NaN: the wrappers must refuse them."""

    def score(self, frame_features, context, steps):
        return torch.full((len(steps),), float("nan"))


class _NumpyRender(gym.Wrapper):
    """Draws CartPole's cart and pole with numpy where gymnasium's pygame renderer is missing."""

    def render(self) -> np.ndarray:
        x, _, angle, _ = self.env.unwrapped.state
        frame = np.zeros((40, 60, 3), np.uint8)
        column = int(np.clip(30 + 10 * x, 2, 57))
        frame[30:34, column - 2 : column + 3] = (200, 120, 40)
        frame[10:30, column] = (40, 200, int(np.clip(128 + 400 * angle, 0, 255)))
        return frame


def make_cartpole(**kwargs) -> gym.Env:
    env = gym.make("CartPole-v1", **kwargs)
    if kwargs.get("render_mode") and importlib.util.find_spec("pygame") is None:
        env = _NumpyRender(env)
    return env


def actions(n: int, size: int = 4, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, (n, size)).astype(np.float32)


def run_episode(env: gym.Env, steps: int, seed: int = 0):
    """Reset with ``seed``, step seeded actions until the episode ends; returns the front frames
    (reset frame first), the rewards, the step infos and the reset info."""
    obs, reset_info = env.reset(seed=seed)
    frames, rewards, infos = [obs["image_front"]], [], []
    for action in actions(steps, seed=seed):
        obs, reward, terminated, truncated, info = env.step(action)
        frames.append(obs["image_front"])
        rewards.append(reward)
        infos.append(info)
        if terminated or truncated:
            break
    return np.stack(frames), np.array(rewards), infos, reset_info


@pytest.fixture(scope="module")
def per_step_episode():
    """One full 150-step LampPretrain-v0 episode with per-step rewards."""
    model = ColourTestDouble()
    env = LanguageRewardWrapper(gym.make("LampPretrain-v0", image_size=32), model, seed=0)
    frames, rewards, infos, reset_info = run_episode(env, EPISODE + 10)
    batches = list(model.frame_batches)
    env.close()
    return model, frames, rewards, infos, reset_info, batches


def test_per_step_rewards_equal_the_batched_pass(per_step_episode):
    model, frames, rewards, infos, reset_info, batches = per_step_episode
    instruction = reset_info["instruction"]
    assert isinstance(instruction, str) and instruction
    assert len(rewards) == EPISODE and len(frames) == EPISODE + 1
    assert batches == [1] * (EPISODE + 1)  # one frame encoded per step, the reset's cached
    expected = model.score_episode(frames, instruction)[1:]
    np.testing.assert_allclose(rewards, expected, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose([i["vlm_reward"] for i in infos], rewards, rtol=1e-6)
    assert all(i["instruction"] == instruction for i in infos)
    assert np.ptp(rewards) > 0  # the frames change, so do the rewards


def test_relabel_episode_equals_per_step(per_step_episode):
    model, frames, rewards, _, reset_info, _ = per_step_episode
    relabelled = relabel_episode(model, list(frames), reset_info["instruction"])
    assert relabelled.shape == (EPISODE + 1,) and relabelled.dtype == np.float32
    np.testing.assert_allclose(relabelled[1:], rewards, rtol=1e-6, atol=1e-7)


def test_deferred_scoring_gives_the_episode_at_its_end(per_step_episode):
    _, frames, rewards, _, reset_info, _ = per_step_episode
    model = ColourTestDouble()
    env = LanguageRewardWrapper(
        gym.make("LampPretrain-v0", image_size=32), model, per_step=False, seed=0
    )
    deferred_frames, deferred_rewards, infos, deferred_reset = run_episode(env, EPISODE + 10)
    assert deferred_reset["instruction"] == reset_info["instruction"]
    np.testing.assert_array_equal(deferred_frames, frames)
    assert all(np.isnan(i["vlm_reward"]) for i in infos)
    assert "episode_vlm_rewards" not in infos[0] and "episode_vlm_rewards" in infos[-1]
    np.testing.assert_allclose(infos[-1]["episode_vlm_rewards"], rewards, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(infos[-1]["episode_rewards"], rewards, rtol=1e-6, atol=1e-7)
    # steps return the env reward; the whole episode is encoded in one batched pass at its end
    _, env_rewards, _, _ = run_episode(gym.make("LampPretrain-v0", image_size=32), EPISODE + 10)
    np.testing.assert_allclose(deferred_rewards, env_rewards)
    assert model.frame_batches == [64, 64, EPISODE + 1 - 128]  # encode_frames' own batching
    env.close()


def test_observation_gets_the_instruction_embedding(per_step_episode):
    model = ColourTestDouble()
    env = LanguageRewardWrapper(gym.make("LampPretrain-v0", image_size=16), model, seed=1)
    obs, info = env.reset(seed=3)  # a prompt of style 2 about one of info["objects"]
    assert env.observation_space.contains(obs)
    assert set(obs) == {"image_front", "image_wrist", "state", LANG_KEY}
    assert obs[LANG_KEY].dtype == np.float32 and obs[LANG_KEY].shape == (model.text_dim,)
    expected = model.encode_text([info["instruction"]])[0].numpy()
    np.testing.assert_array_equal(obs[LANG_KEY], expected)
    assert env.instruction == info["instruction"]
    # the same reset seed gives the same instruction (Gymnasium's reset determinism)
    assert env.reset(seed=3)[1]["instruction"] == info["instruction"]
    env.close()


@pytest.mark.parametrize("per_step", [True, False])
def test_reward_modes_and_scale(per_step):
    steps = 8
    env_frames, env_rewards, _, _ = run_episode(
        gym.make("LampReachTarget-v0", image_size=16), steps
    )
    model = ColourTestDouble()
    results = {}
    for mode, scale in [("replace", 2.0), ("add", 0.5)]:
        env = LanguageRewardWrapper(
            gym.make("LampReachTarget-v0", image_size=16, max_episode_steps=steps),
            model,
            prompts=["reach the red target"],
            reward_mode=mode,
            scale=scale,
            per_step=per_step,
        )
        frames, rewards, infos, _ = run_episode(env, steps)
        np.testing.assert_array_equal(frames, env_frames)
        results[mode] = rewards if per_step else infos[-1]["episode_rewards"]
        env.close()
    vlm = model.score_episode(env_frames, "reach the red target")[1:]
    assert np.all(env_rewards != 0)
    np.testing.assert_allclose(results["replace"], 2.0 * vlm, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(results["add"], env_rewards + 0.5 * vlm, rtol=1e-5, atol=1e-6)


def test_standardisation_per_instruction():
    steps = 10
    model = ColourTestDouble()
    env = LanguageRewardWrapper(
        gym.make("LampReachTarget-v0", image_size=16, max_episode_steps=steps),
        model,
        prompts=["reach the red target"],
        standardize=True,
        scale=3.0,
    )
    frames, rewards, infos, _ = run_episode(env, steps)
    vlm = np.array([i["vlm_reward"] for i in infos])
    # update with each score, then standardise it: (v_t - mean(v_..t)) / (std(v_..t) + 1e-8)
    expected = [
        3.0 * (v - vlm[: t + 1].mean()) / (vlm[: t + 1].std() + 1e-8) for t, v in enumerate(vlm)
    ]
    assert rewards[0] == 0.0
    np.testing.assert_allclose(rewards, expected, rtol=1e-6, atol=1e-9)
    stats = env.reward_stats
    assert list(stats) == ["reach the red target"] and stats["reach the red target"].count == steps
    env.close()


def test_each_instruction_keeps_its_own_statistics():
    values = np.random.default_rng(0).normal(size=(2, 20))
    shaper = _RewardShaper("add", scale=1.0, standardize=True)
    got = np.array(
        [[shaper(1.0, v, name) for name, v in zip("ab", pair, strict=True)] for pair in values.T]
    )
    for k in range(2):
        v = values[k]
        expected = [
            1.0 + (x - v[: t + 1].mean()) / (v[: t + 1].std() + 1e-8) for t, x in enumerate(v)
        ]
        np.testing.assert_allclose(got[:, k], expected, rtol=1e-9, atol=1e-12)
    assert shaper.stats["a"].count == shaper.stats["b"].count == 20


def test_gymnasium_and_sb3_env_checkers_pass():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = LanguageRewardWrapper(gym.make("LampPretrain-v0", image_size=32), ColourTestDouble())
    gym_check_env(env)
    sb3_checker.check_env(env)
    env.close()


def test_non_lamp_env_rewards_render_frames():
    model = ColourTestDouble()
    env = LanguageRewardWrapper(
        make_cartpole(render_mode="rgb_array"), model, prompts=["balance the pole"]
    )
    assert set(env.observation_space.spaces) == {"observation", LANG_KEY}
    obs, info = env.reset(seed=0)
    assert info["instruction"] == "balance the pole"
    assert env.observation_space.contains(obs)
    frames, rewards = [env.render()], []
    for _ in range(20):
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        frames.append(env.render())
        rewards.append(reward)
        if terminated or truncated:
            break
    expected = model.score_episode(np.stack(frames), "balance the pole")[1:]
    np.testing.assert_allclose(rewards, expected, rtol=1e-6, atol=1e-7)
    env.close()


def test_bad_input_raises_clear_errors():
    model = ColourTestDouble()
    with pytest.raises(ValueError, match="reward_mode"):
        LanguageRewardWrapper(make_cartpole(render_mode="rgb_array"), model, reward_mode="mul")
    with pytest.raises(ValueError, match="no uint8 HxWx3 image"):
        LanguageRewardWrapper(make_cartpole(), model, prompts=["balance the pole"])
    lamp = gym.make("LampReachTarget-v0", image_size=16)
    with pytest.raises(KeyError, match="image_key"):
        LanguageRewardWrapper(lamp, model, image_key="image_side")
    with pytest.raises(ValueError, match="uint8 HxWx3"):
        LanguageRewardWrapper(lamp, model, image_key="state")
    with pytest.raises(ValueError, match="uint8"):
        relabel_episode(model, np.zeros((4, 8, 8, 3), np.float32), "reach")
    with pytest.raises(ValueError, match="uint8"):
        relabel_episode(model, [np.zeros((8, 8, 3), np.float64)], "reach")
    with pytest.raises(ValueError, match=r"\[T, H, W, 3\]"):
        relabel_episode(model, np.zeros((4, 8, 8), np.uint8), "reach")
    with pytest.raises(ValueError, match="at least one frame"):
        relabel_episode(model, [], "reach")
    with pytest.raises(FloatingPointError, match="not finite"):
        relabel_episode(NaNTestDouble(), np.zeros((4, 8, 8, 3), np.uint8), "reach")
    env = LanguageRewardWrapper(lamp, NaNTestDouble(), prompts=["reach"])
    env.reset(seed=0)
    with pytest.raises(FloatingPointError, match="not finite"):
        env.step(np.zeros(4, np.float32))
    env.close()


def make_vec(mode: str = "sync", autoreset=AutoresetMode.NEXT_STEP, steps: int = 5):
    return gym.make_vec(
        "LampReachTarget-v0",
        num_envs=2,
        vectorization_mode=mode,
        vector_kwargs={"autoreset_mode": autoreset},
        max_episode_steps=steps,
        image_size=16,
    )


def run_vector(envs: VectorLanguageRewardWrapper, model: ColourTestDouble, steps: int):
    """Step ``envs`` and check, per sub-env and episode, that the rewards equal the batched
    pass over that episode's frames. Returns each sub-env's instructions (one per episode) and
    the batch sizes of the image forwards the stepping made."""
    same_step = envs.env.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    n = envs.num_envs

    def new_episode(obs, infos, i):
        return {
            "instruction": infos["instruction"][i],
            "frames": [obs["image_front"][i]],
            "rewards": [],
        }

    obs, infos = envs.reset(seed=0)
    assert envs.observation_space.contains(obs) and obs[LANG_KEY].shape == (n, model.text_dim)
    episodes = [[new_episode(obs, infos, i)] for i in range(n)]
    done = np.zeros(n, dtype=bool)
    for action in actions(steps * n, seed=1).reshape(steps, n, 4):
        obs, rewards, terminations, truncations, infos = envs.step(action)
        for i in range(n):
            if done[i] and not same_step:  # NEXT_STEP: this step returns the reset
                assert rewards[i] == 0.0 and np.isnan(infos["vlm_reward"][i])
                episodes[i].append(new_episode(obs, infos, i))
                continue
            ended = bool(terminations[i] or truncations[i])
            if same_step and ended:  # the reward is the final frame's, the obs a reset's
                frame = infos["final_obs"][i]["image_front"]
            else:
                frame = obs["image_front"][i]
            episodes[i][-1]["frames"].append(frame)
            episodes[i][-1]["rewards"].append(rewards[i])
            assert infos["vlm_reward"][i] == pytest.approx(rewards[i], rel=1e-5)
            if same_step and ended:
                episodes[i].append(new_episode(obs, infos, i))
        done = np.logical_or(terminations, truncations)
        for i in range(n):
            assert infos["instruction"][i] == envs.instructions[i]
            embedding = model.encode_text([envs.instructions[i]])[0].numpy()
            np.testing.assert_array_equal(obs[LANG_KEY][i], embedding)
    batches = list(model.frame_batches)
    for sub_env in episodes:
        for episode in sub_env:
            expected = model.score_episode(np.stack(episode["frames"]), episode["instruction"])
            np.testing.assert_allclose(episode["rewards"], expected[1:], rtol=1e-5, atol=1e-6)
    return [[e["instruction"] for e in sub_env] for sub_env in episodes], batches


@pytest.mark.parametrize("autoreset", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_vector_wrapper_batches_and_restarts_episodes(autoreset):
    model = ColourTestDouble()
    envs = VectorLanguageRewardWrapper(make_vec(autoreset=autoreset), model, prompts=PROMPTS)
    steps = 12  # 5-step episodes: two boundaries
    instructions, batches = run_vector(envs, model, steps)
    assert [len(i) for i in instructions] == [3, 3]
    assert len({i for sub_env in instructions for i in sub_env}) > 2  # fresh draws
    # ONE image forward per step over both sub-envs (SAME_STEP's ending steps add the resets')
    if autoreset == AutoresetMode.NEXT_STEP:
        assert batches == [2] * (steps + 1)
    else:
        assert batches == [2] * 5 + [4] + [2] * 4 + [4] + [2] * 2
    envs.close()


def test_vector_wrapper_async():
    model = ColourTestDouble()
    envs = VectorLanguageRewardWrapper(make_vec("async"), model, prompts=PROMPTS, seed=0)
    _, batches = run_vector(envs, model, 7)
    assert batches == [2] * 8
    envs.close()


def test_vector_wrapper_deferred_scoring():
    model = ColourTestDouble()
    envs = VectorLanguageRewardWrapper(make_vec(steps=4), model, prompts=PROMPTS, per_step=False)
    obs, infos = envs.reset(seed=0)
    frames = [[obs["image_front"][i]] for i in range(2)]
    instructions = list(infos["instruction"])
    for action in actions(4 * 2, seed=1).reshape(4, 2, 4):
        obs, rewards, terminations, truncations, infos = envs.step(action)
        assert np.isnan(infos["vlm_reward"]).all()
        for i in range(2):
            frames[i].append(obs["image_front"][i])
    assert truncations.all() and infos["_episode_vlm_rewards"].all()
    assert model.frame_batches == [len(frames[0])] * 2  # nothing encoded until the ends
    for i in range(2):
        expected = model.score_episode(np.stack(frames[i]), instructions[i])[1:]
        np.testing.assert_allclose(infos["episode_vlm_rewards"][i], expected, rtol=1e-6)
    envs.close()


def test_vector_wrapper_partial_resets_without_autoreset():
    """DISABLED autoreset: episodes restart on ``reset(options={"reset_mask": ...})`` only."""
    model = ColourTestDouble()
    envs = VectorLanguageRewardWrapper(
        make_vec(autoreset=AutoresetMode.DISABLED, steps=3), model, prompts=PROMPTS
    )
    obs, infos = envs.reset(seed=0)
    episodes = [[(infos["instruction"][i], [obs["image_front"][i]], [])] for i in range(2)]
    schedule = [None, None, [True, False], None, [False, True], None]
    ends = []
    for step, mask in enumerate(schedule):
        if mask is not None:
            obs, infos = envs.reset(options={"reset_mask": np.array(mask)})
            for i in np.flatnonzero(mask):
                episodes[i].append((infos["instruction"][i], [obs["image_front"][i]], []))
            continue
        obs, rewards, _, truncations, infos = envs.step(actions(2, seed=step))
        ends.append(truncations.tolist())
        for i in range(2):
            episodes[i][-1][1].append(obs["image_front"][i])
            episodes[i][-1][2].append(rewards[i])
    # env 1's first episode ran its 3 steps, then the mask restarted it
    assert ends == [[False, False], [False, False], [False, True], [False, False]]
    assert model.frame_batches[:7] == [2, 2, 2, 1, 2, 1, 2]  # resets encode only their envs
    for sub_env in episodes:
        assert len(sub_env) == 2
        for instruction, frames, rewards in sub_env:
            expected = model.score_episode(np.stack(frames), instruction)[1:]
            np.testing.assert_allclose(rewards, expected, rtol=1e-5, atol=1e-6)
    envs.close()


def test_vector_wrapper_needs_dict_image_observations():
    envs = gym.make_vec("CartPole-v1", num_envs=2, vectorization_mode="sync")
    with pytest.raises(ValueError, match="Dict observations"):
        VectorLanguageRewardWrapper(envs, ColourTestDouble(), prompts=["balance the pole"])
    envs.close()


def test_on_a_lamp_task_the_default_prompts_are_the_tasks_instructions():
    """Task envs report no info["objects"], so the paper's styles cannot describe them."""

    env = LanguageRewardWrapper(gym.make("LampPushButton-v0", max_episode_steps=3), seed=0)
    _, info = env.reset(seed=0)
    assert info["instruction"] in lamp_envs.instructions("LampPushButton-v0")
    _, reward, *_ = env.step(env.action_space.sample())
    assert np.isfinite(reward)
    explicit = LanguageRewardWrapper(gym.make("LampPushButton-v0"), prompts=["press it"])
    assert explicit.reset(seed=0)[1]["instruction"] == "press it"


def test_a_hand_built_vector_env_of_a_task_gets_the_tasks_instructions():
    """A SyncVectorEnv made from callables has no spec of its own; its sub-envs' is used."""
    envs = gym.vector.SyncVectorEnv(
        [lambda: gym.make("LampReachTarget-v0", image_size=32, max_episode_steps=3)] * 2
    )
    assert envs.spec is None
    wrapped = VectorLanguageRewardWrapper(envs, ColourTestDouble(), seed=0)
    _, info = wrapped.reset(seed=0)
    assert set(info["instruction"]) <= set(lamp_envs.instructions("LampReachTarget-v0"))
    wrapped.close()


def test_lang_embedding_is_bounded_by_what_the_model_produces():
    """Unit-norm embeddings in [-1, 1], so Gymnasium's checker has no infinite bound to warn of."""
    import warnings

    from gymnasium.utils.env_checker import check_env

    env = LanguageRewardWrapper(gym.make("LampReachTarget-v0", max_episode_steps=5), seed=0)
    space = env.observation_space[LANG_KEY]
    assert (space.low == -1).all() and (space.high == 1).all()
    obs, _ = env.reset(seed=0)
    assert space.contains(obs[LANG_KEY])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    assert not [w for w in caught if "infinite" in str(w.message) or "inf" in str(w.message)]
