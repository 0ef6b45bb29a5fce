"""MWM on the frozen frame tower's features (``encoder="builtin"``): no MAE, the world model's
target is the tower's output, and the paper's finetuning protocol holds on this path too."""

import numpy as np
import pytest
import torch

from lamp_agents.mwm.agent import MWMAgent
from lamp_agents.mwm.checkpoint import load_into, read_checkpoint, save_checkpoint
from lamp_agents.mwm.config import get_config
from lamp_rewards import load_reward_model
from tests.agents.test_mwm import _batch, _spaces

FEATURES = get_config("tiny", encoder="builtin")


def _agent(seed=0):
    torch.manual_seed(seed)
    return MWMAgent(FEATURES, *_spaces(FEATURES))


def test_the_feature_path_has_no_mae_and_makes_no_mae_update(monkeypatch):
    agent = _agent()
    assert agent.mae is None and agent.mae_opt is None
    assert "mae" not in agent.parts() and "mae" not in agent.optimizers()
    assert not any(name.startswith("mae") for name, _ in agent.named_parameters())
    with pytest.raises(RuntimeError, match="no MAE"):
        agent.train_mae(_batch(np.random.default_rng(0), 2, 4, FEATURES))
    from lamp_agents.mwm import train

    calls = []
    monkeypatch.setattr(MWMAgent, "train_mae", lambda *a: calls.append(a) or {})
    monkeypatch.setattr(MWMAgent, "train_step", lambda *a: {"wm_loss": 1.0})

    class Replay:
        def sample(self, batch, length):
            return {}

    assert train._update(agent, Replay()) == {"wm_loss": 1.0}
    assert calls == []


def test_the_world_models_target_is_the_frozen_towers_output_of_the_stored_frames():
    agent = _agent()
    batch = _batch(np.random.default_rng(1), 2, 3, FEATURES)
    data = agent.to_torch(batch)
    tokens = agent.tokens(data["images"], data["mae_state"])
    tower = load_reward_model("builtin")
    for v, key in enumerate(FEATURES.camera_keys):
        frames = batch[key].reshape(-1, *batch[key].shape[2:])
        expected = tower.encode_frames(frames).reshape(2, 3, -1)
        torch.testing.assert_close(tokens[:, :, v], expected, rtol=0, atol=0)
    assert tokens.shape == (2, 3, len(FEATURES.camera_keys), 128)
    seen = []
    original = agent.world_model.loss

    def recording_loss(target, *args):
        seen.append(target)
        return original(target, *args)

    agent.world_model.loss = recording_loss
    agent.train_step(batch)
    torch.testing.assert_close(seen[0], tokens, rtol=0, atol=0)


def test_a_finetuned_feature_agent_keeps_its_critic_body_frozen_while_the_world_model_trains():
    agent = _agent()
    critic = agent.actor_critic.critic
    body = {n: p.clone() for n, p in critic[0].named_parameters()}
    world = {n: p.clone() for n, p in agent.world_model.named_parameters()}
    agent.start_finetuning()
    for _ in range(3):
        agent.train_step(_batch(np.random.default_rng(2), 2, 8, FEATURES))
    for name, param in critic[0].named_parameters():
        torch.testing.assert_close(param, body[name], rtol=0, atol=0)
        assert not param.requires_grad
    moved = {n for n, p in agent.world_model.named_parameters() if not torch.equal(p, world[n])}
    # every part trains (the prior's KL is under the free nats in three steps of random data)
    assert set(world) - moved == {n for n in world if n.startswith("rssm.prior_net")}
    assert {"reward_head.0.weight", "encoder.proj.weight", "decoder.head.weight"} <= moved


def test_a_feature_agents_checkpoint_round_trips_without_an_mae(tmp_path):
    agent = _agent(seed=0)
    agent.train_step(_batch(np.random.default_rng(4), 2, 8, FEATURES))
    save_checkpoint(tmp_path / "checkpoint.pt", agent, env_steps=5)
    state = read_checkpoint(tmp_path / "checkpoint.pt")
    assert "mae" not in state["parts"]
    other = _agent(seed=1)
    load_into(other, state, parts=other.model_parts(), optimizers=False)
    for (name, a), b in zip(agent.world_model.state_dict().items(),
                            other.world_model.state_dict().values(), strict=True):  # fmt: skip
        torch.testing.assert_close(a, b, msg=name)


def test_an_unknown_encoder_is_refused():
    with pytest.raises(ValueError, match="encoder must be"):
        get_config("tiny", encoder="resnet")


def test_every_evaluation_runs_on_the_layouts_feature_sac_evaluates_on(tmp_path, monkeypatch):
    from lamp_agents.mwm import train
    from lamp_agents.sb3 import evaluation

    seeds = []

    def recording(agent, envs, episodes, seed, video):
        seeds.append(seed)
        return {"success_rate": 0.0, "return": 0.0}

    monkeypatch.setattr(train, "evaluate", recording)
    config = get_config("tiny", eval_every=20, eval_episodes=2)
    train.train_from_scratch(
        config, "LampReachTarget-v0", tmp_path / "run", steps=70, max_episode_steps=12,
        progress=False,
    )  # fmt: skip
    assert len(seeds) >= 2
    assert set(seeds) == {evaluation.EVAL_SEED_BASE}  # episode i: layout EVAL_SEED_BASE + i
