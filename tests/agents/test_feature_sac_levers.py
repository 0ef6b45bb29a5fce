"""Feature-SAC's levers for long-horizon tasks, each with exact expectations: n-step targets on a
hand-filled buffer, success oversampling, action repeat, LayerNorm/dropout critics and the
update ratio."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3.common.vec_env import is_vecenv_wrapped
from torch import nn

import lamp_envs  # noqa: F401
from lamp_agents.feature_sac import train
from lamp_agents.feature_sac.config import get_config
from lamp_agents.feature_sac.novelty import FeatureDisagreementVecEnv
from lamp_agents.feature_sac.replay import FeatureReplayBuffer
from lamp_agents.sb3.action_repeat import ActionRepeat
from lamp_agents.sb3.finetune import linear_probe_critic
from lamp_agents.sb3.rnd import RNDRewardWrapper

SPACE = spaces.Dict({"features": spaces.Box(-np.inf, np.inf, (1,), np.float32)})
ACTIONS = spaces.Box(-1.0, 1.0, (1,), np.float32)


def filled_buffer(episodes, size=32, **kwargs):
    """A one-env buffer holding ``episodes``: lists of (reward, terminated) whose last step ends
    the episode (truncated unless terminated); observation t of the whole stream is ``t``."""
    buffer = FeatureReplayBuffer(size, SPACE, ACTIONS, "cpu", **kwargs)
    t = 0
    for steps, success in episodes:
        for i, (reward, terminated) in enumerate(steps):
            last = i == len(steps) - 1
            info = {"TimeLimit.truncated": last and not terminated, "is_success": success}
            buffer.add(
                {"features": np.array([[t]], np.float32)},
                {"features": np.array([[t + 1]], np.float32)},
                np.zeros((1, 1), np.float32), np.array([reward], np.float32),
                np.array([last]), [info],
            )  # fmt: skip
            t += 1
    return buffer


def batch(buffer, rows):
    rows = np.asarray(rows)
    return buffer._samples(rows, np.zeros(len(rows), int), None)


def test_n_step_targets_are_the_discounted_sums_by_hand():
    gamma = 0.5
    # episode A: rewards 1, 2, 4, 8 then truncated; episode B: 16, 32 then terminated
    first = [(1, False), (2, False), (4, False), (8, False)]
    buffer = filled_buffer(
        [(first, False), ([(16, False), (32, True)], False)], n_steps=3, gamma=gamma
    )
    samples = batch(buffer, [0, 1, 2, 3, 4, 5])
    returns = samples.rewards.flatten().tolist()
    assert returns == [1 + 0.5 * 2 + 0.25 * 4, 2 + 0.5 * 4 + 0.25 * 8, 4 + 0.5 * 8, 8, 16 + 16, 32]
    assert samples.discounts.flatten().tolist() == [0.125, 0.125, 0.25, 0.5, 0.25, 0.5]
    # the bootstrap state is the one after the last summed step; a termination stops it
    assert samples.next_observations["features"].flatten().tolist() == [3, 4, 4, 4, 6, 6]
    assert samples.dones.flatten().tolist() == [0, 0, 0, 0, 1, 1]


def test_n_step_sums_stop_at_the_newest_transition():
    buffer = filled_buffer([([(1, False), (2, False), (4, False)], False)], n_steps=3, gamma=1.0)
    buffer.pos -= 1  # as if the third step were not written yet: row 1 is the newest
    samples = batch(buffer, [0, 1])
    assert samples.rewards.flatten().tolist() == [3, 2]
    assert samples.dones.flatten().tolist() == [0, 0]  # bootstrapped, not terminal


def test_centred_rewards_are_the_n_step_sums_of_rewards_minus_the_buffers_mean():
    gamma = 0.5
    first = [(1, False), (2, False), (4, False), (8, False)]  # mean of all six rewards: 10.5
    episodes = [(first, False), ([(16, False), (32, False)], False)]
    buffer = filled_buffer(episodes, n_steps=3, gamma=gamma, reward_centering=True)
    plain = filled_buffer(episodes, n_steps=3, gamma=gamma)
    rows = [0, 1, 2, 3, 4, 5]
    centred, raw = batch(buffer, rows), batch(plain, rows)
    m = 10.5
    assert centred.rewards.flatten().tolist() == [
        (1 - m) + 0.5 * (2 - m) + 0.25 * (4 - m), (2 - m) + 0.5 * (4 - m) + 0.25 * (8 - m),
        (4 - m) + 0.5 * (8 - m), 8 - m, (16 - m) + 0.5 * (32 - m), 32 - m,
    ]  # fmt: skip
    for field in ("discounts", "dones", "next_observations"):  # only the rewards change
        assert str(getattr(centred, field)) == str(getattr(raw, field))
    with pytest.raises(ValueError, match="reward_centering is not built for demo_episodes"):
        get_config("tiny", reward_centering=True, demo_episodes=2)
    config = get_config("tiny", reward_centering=True)
    assert config.sac_kwargs()["replay_buffer_kwargs"]["reward_centering"] is True


def test_one_step_samples_are_sb3s():
    buffer = filled_buffer([([(1, False), (2, False), (5, True)], False)], gamma=0.9)
    samples = batch(buffer, [0, 1, 2])
    assert samples.rewards.flatten().tolist() == [1, 2, 5]
    assert np.allclose(samples.discounts.flatten(), 0.9)
    assert samples.dones.flatten().tolist() == [0, 0, 1]


def test_a_successful_episodes_transitions_fill_their_share_of_each_batch():
    steps = [(0, False)] * 4
    buffer = filled_buffer([(steps, False), (steps, True), (steps, False)], success_fraction=0.5)
    assert np.flatnonzero(buffer.successful[:, 0]).tolist() == [4, 5, 6, 7]
    np.random.seed(0)  # noqa: NPY002 (the generator SB3's buffers draw from)
    rows = batch_rows(buffer, 8)
    assert all(4 <= r <= 7 for r in rows[:4])


def batch_rows(buffer, size):
    return buffer.sample(size).observations["features"].flatten().int().tolist()


def test_without_a_success_batches_are_uniform_and_overwritten_rows_lose_their_mark():
    steps = [(0, False)] * 4
    buffer = filled_buffer([(steps, False)], success_fraction=1.0)
    np.random.seed(1)  # noqa: NPY002
    assert len(set(batch_rows(buffer, 64))) == 4  # all four rows, none favoured away
    buffer = filled_buffer([(steps, True), (steps, False), (steps, False)], size=8)
    assert not buffer.successful.any()  # rows 0-3 of the success were written over


class Counter(gym.Env):
    """Observation = steps taken, reward = 10^step, truncated after 5 steps."""

    observation_space = spaces.Box(0, 10, (1,), np.float32)
    action_space = ACTIONS

    def reset(self, *, seed=None, options=None):
        self.t = 0
        return np.array([0.0], np.float32), {}

    def step(self, action):
        self.t += 1
        obs = np.array([self.t], np.float32)
        info = {"t": self.t, "eval_reward": 2.0 ** self.t}  # a per-step score, as pretraining's
        return obs, 10.0 ** (self.t - 1), False, self.t == 5, info


def test_action_repeat_sums_rewards_and_stops_where_the_episode_ends():
    env = ActionRepeat(Counter(), 2)
    env.reset()
    results = [env.step(np.zeros(1)) for _ in range(3)]
    assert [r[1] for r in results] == [1 + 10, 100 + 1000, 10_000]
    assert [float(r[0][0]) for r in results] == [2, 4, 5]
    assert [r[3] for r in results] == [False, False, True]
    assert [r[4]["env_steps"] for r in results] == [2, 2, 1]
    assert [r[4]["eval_reward"] for r in results] == [2 + 4, 8 + 16, 32]  # summed like rewards
    assert [r[4]["t"] for r in results] == [2, 4, 5]  # the rest of the info is the last step's
    with pytest.raises(ValueError, match="repeat"):
        ActionRepeat(Counter(), 0)


def test_a_run_with_action_repeat_counts_env_steps(tmp_path):
    config = get_config("tiny", max_episode_steps=20, action_repeat=2, learning_starts=20)
    agent = train.train_from_scratch(
        "LampReachTarget-v0", tmp_path / "run", 80, config, eval_every=40, progress=False
    ).agent
    assert agent.num_timesteps == 40  # agent steps, two env steps each
    lines = (tmp_path / "run" / "curve.csv").read_text().splitlines()
    assert [line.split(",")[0] for line in lines[1:]] == ["40", "80"]
    first = agent.replay_buffer.observations["state"][:10, 0]
    assert len(np.unique(first, axis=0)) == 10  # one stored transition per agent step
    assert agent.env.envs[0].get_wrapper_attr("repeat") == 2


def test_layer_norm_critics_keep_a_linear_head_that_the_probe_leaves_trainable(tmp_path):
    config = get_config("tiny", critic_layer_norm=True, critic_dropout=0.1, learning_starts=10)
    venv = train.make_task_venv("LampReachTarget-v0", config, train.Models(config), seed=0)
    agent = train.new_agent(config, venv, seed=0)
    for q_net in agent.policy.critic.q_networks:
        kinds = [type(m) for m in q_net]
        assert kinds == [nn.Linear, nn.Dropout, nn.LayerNorm, nn.ReLU] * 2 + [nn.Linear]
    assert type(agent.policy.critic_target) is type(agent.policy.critic)
    linear_probe_critic(agent)
    trainable = [n for n, p in agent.policy.critic.named_parameters() if p.requires_grad]
    assert trainable == ["qf0.8.weight", "qf0.8.bias", "qf1.8.weight", "qf1.8.bias"]
    with pytest.raises(ValueError, match="critic_layer_norm"):
        get_config("tiny", critic_dropout=0.1)


def test_gradient_steps_set_the_update_ratio(tmp_path):
    config = get_config("tiny", max_episode_steps=20, gradient_steps=3, learning_starts=20)
    agent = train.train_from_scratch(
        "LampReachTarget-v0", tmp_path / "run", 50, config, eval_every=10_000, progress=False
    ).agent
    assert agent._n_updates == 3 * (50 - 20)


def test_lever_fields_are_checked():
    for bad in ({"n_steps": 0}, {"success_fraction": 1.5}, {"action_repeat": 4}):
        with pytest.raises(ValueError):
            get_config("default", **bad)  # 150-step episodes: a repeat of 4 does not divide


def gradients_at_each_step(agent, steps):
    """Every optimizer step's gradients, in order, and the losses SB3's logger recorded."""
    grads = []

    def record(optimizer, *_):
        grads.append([p.grad.clone() for g in optimizer.param_groups for p in g["params"]])

    optimizers = [agent.actor.optimizer, agent.critic.optimizer, agent.ent_coef_optimizer]
    handles = [opt.register_step_pre_hook(record) for opt in optimizers]
    torch.manual_seed(7)
    np.random.seed(7)  # noqa: NPY002 (the buffer's sampling)
    agent.train(gradient_steps=steps, batch_size=16)
    for handle in handles:
        handle.remove()
    losses = {k: agent.logger.name_to_value[f"train/{k}"] for k in ("actor_loss", "critic_loss")}
    return grads, losses


def test_the_package_update_is_sb3s_on_the_same_batch_and_weights():
    from stable_baselines3 import SAC

    from lamp_agents.feature_sac.update import FeatureSAC

    config = get_config("tiny", n_steps=2, learning_starts=40)
    venv = train.make_task_venv("LampReachTarget-v0", config, train.Models(config), seed=0)
    ours = train.new_agent(config, venv, seed=0)
    assert isinstance(ours, FeatureSAC)
    ours.learn(60)  # 40 random steps, then 20 updates: weights and buffer no longer fresh
    kwargs = config.sac_kwargs()
    theirs = SAC(type(ours.policy), venv, policy_kwargs=config.policy_kwargs(), **kwargs)
    theirs.set_parameters(ours.get_parameters())  # networks and optimizer states
    with torch.no_grad():
        theirs.log_ent_coef.copy_(ours.log_ent_coef)
    theirs.replay_buffer = ours.replay_buffer
    theirs.set_logger(ours.logger)
    # one gradient step: temperature, critic and actor see the same batch and weights
    (ours_grads, ours_losses), (theirs_grads, theirs_losses) = (
        gradients_at_each_step(agent, 1) for agent in (ours, theirs)
    )
    assert len(ours_grads) == len(theirs_grads) == 3
    for mine, sb3 in zip(ours_grads, theirs_grads, strict=True):
        for a, b in zip(mine, sb3, strict=True):
            # float32 sums in another order: equal to a thousandth of the tensor's scale
            assert (a - b).abs().max() <= 1e-3 * b.abs().max()
    for key, value in ours_losses.items():
        assert value == pytest.approx(theirs_losses[key], rel=1e-4), key
    assert ours_losses["critic_loss"] > 0


@pytest.mark.parametrize("layer_norm", [False, True])
def test_the_actor_pass_q_values_and_action_gradients_are_the_critics(layer_norm):
    from lamp_agents.feature_sac.update import critic_values_at

    config = get_config("tiny", critic_layer_norm=layer_norm, learning_starts=20)
    venv = train.make_task_venv("LampReachTarget-v0", config, train.Models(config), seed=0)
    agent = train.new_agent(config, venv, seed=0)
    agent.learn(30)
    data = agent.replay_buffer.sample(16)
    values = []
    for fused in (True, False):
        actions = data.actions.clone().requires_grad_(True)
        if fused:
            q = critic_values_at(agent.critic, data.observations, actions)
        else:
            q = torch.cat(agent.critic(data.observations, actions), dim=1)
        q.sum().backward()
        values.append((q.detach(), actions.grad))
    (q_fused, grad_fused), (q_sb3, grad_sb3) = values
    assert q_fused.shape == (16, 2)
    assert torch.allclose(q_fused, q_sb3, atol=1e-5)
    assert torch.allclose(grad_fused, grad_sb3, atol=1e-5)
    assert grad_fused.abs().sum() > 0


def test_the_package_update_leaves_a_probed_critic_body_frozen():
    config = get_config("tiny", max_episode_steps=20, learning_starts=20)
    venv = train.make_task_venv("LampReachTarget-v0", config, train.Models(config), seed=0)
    agent = train.new_agent(config, venv, seed=0)
    agent.learn(30)
    linear_probe_critic(agent)
    bodies = [
        p.detach().clone() for q in agent.policy.critic.q_networks for p in q[:-1].parameters()
    ]
    heads = [q[-1].weight.detach().clone() for q in agent.policy.critic.q_networks]
    agent.train(gradient_steps=2, batch_size=16)
    after = [p for q in agent.policy.critic.q_networks for p in q[:-1].parameters()]
    assert all(
        torch.equal(a, b) and not a.requires_grad for a, b in zip(after, bodies, strict=True)
    )
    assert not any(
        torch.equal(q[-1].weight, h)
        for q, h in zip(agent.policy.critic.q_networks, heads, strict=True)
    )


def snapshot(module):
    return {n: p.detach().clone() for n, p in module.named_parameters()}


def changed(before, module):
    return {n for n, p in module.named_parameters() if not torch.equal(before[n], p)}


@pytest.mark.parametrize("protocol", ["probe", "bodies", "fresh"])
def test_each_finetuning_protocol_resets_freezes_and_trains_what_it_says(protocol):
    config = get_config("tiny", max_episode_steps=20, learning_starts=20)
    venv = train.make_task_venv("LampReachTarget-v0", config, train.Models(config), seed=0)
    agent = train.new_agent(config, venv, seed=0)
    agent.learn(40)  # the "pretrained" weights
    critic, actor = agent.policy.critic, agent.policy.actor
    pretrained_critic, pretrained_actor = snapshot(critic), snapshot(actor)
    train.start_finetuning(agent, protocol)
    heads = {f"qf{i}.4.{k}" for i in (0, 1) for k in ("weight", "bias")}
    reset = changed(pretrained_critic, critic)
    assert reset == (set(pretrained_critic) if protocol == "fresh" else heads)
    assert not changed(pretrained_actor, actor)  # the actor is kept
    assert agent.log_ent_coef.item() == 0.0
    started = snapshot(critic)
    agent.train(gradient_steps=3, batch_size=16)
    trained = changed(started, critic)
    assert trained == (heads if protocol == "probe" else set(started))
    assert changed(pretrained_actor, actor) == set(pretrained_actor)
    frozen = {n for n, p in critic.named_parameters() if not p.requires_grad}
    assert frozen == (set(started) - heads if protocol == "probe" else set())


def test_the_critic_warmup_runs_k_critic_updates_before_the_first_actor_update():
    config = get_config("tiny", max_episode_steps=20, learning_starts=20)
    venv = train.make_task_venv("LampReachTarget-v0", config, train.Models(config), seed=0)
    agent = train.new_agent(config, venv, seed=0)
    agent.learn(30)
    train.start_finetuning(agent, "bodies", critic_warmup=5)
    order = []
    for name in ("actor", "critic"):
        optimizer = getattr(agent.policy, name).optimizer
        optimizer.register_step_pre_hook(lambda *_, name=name: order.append(name))
    agent.ent_coef_optimizer.register_step_pre_hook(lambda *_: order.append("temperature"))
    alpha = agent.log_ent_coef.item()
    agent.train(gradient_steps=2, batch_size=16)
    assert order[:5] == ["critic"] * 5
    assert order[5:] == ["temperature", "critic", "actor"] * 2
    assert agent._n_updates == 30 - 20 + 5 + 2 and alpha == 0.0
    order.clear()
    agent.train(gradient_steps=1, batch_size=16)  # the warm-up runs once
    assert order == ["temperature", "critic", "actor"]


@pytest.mark.parametrize(("probe", "protocol"), [(True, "probe"), (False, "bodies")])
def test_runs_saved_with_critic_probe_read_as_the_protocol_it_meant(tmp_path, probe, protocol):
    import json

    saved = {"agent": "feature-sac", "kind": "pretrain", "config": {"critic_probe": probe}}
    (tmp_path / "config.json").write_text(json.dumps(saved))
    assert train.read_run(tmp_path)["config"].finetune_critic == protocol


@pytest.mark.parametrize("field", ["learning_rate", "ent_coef", "success_fraction", "tau"])
def test_config_values_that_are_not_finite_are_refused_in_python_too(field):
    with pytest.raises(ValueError, match="finite"):
        get_config("default", **{field: float("nan") if field == "tau" else float("inf")})


def test_a_device_this_build_lacks_is_refused_by_the_python_api_before_any_file(tmp_path):
    from lamp_agents.mwm.agent import MWMAgent
    from lamp_agents.mwm.config import get_config as mwm_config
    from lamp_agents.mwm.envs import lamp_spaces

    config = get_config("tiny")
    with pytest.raises(ValueError, match="mps"):
        train.train_from_scratch("LampReachTarget-v0", tmp_path / "run", 10, config, device="mps")
    assert not (tmp_path / "run").exists()
    tiny = mwm_config("tiny")
    with pytest.raises(ValueError, match="mps"):
        MWMAgent(tiny, *lamp_spaces(tiny, 8), device="mps")


def test_the_novelty_bonus_adds_the_scaled_novelty_to_the_task_reward_of_training_envs():
    config = get_config("tiny", novelty_bonus=0.5, novelty_members=2)
    models = train.Models(config)
    explored = train.make_task_venv("LampReachTarget-v0", config, models, seed=3, novelty=True)
    plain = train.make_task_venv("LampReachTarget-v0", config, models, seed=3)
    assert isinstance(explored, FeatureDisagreementVecEnv)
    assert not is_vecenv_wrapped(plain, FeatureDisagreementVecEnv)  # evaluation: task reward
    explored.reset(), plain.reset()
    rng = np.random.default_rng(0)
    for _ in range(4):
        action = rng.uniform(-1, 1, (1, *explored.action_space.shape)).astype(np.float32)
        _, bonus_rewards, _, infos = explored.step(action)
        _, task_rewards, _, _ = plain.step(action)
        std = explored.novelty_rms.std + 1e-8  # after this step's update, as the wrapper's
        expected = task_rewards + 0.5 * infos[0]["novelty"] / std
        assert infos[0]["novelty"] > 0
        assert bonus_rewards == pytest.approx(expected, rel=1e-5)


def test_the_novelty_bonus_wraps_the_novelty_its_config_names_and_none_at_zero(tmp_path):
    rnd = get_config("tiny", novelty_bonus=0.2, novelty="rnd", max_episode_steps=20,
                     learning_starts=10)  # fmt: skip
    agent = train.train_from_scratch(
        "LampReachTarget-v0", tmp_path / "rnd", 20, rnd, eval_every=10_000, progress=False
    ).agent
    assert is_vecenv_wrapped(agent.get_env(), RNDRewardWrapper)
    plain = get_config("tiny")
    venv = train.make_task_venv("LampReachTarget-v0", plain, train.Models(plain), 0, novelty=True)
    assert not any(is_vecenv_wrapped(venv, kind)
                   for kind in (RNDRewardWrapper, FeatureDisagreementVecEnv))  # fmt: skip
    with pytest.raises(ValueError, match="novelty_bonus"):
        get_config("tiny", novelty_bonus=-0.1)
