"""Episode recording, relabelling, saving, resuming and sequence sampling of the replay.

Synthetic episodes carry their episode id and step index in ``state[:, :2]`` (and the id in
``lang_embedding``), so a sampled sequence shows where it came from.
"""

from __future__ import annotations

import os
import zipfile

import gymnasium as gym
import numpy as np
import pytest

import lamp_envs  # noqa: F401  (registers the Lamp env ids)
from lamp_agents.mwm.replay import EpisodeRecorder, Replay, VLMRelabeler, episode_length
from lamp_rewards import load_reward_model
from lamp_rewards.wrappers import LANG_KEY, LanguageRewardWrapper

LANG_DIM = 8


def observation(episode: int, t: int, image: int, lang_dim: int) -> dict[str, np.ndarray]:
    state = np.zeros(10, np.float32)
    state[:2] = episode, t
    return {
        "image_front": np.full((image, image, 3), t % 256, np.uint8),
        "image_wrist": np.full((image, image, 3), episode % 256, np.uint8),
        "state": state,
        LANG_KEY: np.full(lang_dim, episode, np.float32),
    }


def record(
    length: int,
    episode: int = 0,
    terminated: bool = False,
    image: int = 8,
    lang_dim: int = LANG_DIM,
) -> dict:
    """A synthetic episode of ``length`` steps recorded with :class:`EpisodeRecorder`."""
    recorder = EpisodeRecorder()
    recorder.reset(observation(episode, 0, image, lang_dim), {"instruction": f"task {episode}"})
    for t in range(1, length + 1):
        end = t == length
        finished = recorder.step(
            np.full(4, t, np.float32),
            observation(episode, t, image, lang_dim),
            float(t),
            terminated and end,
            not terminated and end,
            {},
        )
        assert (finished is not None) == end
    return finished


def filled(lengths, **kwargs) -> Replay:
    replay = Replay(None, **kwargs)
    for i, length in enumerate(lengths):
        replay.add(record(length, episode=i))
    return replay


# --- recording ----------------------------------------------------------------------------


