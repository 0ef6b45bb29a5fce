"""The input layer of feature-SAC's actor and critics: frozen features, proprio and a learned
low-dimensional projection of the instruction embedding, concatenated.

The projection is why this exists: a 384- or 768-d sentence embedding fed as-is would be most
of every first layer's inputs (and its cost) while carrying one choice among a few dozen
instructions. Each network (actor, each critic stack) learns its own projection.
"""

from __future__ import annotations

import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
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


__all__ = ["FeatureLanguageExtractor"]
