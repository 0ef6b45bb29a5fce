"""The built-in reward model: shipped weights load offline, score experts above random actions,
and the data + training pipeline rebuilds a loadable checkpoint."""

from __future__ import annotations

import os

import gymnasium as gym
import numpy as np
import pytest
import torch

import lamp_envs  # noqa: F401  (registers the env ids)
import lamp_rewards.models.builtin as builtin
from lamp_rewards import bf16_pays, load_reward_model
from lamp_rewards.builtin.data import eval_seed, generate, load_shards, rollout
from lamp_rewards.builtin.train import TrainConfig, train
from lamp_rewards.models.builtin import BuiltinRewardModel, default_checkpoint, load


@pytest.fixture(scope="module")
def shipped() -> BuiltinRewardModel:
    assert os.environ.get("HF_HUB_OFFLINE") == "1"
    return load_reward_model("builtin", device="cpu")


def test_shipped_weights_load_offline_and_are_the_default(shipped: BuiltinRewardModel) -> None:
    assert default_checkpoint().stat().st_size < 10 * 2**20
    assert isinstance(shipped, BuiltinRewardModel) and shipped.name == "builtin"
    assert isinstance(load_reward_model(device="cpu"), BuiltinRewardModel)
    embedding = shipped.encode_text(["push the red button"])
    assert embedding.shape == (1, 384)
    assert torch.allclose(embedding.norm(dim=-1), torch.ones(1), atol=1e-3)


def test_expert_scores_above_random_actions(shipped: BuiltinRewardModel) -> None:
    env = gym.make("LampPushButton-v0")
    seed = eval_seed("LampPushButton-v0", 0)
    expert, _, success, _ = rollout(env, seed, True, np.random.default_rng(seed), stride=1)
    random, *_ = rollout(env, seed, False, np.random.default_rng(seed), stride=1)
    env.close()
    assert success
    instruction = env.unwrapped.task.instructions[0]
    expert_reward = shipped.score_episode(expert, instruction)
    random_reward = shipped.score_episode(random, instruction)
    assert expert_reward.shape == (len(expert),)
    # The mean: a random arm can end near the button (same layout), the expert gets there first.
    assert expert_reward.mean() > random_reward.mean() + 1.0


def test_tiny_data_and_training_write_a_loadable_checkpoint(tmp_path) -> None:
    envs = ("LampReachTarget-v0", "LampPushButton-v0")
    paths = generate(tmp_path / "data", 0, 2, 1, env_ids=envs, progress=False)
    assert [p.name for p in paths] == [f"{e}.npz" for e in envs]
    episodes = load_shards(tmp_path / "data")
    assert len(episodes) == 6 and all(e.frames.shape[1:] == (64, 64, 3) for e in episodes)
    again = load_shards(
        generate(tmp_path / "again", 0, 2, 1, env_ids=envs[:1], progress=False)[0].parent
    )
    reach = [e for e in episodes if e.env_id == envs[0]]
    assert all(np.array_equal(a.frames, b.frames) for a, b in zip(again, reach, strict=True))

    out = tmp_path / "model.pt"
    metadata = train(tmp_path / "data", out, TrainConfig(steps=3, batch=4, log_every=1), False)
    assert len(metadata["history"]) == 3 and np.isfinite(metadata["history"][-1]["loss"])
    model = load_reward_model("builtin", str(out), device="cpu")
    rewards = model.score_episode(episodes[0].frames, episodes[0].labels[0])
    assert rewards.shape == (len(episodes[0].frames),) and np.isfinite(rewards).all()


class SucceedsAtStep5:
    """An env whose episode succeeds from its 5th step on, whatever the actions."""

    def reset(self, seed=None):
        self.t = 0
        return {"image_front": np.zeros((4, 4, 3), np.uint8)}, {"is_success": False}

    def step(self, action):
        self.t += 1
        obs = {"image_front": np.full((4, 4, 3), self.t, np.uint8)}
        return obs, 0.0, False, False, {"is_success": self.t >= 5}


@pytest.mark.parametrize("expert", [False, True])
def test_an_episode_stops_holding_its_success(monkeypatch, expert) -> None:
    """Random episodes kept every frame after the hold once they succeeded; both kinds now end
    HOLD_STEPS (12) after the first success, frames every stride and the last."""
    monkeypatch.setattr(lamp_envs, "make_expert", lambda env: lambda obs: np.zeros(4))

    class EightyStepsLong:  # a random episode's length is drawn by rng.integers
        uniform = np.random.default_rng(0).uniform

        def integers(self, *args):
            return 80

    _, steps, success, _ = rollout(SucceedsAtStep5(), 0, expert, EightyStepsLong(), stride=3)
    assert success and steps.tolist() == [0, 3, 6, 9, 12, 15, 17]


