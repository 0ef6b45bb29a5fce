"""The language reward on one Gymnasium env: :class:`LanguageRewardWrapper`."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import RecordConstructorArgs

from lamp_rewards.models.base import RewardModel
from lamp_rewards.prompts import DEFAULT_PROMPT_STYLE
from lamp_rewards.running_stats import RunningMeanStd
from lamp_rewards.wrappers.inputs import (
    FrameSource,
    Prompts,
    _prompt_rng,
    task_prompts,
    with_lang,
    with_lang_space,
)
from lamp_rewards.wrappers.scoring import EpisodeScorer, LanguageReward


class LanguageRewardWrapper(gym.Wrapper, RecordConstructorArgs):
    """Rewards any pixel env with a frozen VLM's score of its frames for a sampled instruction.

    Args:
        env: a Gymnasium env whose frames are a Dict observation's image key, an image Box
            observation, or ``render()`` (``render_mode="rgb_array"``).
        model: the :class:`RewardModel` that scores frames; ``None`` loads the built-in one.
        prompt_style, prompts: passed to :class:`~lamp_rewards.prompts.PromptSampler`, which
            samples each episode's instruction from the objects in ``info[objects_key]``; on a
            lamp downstream task, ``prompts=None`` means the task's own instructions.
        image_key: the Dict observation's image key (default: ``image_front`` if present, else
            the only uint8 HxWx3 Box).
        reward_mode: ``"replace"`` (reward = ``scale * vlm``) or ``"add"`` (env reward +
            ``scale * vlm``).
        scale: the VLM term's factor.
        standardize: standardise the VLM term with a running mean and std per instruction
            (Welford; updated with each score, then applied; an instruction's first score gives
            0) before scaling.
        per_step: score each step as it happens (``info["vlm_reward"]``). ``False`` defers:
            steps return the env reward with ``info["vlm_reward"] = nan``, and the step that ends
            the episode (terminated or truncated) carries ``info["episode_vlm_rewards"]`` (raw
            scores, float32 ``[T]``, one per step) and ``info["episode_rewards"]`` (what the
            per-step mode would have returned) from one batched pass, to relabel a replay buffer.
        objects_key: the ``info`` key with the scene's object class names.
        seed: seeds the instruction sampling (combined with ``reset(seed=...)`` when given).
        context_kwargs: options for ``model.instruction_context`` (model-specific).

    Observations gain ``lang_embedding`` (see the module docs); ``info["instruction"]`` is the
    episode's instruction at every reset and step.
    """

    def __init__(
        self,
        env: gym.Env,
        model: RewardModel | None = None,
        prompt_style: int | None = DEFAULT_PROMPT_STYLE,
        prompts: Prompts = None,
        image_key: str | None = None,
        reward_mode: str = "replace",
        scale: float = 1.0,
        standardize: bool = False,
        per_step: bool = True,
        objects_key: str = "objects",
        seed: int | None = None,
        context_kwargs: Mapping[str, Any] | None = None,
    ) -> None:
        RecordConstructorArgs.__init__(
            self,
            model=model,
            prompt_style=prompt_style,
            prompts=prompts,
            image_key=image_key,
            reward_mode=reward_mode,
            scale=scale,
            standardize=standardize,
            per_step=per_step,
            objects_key=objects_key,
            seed=seed,
            context_kwargs=context_kwargs,
        )
        gym.Wrapper.__init__(self, env)
        self._core = LanguageReward(
            model,
            prompt_style=prompt_style,
            prompts=task_prompts(env, prompts),
            reward_mode=reward_mode,
            scale=scale,
            standardize=standardize,
            per_step=per_step,
            objects_key=objects_key,
            context_kwargs=context_kwargs,
        )
        self._source = FrameSource.of(env.observation_space, image_key, env.render_mode)
        self._dict_obs = isinstance(env.observation_space, spaces.Dict)
        self.observation_space = with_lang_space(env.observation_space, self._core.model)
        self._seed = seed
        self._rng = np.random.default_rng(seed)
        self._episode: EpisodeScorer | None = None

    @property
    def instruction(self) -> str | None:
        """The current episode's instruction (None before the first reset)."""
        return None if self._episode is None else self._episode.instruction

    @property
    def reward_stats(self) -> dict[str, RunningMeanStd] | None:
        """The per-instruction running statistics of ``standardize=True`` (else None)."""
        return self._core.shaper.stats

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        if seed is not None:
            self._rng = _prompt_rng(self._seed, seed)
        frame = self._source.frame(obs, self.env.render)
        (features,) = self._core.encode([frame])
        self._episode = self._core.start(
            info.get(self._core.objects_key), self._rng, frame, features
        )
        return self._observation(obs), {**info, "instruction": self._episode.instruction}

    def step(self, action: Any) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        if self._episode is None:
            raise RuntimeError("call reset() before step()")
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        frame = self._source.frame(obs, self.env.render)
        (features,) = self._core.encode([frame])
        reward, vlm, final = self._core.advance(
            self._episode, frame, features, float(env_reward), bool(terminated or truncated)
        )
        info = {**info, "instruction": self._episode.instruction, "vlm_reward": vlm, **final}
        return self._observation(obs), reward, terminated, truncated, info

    def _observation(self, obs: Any) -> dict[str, Any]:
        # a fresh array per step, never shared
        return with_lang(obs, self._episode.embedding.copy(), self._dict_obs)
