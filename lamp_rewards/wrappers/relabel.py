"""A stored episode scored in one batched pass (replay-buffer relabelling)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from lamp_rewards.models.base import RewardModel
from lamp_rewards.wrappers.inputs import _as_frames, check_finite


def relabel_episode(
    model: RewardModel,
    frames: np.ndarray | Sequence[np.ndarray],
    instruction: str,
    **kwargs: Any,
) -> np.ndarray:
    """Rewards ``[T]`` (float32) of a stored episode's uint8 frames ``[T, H, W, 3]`` (an array or
    a list of ``[H, W, 3]`` frames) for ``instruction``, in one batched pass.

    For replay buffers: relabel transitions with a new instruction or a new model without
    re-running the env. ``rewards[t]`` scores frame ``t`` given frames ``0..t``; with frame 0
    the reset frame, ``rewards[1:]`` are the per-step rewards :class:`LanguageRewardWrapper` gave
    (before shaping). ``kwargs`` go to ``model.instruction_context``.
    """
    rewards = model.score_episode(_as_frames(frames), instruction, **kwargs)
    check_finite(rewards, f"{model.name}'s rewards of the episode")
    return rewards