def test_frames_must_not_be_empty(shipped) -> None:
    with pytest.raises(ValueError, match="frames is empty"):
        shipped.encode_frames(np.zeros((0, 64, 64, 3), np.uint8))


def test_training_data_of_one_task_alone_is_refused() -> None:
    """Its episodes' instructions have nothing to be mismatched with (it used to fail at the
    first batch)."""
    from lamp_rewards.builtin.data import Episode
    from lamp_rewards.builtin.train import Dataset

    frames = np.zeros((3, 64, 64, 3), np.uint8)
    episodes = [
        Episode("LampReachTarget-v0", seed, frames, np.arange(3), success, True, ["reach it"])
        for seed, success in ((0, True), (1, False))
    ]
    encoder = lambda texts: torch.zeros(len(texts), 8)  # noqa: E731
    with pytest.raises(ValueError, match="at least two downstream tasks"):
        Dataset(episodes, encoder)


def test_no_episodes_to_generate_is_refused(tmp_path) -> None:
    with pytest.raises(ValueError, match="no episodes to generate"):
        generate(tmp_path, 0, 0, 0, pretrain_episodes=0, progress=False)


def test_missing_or_malformed_weights_are_clear_errors(tmp_path, monkeypatch) -> None:
    # a wrong path given was answered with the hint to rebuild the shipped weights
    with pytest.raises(FileNotFoundError, match="no built-in reward checkpoint at .*the path"):
        load(tmp_path / "absent.pt")
    monkeypatch.setattr(builtin, "default_checkpoint", lambda: tmp_path / "shipped.pt")
    with pytest.raises(FileNotFoundError, match="python -m lamp_rewards.builtin"):
        builtin.load_net()
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable built-in reward checkpoint"):
        load(garbage)
    foreign = tmp_path / "foreign.pt"
    torch.save({"state_dict": {}}, foreign)
    with pytest.raises(ValueError, match="not a built-in reward checkpoint"):
        load(foreign)
    net_state = torch.load(default_checkpoint(), weights_only=True)
    net_state["state_dict"].pop("head.0.weight")
    broken = tmp_path / "broken.pt"
    torch.save(net_state, broken)
    with pytest.raises(ValueError, match="do not match"):
        load(broken)


@pytest.mark.parametrize("batch_size", [0, -1, 2.5])
def test_frames_are_encoded_in_batches_of_a_positive_size(shipped, batch_size) -> None:
    # 0 failed in range(), -1 in torch.cat of no chunks
    frames = np.zeros((3, 64, 64, 3), np.uint8)
    message = f"^batch_size must be a positive integer, got {batch_size}$"
    with pytest.raises(ValueError, match=message):
        shipped.encode_frames(frames, batch_size=batch_size)
    assert shipped.encode_frames(frames, batch_size=2).shape == shipped.encode_frames(frames).shape


def test_bf16_is_used_by_default_only_where_the_cpu_has_it_natively() -> None:
    """An AVX2 CPU emulates bf16 several times slower than fp32: there the default model is
    the fp32 one; on an AVX512-BF16 / AMX CPU it is the bf16 one."""
    frames = np.random.default_rng(0).integers(0, 256, (3, 64, 64, 3), np.uint8)
    default = load_reward_model("builtin", device="cpu")
    assert default.bf16 == bf16_pays("cpu")
    twin = load_reward_model("builtin", device="cpu", bf16=bf16_pays("cpu"))
    other = load_reward_model("builtin", device="cpu", bf16=not bf16_pays("cpu"))
    features = default.encode_frames(frames)
    torch.testing.assert_close(features, twin.encode_frames(frames), rtol=0, atol=0)
    assert not torch.equal(features, other.encode_frames(frames))  # bf16 rounds differently


def test_built_in_models_of_a_process_share_one_frozen_text_encoder() -> None:
    first, second = load_reward_model(), load_reward_model()
    assert first is not second  # each model keeps its own caches
    assert first.text_encoder is second.text_encoder
    assert not any(p.requires_grad for p in first.text_encoder.model.parameters())
    texts = ["reach the red target", "push the button"]
    assert torch.equal(first.encode_text(texts), second.encode_text(texts))
