"""Feature-SAC's update: SB3's SAC update, the same math in the same order, with less work.

SB3's ``SAC.train`` per gradient step (Haarnoja et al. 2018, learned temperature):

1. ``a~, log pi(a~|s) = actor(s)``; temperature loss ``-log(alpha) (log pi + H_target)``;
2. target ``y = r_n + (1 - done) gamma_n (min_j Q'_j(s', a') - alpha log pi(a'|s'))``,
   ``a' ~ actor(s')`` (``r_n``, ``gamma_n``: the buffer's n-step return and discount);
3. critic loss ``1/2 sum_j mse(Q_j(s, a), y)``, one Adam step;
4. actor loss ``mean(alpha log pi(a~|s) - min_j Q_j(s, a~))`` on the updated critics, one step;
5. Polyak averaging of the target critics.

With ``crossq`` (Bhatt et al. 2024; the critics batch-normed, :class:`RegularizedCritic`) there
are no target critics: steps 2-3 are one forward pass of the critics, in training mode, over
``(s, a)`` and ``(s', a')`` together, so that both halves share the batch's normalisation; the
target ``y`` takes the second half's values (no gradient), the loss the first half's. Step 4
reads the critics in evaluation mode (their running statistics), and step 5 is skipped.

What :class:`FeatureSAC` does differently, none of which changes a number:

- step 4 computes no gradient for the critics' weights (SB3 computes them and zeroes them at the
  next critic step): the critics' parameters are excluded from that backward pass, and the
  first layer's observation half ``W_s f(s) + b`` is computed once without a graph, so the
  backward pass runs through the critics only as far as the action ``a~``;
- losses are logged as the mean of one tensor per update round instead of a Python float per
  gradient step, and the Polyak update is one fused ``torch._foreach_lerp_`` call.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from stable_baselines3 import SAC
from torch import nn


def critic_values_at(critic: nn.Module, observations: dict, actions: torch.Tensor) -> torch.Tensor:
    """``(batch, n_critics)`` Q-values at ``actions`` with gradients for ``actions`` only.

    The features and each first layer's observation half are computed without a graph; the
    critics' weights take no part in the backward pass (their ``requires_grad`` is off)."""
    with torch.no_grad():
        features = critic.extract_features(observations, critic.features_extractor)
    width = features.shape[1]
    values = []
    for q_net in critic.q_networks:
        first: nn.Linear = q_net[0]
        with torch.no_grad():
            state_part = F.linear(features, first.weight[:, :width], first.bias)
        hidden = state_part + F.linear(actions, first.weight[:, width:])
        values.append(q_net[1:](hidden))
    return torch.cat(values, dim=1)


def joint_values(
    critic: nn.Module, observations: dict, actions: torch.Tensor, next_observations: dict,
    next_actions: torch.Tensor,
) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """CrossQ's critic pass: each critic's values at ``(s, a)`` (with gradients) and at
    ``(s', a')`` (without), from one forward pass over both batches stacked, so that batch norm
    sees, and normalises, the two together."""
    n = len(actions)
    stacked = {key: torch.cat([observations[key], next_observations[key]]) for key in observations}
    values = critic(stacked, torch.cat([actions, next_actions]))
    return [q[:n] for q in values], [q[n:].detach() for q in values]


