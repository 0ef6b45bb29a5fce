"""Conditioning any env on an instruction without scoring it: the one wrapper that adds
``lang_embedding`` for a fixed instruction (finetuning) or a sampled one (pretraining whose VLM
reward is computed elsewhere, e.g. when a replay relabels finished episodes).

It works per env, so vector envs built from it (Gymnasium's, or SB3's ``make_vec_env`` with
``wrapper_class``) carry the embedding in every observation, terminal ones included.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from lamp_rewards.models.base import RewardModel
from lamp_rewards.prompts import DEFAULT_PROMPT_STYLE, PromptSampler
from lamp_rewards.wrappers import instruction_embedding, with_lang, with_lang_space
from lamp_rewards.wrappers.inputs import task_prompts


class InstructionWrapper(gym.Wrapper):
    """Adds the episode's instruction embedding to observations and ``info["instruction"]``.

    ``instruction`` fixes it; otherwise each reset samples one from ``prompt_style`` for the
    scene's objects (``info["objects"]``), seeded by the reset seed; on a downstream task, whose
    scene lists no objects, from the task's own instructions (as the reward wrappers do). The
    observation space gains ``lang_embedding`` as :func:`~lamp_rewards.wrappers.with_lang_space`
    says.
    """

    def __init__(
        self,
        env: gym.Env,
        model: RewardModel,
        instruction: str | None = None,
        prompt_style: int = DEFAULT_PROMPT_STYLE,
    ):
        super().__init__(env)
        if instruction is not None and not instruction.strip():
            raise ValueError("instruction must be a non-empty string")
        self.model = model
        self.sampler = None
        if instruction is None:
            self.sampler = PromptSampler(style=prompt_style, prompts=task_prompts(env, None))
        self.instruction = instruction
        self.observation_space = with_lang_space(env.observation_space, model)
        self._dict_obs = isinstance(env.observation_space, gym.spaces.Dict)
        self._embeddings: dict[str, np.ndarray] = {}
        self._rng = np.random.default_rng()

    def embedding(self, instruction: str) -> np.ndarray:
        """The instruction's text embedding (cached: instructions repeat across episodes)."""
        if instruction not in self._embeddings:
            self._embeddings[instruction] = instruction_embedding(self.model, instruction)
        return self._embeddings[instruction]

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        obs, info = self.env.reset(seed=seed, options=options)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        if self.sampler is not None:
            self.instruction = self.sampler.sample(list(info.get("objects", [])), self._rng)
        return self._observation(obs), {**info, "instruction": self.instruction}

    def step(self, action: Any) -> tuple[dict, float, bool, bool, dict]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        info = {**info, "instruction": self.instruction}
        return self._observation(obs), reward, terminated, truncated, info

    def _observation(self, obs: Any) -> dict:
        return with_lang(obs, self.embedding(self.instruction).copy(), self._dict_obs)


__all__ = ["InstructionWrapper"]
