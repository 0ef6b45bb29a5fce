"""The envs the MWM loops act in: a lamp env plus the instruction the agent is conditioned on.

Pretraining samples an instruction per episode from a prompt style; finetuning fixes one. The
wrapper only *embeds* the instruction (``lang_embedding``, as the language reward wrappers do);
it scores nothing: the VLM reward is computed once per finished episode by the replay's
relabelling hook (:class:`lamp_agents.replay.VLMRelabeler`), in one batched pass.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

import lamp_envs
from lamp_agents.mwm.config import MWMConfig
from lamp_rewards.models import RewardModel
from lamp_rewards.prompts import PromptSampler
from lamp_rewards.wrappers import LANG_KEY, instruction_embedding, with_lang_space


class InstructionWrapper(gym.Wrapper):
    """Adds the episode's instruction embedding to observations and ``info["instruction"]``.

    ``instruction`` fixes it (finetuning); otherwise each reset samples one from ``prompt_style``
    for the scene's objects (``info["objects"]``), seeded by the reset seed.
    """

    def __init__(
        self,
        env: gym.Env,
        model: RewardModel,
        prompt_style: int = 2,
        instruction: str | None = None,
    ):
        super().__init__(env)
        self.model = model
        self.sampler = None if instruction is not None else PromptSampler(style=prompt_style)
        self.instruction = instruction
        self.observation_space = with_lang_space(env.observation_space, model)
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

    def _observation(self, obs: dict) -> dict:
        return {**obs, LANG_KEY: self.embedding(self.instruction).copy()}


def make_env(
    env_id: str,
    model: RewardModel,
    image_size: int,
    prompt_style: int = 2,
    instruction: str | None = None,
    render: bool = False,
    max_episode_steps: int | None = None,
) -> InstructionWrapper:
    """A lamp env at ``image_size``, instruction-conditioned (see :class:`InstructionWrapper`)."""
    if env_id not in lamp_envs.ENV_IDS:
        raise ValueError(f"unknown env {env_id!r}; lamp envs: {', '.join(lamp_envs.ENV_IDS)}")
    kwargs: dict[str, Any] = {"image_size": image_size}
    if render:
        kwargs["render_mode"] = "rgb_array"
    if max_episode_steps is not None:
        kwargs["max_episode_steps"] = max_episode_steps
    env = gym.make(env_id, **kwargs)
    return InstructionWrapper(env, model, prompt_style=prompt_style, instruction=instruction)


def lamp_spaces(
    config: MWMConfig, lang_dim: int, proprio_dim: int = 10, action_dim: int = 4
) -> tuple[spaces.Dict, spaces.Box]:
    """The observation and action spaces of a language-conditioned lamp env at ``config``'s
    image size: for building an agent without an env (benchmarks, tests, loading weights)."""
    image = spaces.Box(0, 255, (config.image_size, config.image_size, 3), np.uint8)
    observation = spaces.Dict(
        {
            **{key: image for key in config.camera_keys},
            config.state_key: spaces.Box(-2, 2, (proprio_dim,), np.float32),
            config.lang_key: spaces.Box(-np.inf, np.inf, (lang_dim,), np.float32),
        }
    )
    return observation, spaces.Box(-1, 1, (action_dim,), np.float32)


__all__ = ["InstructionWrapper", "lamp_spaces", "make_env"]