class FeatureSAC(SAC):
    """SB3's SAC with :func:`train` doing the same update with less work (module docs).

    ``critic_warmup`` (set by finetuning, PEBBLE's ``reset_update``): that many critic-only
    updates (steps 2-3 and 5 with the temperature as it is) run before the first full one."""

    critic_warmup: int = 0

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        if self.critic_warmup:
            warmup, self.critic_warmup = self.critic_warmup, 0
            self._train(warmup, batch_size, critic_only=True)
        self._train(gradient_steps, batch_size)

    def _train(self, gradient_steps: int, batch_size: int, critic_only: bool = False) -> None:
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)
        critic_params = list(self.critic.parameters())
        target_params = list(self.critic_target.parameters())
        logs: dict[str, list[torch.Tensor]] = {"ent_coef": [], "actor": [], "critic": []}

        for gradient_step in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            discounts = data.discounts if data.discounts is not None else self.gamma
            if self.use_sde:
                self.actor.reset_noise()
            if not critic_only:  # the actor's sample for steps 1 and 4
                actions_pi, log_prob = self.actor.action_log_prob(data.observations)
                log_prob = log_prob.reshape(-1, 1)

            # 1. temperature
            if self.ent_coef_optimizer is not None and critic_only:
                ent_coef = torch.exp(self.log_ent_coef.detach())  # type: ignore[union-attr]
            elif self.ent_coef_optimizer is not None and self.log_ent_coef is not None:
                ent_coef = torch.exp(self.log_ent_coef.detach())
                ent_coef_loss = -(self.log_ent_coef * (log_prob + self.target_entropy).detach())
                self.ent_coef_optimizer.zero_grad()
                ent_coef_loss.mean().backward()
                self.ent_coef_optimizer.step()
            else:
                ent_coef = self.ent_coef_tensor
            logs["ent_coef"].append(ent_coef.detach())

            # 2. the bootstrapped target (and, with crossq, the critics' values in the same pass)
            with torch.no_grad():
                next_actions, next_log_prob = self.actor.action_log_prob(data.next_observations)
            if self.policy.crossq:
                current, next_values = joint_values(
                    self.critic, data.observations, data.actions, data.next_observations,
                    next_actions,
                )  # fmt: skip
            else:
                current = None
                with torch.no_grad():
                    next_values = self.critic_target(data.next_observations, next_actions)
            with torch.no_grad():
                next_q = torch.cat(next_values, 1).min(dim=1, keepdim=True).values
                next_q = next_q - ent_coef * next_log_prob.reshape(-1, 1)
                target = data.rewards + (1 - data.dones) * discounts * next_q

            # 3. critics
            if current is None:
                current = self.critic(data.observations, data.actions)
            critic_loss = 0.5 * sum(F.mse_loss(q, target) for q in current)
            self.critic.optimizer.zero_grad()
            critic_loss.backward()  # type: ignore[union-attr]
            self.critic.optimizer.step()
            logs["critic"].append(critic_loss.detach())  # type: ignore[union-attr]

            # 4. actor, through the updated critics to the action only
            if critic_only:
                self._update_targets(gradient_step, critic_params, target_params)
                continue
            trainable = [param.requires_grad for param in critic_params]  # a probe freezes some
            for param in critic_params:
                param.requires_grad_(False)
            if self.policy.crossq:  # the critics' running statistics
                self.critic.set_training_mode(False)
            q_pi = critic_values_at(self.critic, data.observations, actions_pi)
            if self.policy.crossq:
                self.critic.set_training_mode(True)
            for param, flag in zip(critic_params, trainable, strict=True):
                param.requires_grad_(flag)
            actor_loss = (ent_coef * log_prob - q_pi.min(dim=1, keepdim=True).values).mean()
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()
            logs["actor"].append(actor_loss.detach())

            # 5. target critics
            self._update_targets(gradient_step, critic_params, target_params)

        self._n_updates += gradient_steps
        if critic_only:
            return
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        for name, values in logs.items():
            key = name if name == "ent_coef" else f"{name}_loss"
            self.logger.record(f"train/{key}", float(torch.stack(values).mean()))

    def _update_targets(self, step: int, params: list, target_params: list) -> None:
        if self.policy.crossq:  # no target critics
            return
        if step % self.target_update_interval == 0:
            with torch.no_grad():
                torch._foreach_lerp_(target_params, params, self.tau)
                for stats, target_stats in zip(
                    self.batch_norm_stats, self.batch_norm_stats_target, strict=True
                ):
                    target_stats.copy_(stats)


__all__ = ["FeatureSAC", "critic_values_at", "joint_values"]
