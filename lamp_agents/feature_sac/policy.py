"""Feature-SAC's networks: the input layer of its actor and critics (frozen features, proprio
and a learned low-dimensional projection of the instruction embedding, concatenated), and the
SAC policy whose critics may carry dropout and LayerNorm, or BatchNorm (CrossQ), after each
hidden layer.

The projection is why this exists: a 384- or 768-d sentence embedding fed as-is would be most
of every first layer's inputs (and its cost) while carrying one choice among a few dozen
instructions. Each network (actor, each critic stack) learns its own projection.
"""

from __future__ import annotations

from typing import Any

import torch
from gymnasium import spaces
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, create_mlp
from stable_baselines3.sac.policies import MultiInputPolicy
from torch import nn

from lamp_agents.feature_sac.features import FEATURES_KEY
from lamp_rewards import LANG_KEY


class FeatureLanguageExtractor(BaseFeaturesExtractor):
    """``cat(features, state, W lang + b)`` for ``{features, state, lang_embedding}`` inputs."""

    def __init__(self, observation_space: spaces.Dict, lang_dim: int = 32) -> None:
        keys = [k for k in observation_space.spaces if k != LANG_KEY]
        if FEATURES_KEY not in keys:
            raise ValueError(f"observations need {FEATURES_KEY!r}, got {list(observation_space)}")
        flat = sum(int(observation_space[k].shape[0]) for k in keys)
        has_lang = LANG_KEY in observation_space.spaces
        super().__init__(observation_space, flat + (lang_dim if has_lang else 0))
        self.keys = keys
        self.lang = (
            nn.Linear(int(observation_space[LANG_KEY].shape[0]), lang_dim) if has_lang else None
        )

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        parts = [observations[k].flatten(1) for k in self.keys]
        if self.lang is not None:
            parts.append(self.lang(observations[LANG_KEY]))
        return torch.cat(parts, dim=1)


# CrossQ's batch-norm momentum (0.99 in its running average's convention; torch counts the new
# batch's share).
BATCH_NORM_MOMENTUM = 0.01


def _batch_norm(width: int) -> nn.Module:
    return nn.BatchNorm1d(width, momentum=BATCH_NORM_MOMENTUM)


class RegularizedCritic(ContinuousCritic):
    """SB3's twin Q-networks with ``Linear -> Dropout(p) -> LayerNorm -> ReLU`` hidden layers
    (DroQ's critic; ``dropout=0`` leaves LayerNorm alone, RLPD's), which keep the critic stable
    at many updates per env step; or, with ``batch_norm``, ``Linear -> BatchNorm -> ReLU``
    (CrossQ's, trained without a target network: :mod:`lamp_agents.feature_sac.update`). The
    output layer is a plain ``Linear``, as SB3's, so the linear probe and fresh heads of
    finetuning apply unchanged."""

    def __init__(
        self, *args: Any, dropout: float = 0.0, batch_norm: bool = False, **kwargs: Any
    ) -> None:
        super().__init__(*args, **kwargs)
        inputs = self.q_networks[0][0].in_features
        widths = [m.out_features for m in self.q_networks[0] if isinstance(m, nn.Linear)][:-1]
        extra: list[Any] = [_batch_norm if batch_norm else nn.LayerNorm]
        if dropout > 0:
            extra.insert(0, lambda _: nn.Dropout(dropout))
        self.q_networks = []
        for idx in range(self.n_critics):
            q_net = nn.Sequential(*create_mlp(inputs, 1, widths, post_linear_modules=extra))
            self.add_module(f"qf{idx}", q_net)
            self.q_networks.append(q_net)


class FeatureSACPolicy(MultiInputPolicy):
    """SB3's SAC ``MultiInputPolicy``; ``critic_layer_norm`` builds :class:`RegularizedCritic`
    critics (with ``critic_dropout``), ``crossq`` batch-norm ones."""

    def __init__(
        self, *args: Any, critic_layer_norm: bool = False, critic_dropout: float = 0.0,
        crossq: bool = False, **kwargs: Any,
    ) -> None:  # fmt: skip
        self.critic_layer_norm, self.critic_dropout = critic_layer_norm, critic_dropout
        self.crossq = crossq
        super().__init__(*args, **kwargs)

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> Any:
        if not (self.critic_layer_norm or self.crossq):
            return super().make_critic(features_extractor)
        kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        critic = RegularizedCritic(**kwargs, dropout=self.critic_dropout, batch_norm=self.crossq)
        return critic.to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(critic_layer_norm=self.critic_layer_norm, critic_dropout=self.critic_dropout,
                    crossq=self.crossq)  # fmt: skip
        return data


__all__ = ["FeatureLanguageExtractor", "FeatureSACPolicy", "RegularizedCritic"]
