"""The actor-critic MWM learns entirely inside the world model (DreamerV2's behaviour learning).

From every posterior state of a replay batch, the actor imagines ``H = 15`` steps with the RSSM
prior. With rewards ``r_{t+1}`` of the imagined states, the learned discount
``d_{t+1} = gamma * P(not terminal)``, and the slow critic's values ``v``, the targets are the
lambda-returns (computed backwards, ``R_H = v_H``):

    R_t = r_{t+1} + d_{t+1} * ((1 - lambda) * v_{t+1} + lambda * R_{t+1})

weighted by ``w_t = (1 - terminal_0) * prod_{1<=k<=t} d_k`` (later imagined steps count less).

    critic loss = mean_t w_t * (V(feat_t) - sg(R_t))^2
    actor loss  = -mean_t w_t * (rho * R_t                              dynamics backprop
                                 + (1 - rho) * log pi(a|s) * sg(R_t - v_t)  REINFORCE
                                 + eta * H[pi(.|s_t)])                   entropy

with ``rho = 1`` for ``actor_grad="dynamics"`` (the paper), 0 for ``"reinforce"``, the mix for
``"both"``. The slow critic is copied from the critic every 100 updates.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from functools import partial

import torch
from torch import nn

from lamp_agents.common.nets import Optimizer, StreamNorm, chunked, frozen, mlp
from lamp_agents.mwm.config import MWMConfig
from lamp_agents.mwm.world_model import RSSM, State, WorldModel, stack_states

RewardFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
"""``(feat [H+1, N, F], action [H+1, N, A]) -> reward [H, N]`` of imagined states 1..H."""


class TruncNormal:
    """A normal truncated to [-1, 1] with reparameterised samples (inverse-CDF method)."""

    def __init__(self, loc: torch.Tensor, scale: torch.Tensor):
        self.loc, self.scale = loc, scale
        self._alpha = (-1 - loc) / scale
        self._beta = (1 - loc) / scale
        self._cdf_a, self._cdf_b = _normal_cdf(self._alpha), _normal_cdf(self._beta)
        self._z = (self._cdf_b - self._cdf_a).clamp_min(1e-6)

    def rsample(self) -> torch.Tensor:
        u = torch.rand_like(self.loc)
        p = (self._cdf_a + u * self._z).clamp(1e-6, 1 - 1e-6)
        x = self.loc + self.scale * math.sqrt(2) * torch.erfinv(2 * p - 1)
        return x.clamp(-1 + 1e-6, 1 - 1e-6)

    def mode(self) -> torch.Tensor:
        return self.loc

    def log_prob(self, x: torch.Tensor) -> torch.Tensor:
        z = (x - self.loc) / self.scale
        log_density = -0.5 * z**2 - math.log(math.sqrt(2 * math.pi)) - self.scale.log()
        return (log_density - self._z.log()).sum(-1)

    def entropy(self) -> torch.Tensor:
        ent = (
            math.log(math.sqrt(2 * math.pi * math.e))
            + self.scale.log()
            + self._z.log()
            + (self._alpha * _normal_pdf(self._alpha) - self._beta * _normal_pdf(self._beta))
            / (2 * self._z)
        )
        return ent.sum(-1)


def _normal_pdf(x: torch.Tensor) -> torch.Tensor:
    return torch.exp(-0.5 * x**2) / math.sqrt(2 * math.pi)


def _normal_cdf(x: torch.Tensor) -> torch.Tensor:
    return 0.5 * (1 + torch.erf(x / math.sqrt(2)))


class Actor(nn.Module):
    """feat -> TruncNormal(tanh(mean), 2 * sigmoid(std / 2) + min_std), as DreamerV2."""

    def __init__(self, in_dim: int, action_dim: int, config: MWMConfig):
        super().__init__()
        self.net = mlp(in_dim, config.actor_layers, 2 * action_dim)
        self.min_std = config.actor_min_std

    def forward(self, feat: torch.Tensor) -> TruncNormal:
        return self.distribution(self.net(feat))

    def distribution(self, net_out: torch.Tensor) -> TruncNormal:
        """The policy from the network's raw output (so the network can run in chunks)."""
        mean, std = net_out.float().chunk(2, -1)
        return TruncNormal(torch.tanh(mean), 2 * torch.sigmoid(std / 2) + self.min_std)


def lambda_returns(
    reward: torch.Tensor, value: torch.Tensor, discount: torch.Tensor, lam: float
) -> torch.Tensor:
    """``R_t`` for t = 0..H-1 from ``reward, discount [H]`` (of states 1..H) and ``value [H+1]``
    (of states 0..H), bootstrapped from ``value[H]``."""
    returns, last = [], value[-1]
    for t in reversed(range(reward.shape[0])):
        last = reward[t] + discount[t] * ((1 - lam) * value[t + 1] + lam * last)
        returns.append(last)
    return torch.stack(returns[::-1])


