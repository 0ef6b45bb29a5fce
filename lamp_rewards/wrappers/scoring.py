"""Reward arithmetic and per-episode state, shared by every front-end: raw VLM scores ->
rewards, an episode's cached features, and one env's language reward step by step."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

from lamp_rewards.models import load_reward_model
from lamp_rewards.models.base import RewardModel, fast_inference
from lamp_rewards.prompts import PromptSampler
from lamp_rewards.running_stats import RunningMeanStd
from lamp_rewards.wrappers.inputs import (
    STD_EPS,
    Prompts,
    check_finite,
    check_reward_mode,
    instruction_embedding,
)
from lamp_rewards.wrappers.relabel import relabel_episode


class _RewardShaper:
    """Raw VLM scores -> rewards: optional per-instruction standardisation, then mode and scale.

    Standardisation keeps one :class:`RunningMeanStd` per instruction (VLM scores' offsets and
    spreads differ between instructions), updates it with each new score, then gives
    ``(score - mean) / (std + 1e-8)`` (so an instruction's first score is 0).
    """

    def __init__(self, reward_mode: str, scale: float, standardize: bool):
        check_reward_mode(reward_mode)
        if not math.isfinite(scale):
            raise ValueError(f"scale must be finite, got {scale}")
        self.reward_mode = reward_mode
        self.scale = float(scale)
        self.stats: dict[str, RunningMeanStd] | None = {} if standardize else None

    def __call__(self, env_reward: float, vlm_reward: float, instruction: str) -> float:
        term = vlm_reward
        if self.stats is not None:
            stats = self.stats.setdefault(instruction, RunningMeanStd())
            stats.update(vlm_reward)
            term = float((vlm_reward - stats.mean) / (stats.std + STD_EPS))
        term *= self.scale
        return term if self.reward_mode == "replace" else float(env_reward) + term


class EpisodeScorer:
    """One episode of one env: its instruction, the model's context and text embedding of it
    (computed once), and its frames so far — as features when scored per step, as raw frames
    when scoring is deferred — so memory grows with the episode's length only."""

    def __init__(
        self, model: RewardModel, instruction: str, context_kwargs: Mapping[str, Any]
    ) -> None:
        self.model = model
        self.instruction = instruction
        self.context_kwargs = dict(context_kwargs)
        self.context = model.instruction_context(instruction, **self.context_kwargs)
        self.embedding = instruction_embedding(model, instruction)
        self.length = 0  # frames seen, the reset frame included
        self._features: torch.Tensor | None = None  # [capacity, F]; rows [:length] are used
        self.frames: list[np.ndarray] = []
        self.env_rewards: list[float] = []

    def add_features(self, features: torch.Tensor) -> None:
        """Append one frame's features ``[F]`` (capacity doubles, so appends are amortised O(1))."""
        if self._features is None or self.length == len(self._features):
            grown = torch.empty(
                (max(64, 2 * self.length), features.shape[-1]),
                dtype=features.dtype,
                device=features.device,
            )
            if self._features is not None:
                grown[: self.length] = self._features
            self._features = grown
        self._features[self.length] = features
        self.length += 1

    def add_frame(self, frame: np.ndarray, env_reward: float | None = None) -> None:
        """Keep a raw frame (copied: vector envs may reuse their buffers) for deferred scoring."""
        self.frames.append(np.array(frame, copy=True))
        if env_reward is not None:
            self.env_rewards.append(float(env_reward))
        self.length += 1

    def score_last(self) -> float:
        """The reward of the newest frame given all of the episode's frames so far."""
        with fast_inference(self.model.device, self.model.bf16):
            reward = self.model.score(
                self._features[: self.length], self.context, [self.length - 1]
            )
        check_finite(reward, f"{self.model.name}'s reward")
        return float(reward.float()[0])

    def score_steps(self) -> np.ndarray:
        """Deferred: the rewards ``[T]`` of the episode's steps in one batched pass."""
        rewards = relabel_episode(self.model, self.frames, self.instruction, **self.context_kwargs)
        return rewards[1:]


class LanguageReward:
    """What both wrappers share: the model, prompt sampling, reward shaping, and the per-step
    logic that turns a frame (and its features) into a reward for an episode."""

    def __init__(
        self,
        model: RewardModel | None,
        prompt_style: int | None,
        prompts: Prompts,
        reward_mode: str,
        scale: float,
        standardize: bool,
        per_step: bool,
        objects_key: str,
        context_kwargs: Mapping[str, Any] | None,
    ) -> None:
        if model is None:
            model = load_reward_model()  # the built-in model shipped with the package
        if not isinstance(model, RewardModel):
            raise TypeError(f"model must be a lamp_rewards RewardModel, got {type(model)}")
        self.model = model
        self.shaper = _RewardShaper(reward_mode, scale, standardize)
        self.sampler = PromptSampler(style=prompt_style, prompts=prompts)
        self.per_step = bool(per_step)
        self.objects_key = objects_key
        self.context_kwargs = dict(context_kwargs or {})

    def encode(self, frames: Sequence[np.ndarray]) -> list[torch.Tensor | None]:
        """Per-step: every frame's features in ONE batched forward; deferred: no model work."""
        if not self.per_step or not frames:
            return [None] * len(frames)
        features = self.model.encode_frames(np.stack(frames))
        check_finite(features, f"{self.model.name}'s frame features")
        return list(features)

    def start(
        self,
        objects: Sequence[str] | None,
        rng: np.random.Generator,
        frame: np.ndarray,
        features: torch.Tensor | None,
    ) -> EpisodeScorer:
        """A new episode: a fresh instruction, its context, and the reset frame."""
        instruction = self.sampler.sample(list(objects) if objects is not None else [], rng)
        episode = EpisodeScorer(self.model, instruction, self.context_kwargs)
        self._add(episode, frame, features, None)
        return episode

    def advance(
        self,
        episode: EpisodeScorer,
        frame: np.ndarray,
        features: torch.Tensor | None,
        env_reward: float,
        done: bool,
    ) -> tuple[float, float, dict[str, np.ndarray]]:
        """A step's (reward, raw VLM score, end-of-episode info): scored now when per-step, else
        the env reward and NaN, with the whole episode scored at its end."""
        self._add(episode, frame, features, env_reward)
        if self.per_step:
            vlm = episode.score_last()
            return self.shaper(env_reward, vlm, episode.instruction), vlm, {}
        if not done:
            return float(env_reward), math.nan, {}
        vlm_rewards = episode.score_steps()
        shaped = [
            self.shaper(r, v, episode.instruction)
            for r, v in zip(episode.env_rewards, vlm_rewards.tolist(), strict=True)
        ]
        final = {
            "episode_vlm_rewards": vlm_rewards,
            "episode_rewards": np.asarray(shaped, dtype=np.float32),
        }
        return float(env_reward), math.nan, final

    @staticmethod
    def _add(
        episode: EpisodeScorer,
        frame: np.ndarray,
        features: torch.Tensor | None,
        env_reward: float | None,
    ) -> None:
        if features is not None:
            episode.add_features(features)
        else:
            episode.add_frame(frame, env_reward)