def test_recorder_stores_one_entry_per_observation():
    recorder = EpisodeRecorder()
    with pytest.raises(RuntimeError, match="reset"):
        recorder.step(np.zeros(4), observation(0, 1, 8, LANG_DIM), 0.0, False, False, {})
    recorder.reset(observation(3, 0, 8, LANG_DIM), {"instruction": "go", "is_success": False})
    for t in range(1, 6):
        episode = recorder.step(
            np.full(4, t, np.float32),
            observation(3, t, 8, LANG_DIM),
            float(t),
            t == 5,
            False,
            {"is_success": t >= 4},
        )
    assert episode_length(episode) == 5
    assert episode["image_front"].shape == (6, 8, 8, 3) and episode["image_front"].dtype == np.uint8
    np.testing.assert_array_equal(episode["state"][:, 1], np.arange(6))
    np.testing.assert_array_equal(episode["action"], np.arange(6)[:, None].repeat(4, 1))
    assert episode["action"].dtype == np.float32 and episode["reward"].dtype == np.float32
    np.testing.assert_array_equal(episode["reward"], np.arange(6))
    np.testing.assert_array_equal(episode["is_first"], [1, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(episode["is_last"], [0, 0, 0, 0, 0, 1])
    np.testing.assert_array_equal(episode["is_terminal"], [0, 0, 0, 0, 0, 1])
    np.testing.assert_array_equal(episode["success"], [0, 0, 0, 0, 1, 1])
    assert episode[LANG_KEY].shape == (LANG_DIM,)  # once per episode, not per step
    assert episode["instruction"] == "go"
    truncated = record(4)
    assert not truncated["is_terminal"].any() and truncated["is_last"][-1]
    assert "success" not in truncated


def test_records_a_real_episode_and_relabels_it_with_the_vlm():
    model = load_reward_model(bf16=False)
    env = LanguageRewardWrapper(
        gym.make("lamp_envs:LampReachTarget-v0", max_episode_steps=20),
        model,
        prompts=["reach the red target"],
        seed=0,
    )
    env.action_space.seed(0)
    recorder = EpisodeRecorder()
    obs, info = env.reset(seed=0)
    recorder.reset(obs, info)
    rewards, vlm_rewards, episode = [], [], None
    while episode is None:
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        rewards.append(reward)
        vlm_rewards.append(info["vlm_reward"])
        episode = recorder.step(env.action_space.sample(), obs, reward, terminated, truncated, info)
    replay = Replay(None, relabel=VLMRelabeler(model))
    episode = replay.add(episode)
    assert episode_length(episode) == 20 and episode["instruction"] == "reach the red target"
    assert episode["image_front"].shape == episode["image_wrist"].shape == (21, 64, 64, 3)
    assert episode["state"].shape == (21, 10) and episode["action"].shape == (21, 4)
    assert episode[LANG_KEY].shape == (model.text_dim,)
    assert episode["is_last"][-1] and not episode["is_terminal"].any()  # the time limit
    assert episode["success"].shape == (21,)
    np.testing.assert_allclose(episode["reward"][1:], rewards, rtol=1e-6)
    np.testing.assert_allclose(episode["vlm_reward"][1:], vlm_rewards, rtol=1e-4, atol=1e-4)
    batch = replay.sample(2, 21)
    assert batch["vlm_reward"].shape == batch["reward"].shape == (2, 21)


# --- sampling -----------------------------------------------------------------------------


def test_sequences_stay_inside_one_episode_and_are_uniform_over_starts():
    replay = filled([3, 10, 25])
    batch = replay.sample(4000, 8)
    assert batch["image_front"].shape == (4000, 8, 8, 8, 3)
    assert batch["action"].shape == (4000, 8, 4) and batch["reward"].shape == (4000, 8)
    assert batch[LANG_KEY].shape == (4000, 8, LANG_DIM)
    ids, steps = batch["state"][..., 0], batch["state"][..., 1]
    assert (ids == ids[:, :1]).all() and (np.diff(steps, axis=1) == 1).all()
    assert (batch[LANG_KEY] == ids[..., None]).all()
    np.testing.assert_array_equal(batch["is_first"], steps == 0)
    np.testing.assert_array_equal(batch["reward"], steps)
    # 0 starts in the 4-entry episode, 4 in the 11-entry one, 19 in the 26-entry one
    assert set(ids[:, 0].tolist()) == {1, 2}
    assert abs((ids[:, 0] == 1).mean() - 4 / 23) < 0.03
    assert set(steps[ids[:, 0] == 2, 0].tolist()) == set(range(19))


def test_sampling_is_seeded_and_rejects_too_long_sequences():
    a, b, c = filled([10, 12]), filled([10, 12]), filled([10, 12], seed=1)
    first, second = a.sample(16, 5), b.sample(16, 5)
    for key in first:
        np.testing.assert_array_equal(first[key], second[key])
    assert not np.array_equal(first["state"], c.sample(16, 5)["state"])
    with pytest.raises(ValueError, match="no stored episode has 14 entries"):
        a.sample(2, 14)
    with pytest.raises(ValueError, match="no stored episode"):
        Replay(None).sample(2, 1)


# --- memory ---------------------------------------------------------------------------------


def test_capacity_evicts_the_oldest_episodes_from_memory_only(tmp_path):
    replay = Replay(tmp_path, capacity=25)
    for i in range(5):
        replay.add(record(10, episode=i))
    assert (replay.num_episodes, replay.num_steps) == (5, 50)
    assert (replay.stored_episodes, replay.stored_steps) == (2, 20)
    assert set(replay.sample(64, 4)["state"][:, 0, 0].tolist()) == {3, 4}
    assert replay.nbytes == 2 * sum(v.nbytes for k, v in record(10).items() if k != "instruction")
    assert len(list(tmp_path.glob("*.npz"))) == 5
    resumed = Replay(tmp_path, capacity=25)
    assert (resumed.num_episodes, resumed.num_steps, resumed.stored_steps) == (5, 50, 20)
    assert set(resumed.sample(64, 4)["state"][:, 0, 0].tolist()) == {3, 4}
    oversized = Replay(None, capacity=5)
    oversized.add(record(10))
    assert oversized.stored_steps == 10  # the newest episode is always kept


def test_bytes_per_step_are_about_one_raw_observation():
    replay = Replay(None, relabel=lambda e: {**e, "vlm_reward": e["reward"] * 0.5})
    for i in range(2):
        replay.add(record(150, episode=i, image=64, lang_dim=384))
    raw = sum(v.nbytes for v in observation(0, 0, 64, 384).values())  # images, state, language
    ratio = replay.bytes_per_step() / raw
    print(f"bytes per step {replay.bytes_per_step():.0f} / raw observation {raw} = {ratio:.3f}")
    assert ratio <= 1.05


# --- relabelling, validation, saving ------------------------------------------------------------


def test_relabel_hook_runs_once_per_episode_and_keeps_both_rewards(tmp_path):
    calls = []

    def relabel(episode):
        calls.append(episode_length(episode))
        return {**episode, "vlm_reward": -episode["reward"]}

    replay = Replay(tmp_path, relabel=relabel)
    replay.add(record(6))
    replay.add(record(7, episode=1))
    batch = replay.sample(8, 4)
    np.testing.assert_array_equal(batch["vlm_reward"], -batch["reward"])
    Replay(tmp_path, relabel=relabel)  # saved episodes are already relabelled
    assert calls == [6, 7]


def corrupt(change):
    def apply(episode):
        change(episode)
        return episode

    return apply


BAD_EPISODES = {
    "missing reward": (corrupt(lambda e: e.pop("reward")), r"lacks \['reward'\]"),
    "missing constant": (corrupt(lambda e: e.pop(LANG_KEY)), r"lacks \['lang_embedding'\]"),
    "short key": (corrupt(lambda e: e.update(state=e["state"][:-1])), "'state'.*6 entries"),
    "nan": (corrupt(lambda e: e["state"].__setitem__((2, 3), np.nan)), r"NaN or inf.*\(2, 3\)"),
    "float64 reward": (
        corrupt(lambda e: e.update(reward=e["reward"].astype(np.float64))),
        "'reward'.* must be float32",
    ),
    "list action": (corrupt(lambda e: e.update(action=e["action"].tolist())), "numpy array"),
    "is_first": (corrupt(lambda e: e["is_first"].__setitem__(2, True)), "is_first"),
    "is_terminal": (corrupt(lambda e: e["is_terminal"].__setitem__(2, True)), "is_terminal"),
    "instruction": (corrupt(lambda e: e.update(instruction=3)), "must be a str"),
    "no steps": (lambda e: {k: v[:1] if k != LANG_KEY else v for k, v in e.items()}, "2 entries"),
    "not a dict": (lambda e: list(e), "dict of arrays"),
}


@pytest.mark.parametrize("name", BAD_EPISODES)
def test_bad_episodes_are_rejected_with_clear_messages(name, tmp_path):
    change, message = BAD_EPISODES[name]
    replay = Replay(tmp_path)
    with pytest.raises(ValueError, match=message):
        replay.add(change(record(5)))
    assert (replay.num_episodes, replay.num_steps, list(tmp_path.iterdir())) == (0, 0, [])


def test_episodes_unlike_the_stored_ones_are_rejected():
    replay = filled([5])
    with pytest.raises(ValueError, match=r"'image_front': \(\(16, 16, 3\)"):
        replay.add(record(5, image=16))
    assert replay.num_episodes == 1


def test_saved_episodes_resume_with_identical_samples_and_counters(tmp_path):
    replay = Replay(tmp_path, seed=3)
    for i, length in enumerate([10, 4, 12]):
        replay.add(record(length, episode=i))
    replay.sample(4, 5)
    state = replay.state_dict()
    expected = replay.sample(4, 5)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "000000000-10.npz",
        "000000001-4.npz",
        "000000002-12.npz",
    ]
    with zipfile.ZipFile(tmp_path / "000000000-10.npz") as archive:
        assert {i.compress_type for i in archive.infolist()} == {zipfile.ZIP_STORED}
    resumed = Replay(tmp_path)
    assert (resumed.num_episodes, resumed.num_steps, resumed.nbytes) == (3, 26, replay.nbytes)
    resumed.load_state_dict(state)
    batch = resumed.sample(4, 5)
    assert batch.keys() == expected.keys()
    for key in expected:
        np.testing.assert_array_equal(batch[key], expected[key])
        assert batch[key].dtype == expected[key].dtype
    with pytest.raises(ValueError, match="different or emptied directory"):
        Replay(None).load_state_dict(state)


def test_a_half_written_file_of_a_crash_is_ignored(tmp_path):
    replay = Replay(tmp_path / "run")
    replay.add(record(5))
    other = Replay(tmp_path / "other")
    other.add(record(5)), other.add(record(6, episode=1))
    whole = (tmp_path / "other" / "000000001-6.npz").read_bytes()
    # kill -9 while the second episode was being written: half its bytes, under the temp name
    (tmp_path / "run" / "000000001-6.npz.tmp").write_bytes(whole[: len(whole) // 2])
    tmp_path = tmp_path / "run"
    resumed = Replay(tmp_path)
    assert (resumed.num_episodes, resumed.num_steps, resumed.stored_episodes) == (1, 5, 1)
    resumed.add(record(6, episode=1))
    assert sorted(p.name for p in tmp_path.glob("*.npz")) == ["000000000-5.npz", "000000001-6.npz"]
    assert Replay(tmp_path).num_steps == 11


@pytest.mark.parametrize("damage", ["random bytes", "truncated"])
def test_an_unreadable_episode_file_is_named(tmp_path, damage):
    replay = Replay(tmp_path)
    for i in range(2):
        replay.add(record(6, episode=i))
    path = sorted(tmp_path.glob("*.npz"))[-1]
    data = path.read_bytes()
    path.write_bytes(os.urandom(len(data)) if damage == "random bytes" else data[: len(data) // 2])
    with pytest.raises(ValueError, match="is unreadable") as error:
        Replay(tmp_path)
    assert str(path) in str(error.value) and "allow_pickle" not in str(error.value)