class ActorCritic(nn.Module):
    """Actor, critic and slow critic, trained on imagined rollouts of a :class:`WorldModel`."""

    def __init__(self, action_dim: int, config: MWMConfig, lang_dim: int = 0):
        super().__init__()
        self.config = config
        self.lang_dim = lang_dim if config.lang_to_actor_critic else 0
        in_dim = config.feat_dim + self.lang_dim
        self.actor = Actor(in_dim, action_dim, config)
        self.critic = mlp(in_dim, config.critic_layers, 1)
        self.slow_critic = copy.deepcopy(self.critic).requires_grad_(False)
        self.reward_norm = StreamNorm(config.reward_norm_momentum)
        self.actor_opt = Optimizer(self.actor.parameters(), config.actor_optimizer, "actor")
        self.critic_opt = Optimizer(self.critic.parameters(), config.critic_optimizer, "critic")
        self.updates = 0

    def inputs(self, feat: torch.Tensor, lang: torch.Tensor | None) -> torch.Tensor:
        """What actor and critic see: the latent, plus the instruction if configured."""
        if not self.lang_dim:
            return feat
        return torch.cat([feat, lang.expand(*feat.shape[:-1], -1)], -1)

    def linear_probe_critic(self) -> None:
        """The paper's finetuning: freeze the critic's body, train only its output layer."""
        for layer in list(self.critic)[:-1]:
            layer.requires_grad_(False)
        self.critic_opt = Optimizer(self.critic.parameters(), self.config.critic_optimizer,
                                    "critic")

    def imagine(self, rssm: RSSM, start: State, lang: torch.Tensor | None) -> tuple[State, ...]:
        """Roll the actor out for ``imag_horizon`` steps from ``start`` (flat [N] states);
        returns the states [H+1, N] and the actions [H+1, N, A] (action[t] led to state t)."""
        state = {k: v.detach() for k, v in start.items()}
        states, actions = [state], []
        for _ in range(self.config.imag_horizon):
            feat = RSSM.feat(state).detach()
            action = self.actor(self.inputs(feat, lang)).rsample()
            state = rssm.img_step(state, action)
            states.append(state)
            actions.append(action)
        actions.insert(0, torch.zeros_like(actions[0]))
        return stack_states(states, 0), torch.stack(actions)

    def update(
        self,
        world_model: WorldModel,
        start: State,
        is_terminal: torch.Tensor,
        reward_fn: RewardFn,
        lang: torch.Tensor | None = None,
    ) -> dict[str, float]:
        """One actor and one critic step from the posteriors ``start`` (flat [N])."""
        c = self.config
        # Everything after the rollout acts on each start state's trajectory alone, so it runs
        # ``imag_chunk`` start states at a time (dim 1 of the [H+1, N, ...] tensors).
        per_start = partial(chunked, chunk=c.imag_chunk, dim=1)
        with frozen(world_model):  # the actor's loss flows through, not into, the model
            states, actions = self.imagine(world_model.rssm, start, lang)
            feat = RSSM.feat(states)
            inputs = self.inputs(feat, lang)

            def targets(feat, actions, inputs):
                """Rewards and discounts of states 1..H, slow-critic values of 0..H."""
                return (
                    reward_fn(feat, actions).float(),
                    c.discount * world_model.discount(feat[1:]),
                    self.slow_critic(inputs).squeeze(-1).float(),
                )

            reward, discount, value = per_start(targets, feat, actions, inputs)
            reward = self.reward_norm(reward)
            first = (1.0 - is_terminal.float()).unsqueeze(0)
            weight = torch.cumprod(torch.cat([first, discount[:-1]], 0), 0).detach()
            returns = lambda_returns(reward, value, discount, c.discount_lambda)
            policy = self.actor.distribution(per_start(self.actor.net, inputs[:-1].detach()))
            objective = self._objective(policy, actions[1:], returns, value[:-1])
            entropy = policy.entropy()
            actor_loss = -(weight * (objective + c.actor_entropy * entropy)).mean()
            metrics = self.actor_opt.step(actor_loss)
        critic_pred = per_start(self.critic, inputs[:-1].detach()).squeeze(-1).float()
        critic_loss = (weight * (critic_pred - returns.detach()).pow(2)).mean()
        metrics |= self.critic_opt.step(critic_loss)
        self.updates += 1
        if self.updates % c.slow_target_update == 0:
            self._update_slow_critic()
        metrics |= {
            "imag_reward": reward.mean().item(),
            "imag_return": returns.mean().item(),
            "actor_entropy": entropy.mean().item(),
        }
        return metrics

    def _objective(
        self,
        policy: TruncNormal,
        actions: torch.Tensor,
        returns: torch.Tensor,
        baseline: torch.Tensor,
    ) -> torch.Tensor:
        c = self.config
        if c.actor_grad == "dynamics":
            return returns
        advantage = (returns - baseline).detach()
        reinforce = policy.log_prob(actions.detach()) * advantage
        if c.actor_grad == "reinforce":
            return reinforce
        return c.actor_grad_mix * returns + (1 - c.actor_grad_mix) * reinforce

    @torch.no_grad()
    def _update_slow_critic(self) -> None:
        mix = self.config.slow_target_fraction
        for slow, fast in zip(self.slow_critic.parameters(), self.critic.parameters(), strict=True):
            slow.mul_(1 - mix).add_(mix * fast)


__all__ = ["Actor", "ActorCritic", "RewardFn", "TruncNormal", "lambda_returns"]
