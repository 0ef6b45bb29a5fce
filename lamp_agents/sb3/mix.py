"""LAMP's pretraining reward: a mix of RND novelty and the VLM's language reward.

    r_t = alpha * r_RND(o_{t+1}) + (1 - alpha) * r_LAMP(o_0..o_{t+1}, instruction)

with ``alpha = 0.9`` as in the paper. The venv is a stack of two wrappers, so each term stays
inspectable in the infos (``vlm_reward``: raw LAMP score, ``rnd_bonus``: raw RND bonus):

    LampPretrain-v0 (reward 0)
      -> LanguageRewardVecWrapper(reward_mode="replace", scale=1 - alpha)   r = (1-a) * r_LAMP
      -> RNDRewardWrapper(reward_mode="add", scale=alpha)                   r += a * r_RND
"""

from __future__ import annotations

from typing import Any

from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

import lamp_envs
from lamp_agents.common.settings import check_count
from lamp_agents.sb3.language import LanguageRewardVecWrapper
from lamp_agents.sb3.rnd import RNDRewardWrapper
from lamp_rewards import DEFAULT_PROMPT_STYLE, RewardModel


def make_pretrain_venv(
    env_id: str = lamp_envs.PRETRAIN_ENV_ID,
    n_envs: int = 2,
    alpha: float = 0.9,
    model: RewardModel | None = None,
    prompt_style: int | None = DEFAULT_PROMPT_STYLE,
    image_size: int = 64,
    seed: int = 0,
    vec_env_cls: type[VecEnv] = DummyVecEnv,
    env_kwargs: dict[str, Any] | None = None,
    language_kwargs: dict[str, Any] | None = None,
    rnd_kwargs: dict[str, Any] | None = None,
) -> RNDRewardWrapper:
    """The pretraining VecEnv whose reward is ``alpha * r_RND + (1 - alpha) * r_LAMP``.

    ``language_kwargs`` go to :class:`LanguageRewardVecWrapper` (e.g. ``prompts``,
    ``standardize``), ``rnd_kwargs`` to :class:`RNDRewardWrapper` (e.g. ``learning_rate``);
    RND's Nature-CNN needs ``image_size >= 36``.
    """
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"alpha must be in [0, 1], got {alpha}")
    check_count("n_envs", n_envs)
    venv = make_vec_env(
        env_id,
        n_envs=n_envs,
        seed=seed,
        vec_env_cls=vec_env_cls,
        env_kwargs={"image_size": image_size, **(env_kwargs or {})},
    )
    venv = LanguageRewardVecWrapper(
        venv,
        model=model,
        prompt_style=prompt_style,
        reward_mode="replace",
        scale=1.0 - alpha,
        seed=seed,
        **(language_kwargs or {}),
    )
    return RNDRewardWrapper(venv, reward_mode="add", scale=alpha, seed=seed, **(rnd_kwargs or {}))


__all__ = ["make_pretrain_venv"]
