"""The envs the MWM loops act in: a lamp env plus the instruction the agent is conditioned on.

Pretraining samples an instruction per episode from a prompt style; finetuning fixes one.
:class:`lamp_rewards.InstructionWrapper` only *embeds* the instruction (``lang_embedding``, as
the language reward wrappers do); it scores nothing: the VLM reward is computed once per
finished episode by the replay's relabelling hook (:class:`lamp_agents.mwm.replay.VLMRelabeler`),
in one batched pass.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

import lamp_envs
from lamp_agents.mwm.config import MWMConfig
from lamp_envs.checks import check_choice
from lamp_rewards import DEFAULT_PROMPT_STYLE, InstructionWrapper, RewardModel


def make_env(
    env_id: str,
    model: RewardModel,
    config: MWMConfig,
    prompt_style: int = DEFAULT_PROMPT_STYLE,
    instruction: str | None = None,
    render: bool = False,
) -> InstructionWrapper:
    """A lamp env at ``config``'s image size and episode length, instruction-conditioned (see
    :class:`InstructionWrapper`)."""
    check_choice("env", env_id, lamp_envs.ENV_IDS)
    kwargs: dict[str, Any] = {"image_size": config.image_size,
                              "max_episode_steps": config.max_episode_steps}  # fmt: skip
    if render:
        kwargs["render_mode"] = "rgb_array"
    env = gym.make(env_id, **kwargs)
    return InstructionWrapper(env, model, instruction=instruction, prompt_style=prompt_style)


def make_eval_envs(
    env_id: str, model: RewardModel, config: MWMConfig, **instruction: Any
) -> list[InstructionWrapper]:
    """``config.eval_sub_envs`` envs for side-by-side evaluation; the first renders the GIF.
    ``instruction`` is :func:`make_env`'s ``prompt_style`` or ``instruction``."""
    return [
        make_env(env_id, model, config, render=index == 0, **instruction)
        for index in range(config.eval_sub_envs)
    ]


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


__all__ = ["lamp_spaces", "make_env", "make_eval_envs"]
