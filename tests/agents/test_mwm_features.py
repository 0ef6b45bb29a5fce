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

    assert train.update(agent, Replay()) == {"wm_loss": 1.0}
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
    with pytest.raises(ValueError, match="unknown encoder 'resnet'; valid: mae, builtin"):
        get_config("tiny", encoder="resnet")


def test_every_evaluation_runs_on_the_layouts_feature_sac_evaluates_on(tmp_path, monkeypatch):
    from lamp_agents.mwm import runs, train
    from lamp_agents.sb3 import evaluation

    seeds = []

    def recording(agent, envs, episodes, seed, video):
        seeds.append(seed)
        return {"success_rate": 0.0, "return": 0.0}

    monkeypatch.setattr(train, "evaluate", recording)
    config = get_config("tiny", eval_episodes=2, max_episode_steps=12)
    runs.train_from_scratch(
        "LampReachTarget-v0", tmp_path / "run", 70, config, eval_every=20, progress=False
    )
    assert len(seeds) >= 2
    assert set(seeds) == {evaluation.EVAL_SEED_BASE}  # episode i: layout EVAL_SEED_BASE + i


# --- on frames an env rendered and the replay stored ---------------------------------------


@pytest.fixture(scope="module")
def stored_episodes():
    """A replay of three short LampReachTarget-v0 episodes at the tiny preset's 32 px (random
    actions, the built-in model's instruction embedding), as a run stores them."""
    import gymnasium as gym

    import lamp_envs
    from lamp_agents.mwm.replay import Replay, random_episodes
    from lamp_rewards import InstructionWrapper

    env_id = "LampReachTarget-v0"
    env = InstructionWrapper(
        gym.make(env_id, image_size=FEATURES.image_size, max_episode_steps=12),
        load_reward_model("builtin"), instruction=lamp_envs.instructions(env_id)[0],
    )  # fmt: skip
    replay = Replay(None, seed=0)
    for episode in random_episodes(env, range(3)):
        replay.add(episode)
    spaces = (env.observation_space, env.action_space)
    env.close()
    return replay, spaces


def _env_agent(spaces, seed=0):
    torch.manual_seed(seed)
    return MWMAgent(FEATURES, *spaces, reward_key="reward")


def test_no_masked_autoencoder_is_ever_built_or_trained_on_the_feature_path(
    stored_episodes, monkeypatch
):
    from lamp_agents.mwm import mae

    replay, spaces = stored_episodes

    def refused(*args, **kwargs):
        raise AssertionError("a MaskedAutoencoder was built on the feature path")

    monkeypatch.setattr(mae.MaskedAutoencoder, "__init__", refused)
    monkeypatch.setattr(mae.MaskedAutoencoder, "loss", refused)
    agent = _env_agent(spaces)
    assert not any(isinstance(m, mae.MaskedAutoencoder) for m in agent.modules())
    for _ in range(2):
        agent.train_step(replay.sample(FEATURES.batch, FEATURES.length))
    assert agent.train_steps == 2 and "mae" not in agent.optimizers()


def test_the_reconstruction_target_is_the_towers_output_for_the_frames_the_replay_stored(
    stored_episodes, monkeypatch
):
    from lamp_agents.mwm.world_model import WorldModel

    replay, spaces = stored_episodes
    targets = []
    original = WorldModel._feature_error

    def recording(world_model, feat, tokens):
        targets.append(tokens.detach().clone())
        return original(world_model, feat, tokens)

    monkeypatch.setattr(WorldModel, "_feature_error", recording)
    agent = _env_agent(spaces)
    batch = replay.sample(FEATURES.batch, FEATURES.length)
    agent.train_step(batch)
    target = torch.cat(targets)  # [B * T, V, F] (in frame_chunk slices where chunked)
    b, t = FEATURES.batch, FEATURES.length
    views = FEATURES.camera_keys
    assert target.shape == (b * t, len(views), 128)
    tower = load_reward_model("builtin")  # called here directly, on the sampled frames
    for v, key in enumerate(views):
        assert batch[key].shape == (b, t, FEATURES.image_size, FEATURES.image_size, 3)
        expected = tower.encode_frames(batch[key].reshape(b * t, *batch[key].shape[2:]))
        torch.testing.assert_close(target[:, v], expected, rtol=0, atol=0)
    assert target.std() > 0  # rendered frames, not a constant


def test_a_feature_agent_finetuned_from_a_checkpoint_keeps_every_critic_body_parameter(
    stored_episodes, tmp_path
):
    """What a finetuning does (its checkpoint's model parts into a fresh agent, then the
    paper's critic probe), then updates on stored episodes: the critic's body is the
    pretraining's, parameter by parameter, while the world model, the actor and the critic's
    output layer train."""
    replay, spaces = stored_episodes
    pretrained = _env_agent(spaces, seed=0)
    for _ in range(2):
        pretrained.train_step(replay.sample(FEATURES.batch, FEATURES.length))
    save_checkpoint(tmp_path / "checkpoint.pt", pretrained, env_steps=30)
    state = read_checkpoint(tmp_path / "checkpoint.pt")
    agent = _env_agent(spaces, seed=1)
    load_into(agent, state, parts=agent.model_parts(), optimizers=False)
    agent.start_finetuning()
    before = {n: p.clone() for n, p in agent.named_parameters()}
    critic = list(agent.actor_critic.critic)
    body = {f"actor_critic.critic.{i}.{n}" for i, layer in enumerate(critic[:-1])
            for n, _ in layer.named_parameters()}  # fmt: skip
    head = {f"actor_critic.critic.{len(critic) - 1}.{n}" for n, _ in critic[-1].named_parameters()}
    assert body and head
    for name in body:  # the loaded values are the pretraining's
        key = name.removeprefix("actor_critic.")
        torch.testing.assert_close(before[name], state["parts"]["actor_critic"][key])
    for _ in range(3):
        agent.train_step(replay.sample(FEATURES.batch, FEATURES.length))
    after = dict(agent.named_parameters())
    for name in sorted(body):
        torch.testing.assert_close(after[name], before[name], rtol=0, atol=0, msg=name)
        assert not after[name].requires_grad, name
    moved = {n for n in before if not torch.equal(after[n], before[n])}
    assert head <= moved
    assert {n for n in before if n.startswith("actor_critic.actor.")} <= moved
    for part in ("encoder.", "rssm.", "decoder.", "reward_head.", "discount_head."):
        assert any(n.startswith(f"world_model.{part}") for n in moved), part
