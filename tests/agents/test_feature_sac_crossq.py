"""Feature-SAC's CrossQ lever (``crossq=True``): batch-normed critics, no target network, the
target's next-state values from the critic's own joint pass, the actor reading running
statistics; checked against a by-hand update on the same batch, weights and random draws."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn

import lamp_envs  # noqa: F401
from lamp_agents.feature_sac import train, update
from lamp_agents.feature_sac.config import get_config


def tiny_agent(crossq: bool = True):
    config = get_config("tiny", crossq=crossq, max_episode_steps=20, learning_starts=20)
    venv = train.make_task_venv("LampReachTarget-v0", config, train.Models(config), seed=0)
    return train.new_agent(config, venv, seed=0)


def test_crossq_critics_are_batch_normed_and_their_targets_never_move():
    agent = tiny_agent()
    for q_net in agent.policy.critic.q_networks:
        assert [type(m) for m in q_net] == [nn.Linear, nn.BatchNorm1d, nn.ReLU] * 2 + [nn.Linear]
    for optimizer in (agent.actor.optimizer, agent.critic.optimizer):
        assert optimizer.defaults["betas"] == (0.5, 0.999)
    critic_before = [p.detach().clone() for p in agent.critic.parameters()]
    target_before = [p.detach().clone() for p in agent.critic_target.parameters()]
    agent.learn(40)  # 20 random steps, then 20 updates
    assert agent._n_updates == 20
    targets, critics = agent.critic_target.parameters(), agent.critic.parameters()
    assert all(torch.equal(a, b) for a, b in zip(target_before, targets, strict=True))
    assert not all(torch.equal(a, b) for a, b in zip(critic_before, critics, strict=True))
    norm = agent.critic.q_networks[0][1]
    assert norm.num_batches_tracked == 20 and norm.running_mean.abs().sum() > 0
    assert agent.critic.training  # left in training mode after the actor's pass


def test_the_crossq_critic_update_is_the_joint_pass_by_hand():
    agent = tiny_agent()
    agent.learn(30)
    critic, actor = agent.critic, agent.actor
    params = list(critic.parameters())

    def draws():
        torch.manual_seed(3)
        np.random.seed(3)  # noqa: NPY002 (the buffer's sampling)
        data = agent.replay_buffer.sample(16)
        actor.action_log_prob(data.observations)  # the actor's sample, drawn first in an update
        with torch.no_grad():
            next_actions, next_log_prob = actor.action_log_prob(data.next_observations)
        return data, next_actions, next_log_prob.reshape(-1, 1)

    def critic_grads(joint: bool) -> list[torch.Tensor]:
        data, next_actions, next_log_prob = draws()
        alpha = torch.exp(agent.log_ent_coef.detach())
        n = len(data.actions)
        if joint:
            stacked = {k: torch.cat([data.observations[k], data.next_observations[k]])
                       for k in data.observations}  # fmt: skip
            values = critic(stacked, torch.cat([data.actions, next_actions]))
            current, following = [q[:n] for q in values], [q[n:].detach() for q in values]
        else:  # each half normalised on its own: not CrossQ's pass
            current = critic(data.observations, data.actions)
            with torch.no_grad():
                following = critic(data.next_observations, next_actions)
        next_q = torch.min(*following) - alpha * next_log_prob
        target = data.rewards + (1 - data.dones) * data.discounts * next_q
        loss = 0.5 * sum(F.mse_loss(q, target) for q in current)
        return [g.detach() for g in torch.autograd.grad(loss, params)]

    expected, separate = critic_grads(joint=True), critic_grads(joint=False)
    recorded = []
    hook = critic.optimizer.register_step_pre_hook(
        lambda optimizer, *_: recorded.append([p.grad.clone() for p in params])
    )
    torch.manual_seed(3)
    np.random.seed(3)  # noqa: NPY002
    agent.train(gradient_steps=1, batch_size=16)
    hook.remove()
    for ours, by_hand in zip(recorded[0], expected, strict=True):
        assert torch.allclose(ours, by_hand, atol=1e-6, rtol=1e-4)
    assert any(not torch.allclose(a, b, atol=1e-6) for a, b in zip(expected, separate, strict=True))


@pytest.mark.parametrize("crossq", [False, True])
def test_the_actor_reads_the_critics_running_statistics_under_crossq(crossq, monkeypatch):
    agent = tiny_agent(crossq)
    modes = []
    original = update.critic_values_at

    def recording(critic, *args):
        modes.append(critic.training)
        return original(critic, *args)

    monkeypatch.setattr(update, "critic_values_at", recording)
    agent.learn(23)
    assert modes == [not crossq] * 3


def test_crossq_settings_that_cannot_work_are_refused_and_fresh_critics_forget_statistics():
    with pytest.raises(ValueError, match="drop critic_layer_norm"):
        get_config("tiny", crossq=True, critic_layer_norm=True)
    with pytest.raises(ValueError, match="batch-norm statistics"):
        get_config("tiny", crossq=True, finetune_critic="probe")
    agent = tiny_agent()
    agent.learn(30)
    norm = agent.critic.q_networks[0][1]
    assert norm.running_mean.abs().sum() > 0
    train.start_finetuning(agent, "fresh")
    assert norm.running_mean.abs().sum() == 0 and norm.num_batches_tracked == 0
