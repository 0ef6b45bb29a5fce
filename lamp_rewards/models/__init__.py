"""Reward models by name, each loaded from a local checkpoint (nothing is downloaded)."""

from __future__ import annotations

import importlib

import torch

from lamp_envs.checks import check_choice
from lamp_rewards.models.base import RewardModel

# name -> "module:function"; imported on demand, so unused models cost no import time.
MODEL_LOADERS: dict[str, str] = {
    "builtin": "lamp_rewards.models.builtin:load",
    "r3m": "lamp_rewards.models.r3m:load",
    "clip-zest": "lamp_rewards.models.clip_zest:load",
    "video": "lamp_rewards.models.video:load",
}


def load_reward_model(
    name: str = "builtin",
    checkpoint: str | None = None,
    device: str | torch.device | None = None,
    **kwargs,
) -> RewardModel:
    """Load reward model ``name`` from a local ``checkpoint`` on ``device`` (default: GPU if any).

    The default is the built-in in-domain model, whose weights ship in the package (its default
    ``checkpoint``); the other models need a local checkpoint.

    ``kwargs`` go to the model's loader (e.g. ``bf16=False``).
    """
    check_choice("reward model", name, sorted(MODEL_LOADERS))
    module, function = MODEL_LOADERS[name].split(":")
    loader = getattr(importlib.import_module(module), function)
    return loader(checkpoint, device=device, **kwargs)


__all__ = ["MODEL_LOADERS", "RewardModel", "load_reward_model"]
