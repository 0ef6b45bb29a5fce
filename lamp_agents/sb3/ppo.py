"""SB3 PPO on pixels as an experiment agent: its config, LAMP pretraining with RND novelty, and
from-scratch or finetuned task training, each evaluated greedily on held-out layouts.

The baseline the package started with, kept for comparison: PPO's conv encoder trains from
pixels, where feature-SAC's encoder is frozen.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv

import lamp_envs
from lamp_agents.common.files import replacing
from lamp_agents.common.settings import SideBySideEvaluation, check_finite, check_positive
from lamp_agents.sb3.evaluation import CURVE_FILE, EvaluationCallback
from lamp_agents.sb3.finetune import finetune, make_instructed_venv
from lamp_agents.sb3.language import LanguageRewardVecWrapper
from lamp_agents.sb3.mix import make_pretrain_venv
from lamp_envs.seeds import EVAL_SEED_BASE, check_run_seed
from lamp_rewards import DEFAULT_PROMPT_STYLE, RewardModel

MODEL_FILE = "model.zip"


@dataclass(frozen=True)
class PPOConfig(SideBySideEvaluation):
    """PPO's sizes and schedule (SB3's defaults but shorter rollouts for small budgets)."""

    n_steps: int = 256
    batch_size: int = 64
    n_epochs: int = 4
    learning_rate: float = 3e-4
    gamma: float = 0.99
    ent_coef: float = 0.0
    image_size: int = 64
    max_episode_steps: int = 150
    eval_episodes: int = 20
    eval_envs: int = 20  # evaluation episodes run side by side (one batch per step)

    def __post_init__(self) -> None:
        """Refuse values SB3 would fail on inside a run (or silently misuse)."""
        check_finite(self)
        check_positive(self, ("n_steps", "batch_size", "n_epochs", "image_size",
                              "max_episode_steps", "eval_episodes", "eval_envs"))  # fmt: skip
        if self.n_steps < 2:  # SB3 asserts n_steps * n_envs > 1 (one env here)
            raise ValueError(f"n_steps must be at least 2, got {self.n_steps}")
        if not self.learning_rate > 0:
            raise ValueError(f"learning_rate must be positive, got {self.learning_rate}")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma}")
        if self.ent_coef < 0:
            raise ValueError(f"ent_coef must be >= 0, got {self.ent_coef}")

    def ppo_kwargs(self) -> dict[str, Any]:
        return {
            "n_steps": self.n_steps,
            "batch_size": self.batch_size,
            "n_epochs": self.n_epochs,
            "learning_rate": self.learning_rate,
            "gamma": self.gamma,
            "ent_coef": self.ent_coef,
        }

    def env_kwargs(self) -> dict[str, Any]:
        return {"image_size": self.image_size, "max_episode_steps": self.max_episode_steps}


PRESETS: dict[str, PPOConfig] = {
    "default": PPOConfig(),
    "tiny": PPOConfig(n_steps=16, batch_size=16, n_epochs=1, image_size=36, eval_episodes=2),
}


def get_config(preset: str = "default", **overrides: Any) -> PPOConfig:
    """A preset with fields replaced; unknown preset or field names raise a ``ValueError``."""
    if preset not in PRESETS:
        raise ValueError(f"unknown PPO preset {preset!r}; choose from {sorted(PRESETS)}")
    try:
        return replace(PRESETS[preset], **overrides)
    except TypeError as error:
        raise ValueError(f"bad PPOConfig field: {error}") from error


def _learn(
    agent: PPO,
    eval_venv: VecEnv,
    config: PPOConfig,
    steps: int,
    folder: Path,
    eval_every: int,
    callbacks: Sequence[BaseCallback],
) -> PPO:
    curve = EvaluationCallback(eval_venv, config.eval_episodes, eval_every, folder / CURVE_FILE, 0)
    try:
        agent.learn(total_timesteps=steps, callback=CallbackList([curve, *callbacks]))
    finally:
        eval_venv.close()  # its pybullet clients: a worker runs many units
    with replacing(folder / MODEL_FILE) as tmp:
        agent.save(tmp)
    return agent


def _task_venv(
    env_id: str, config: PPOConfig, model: RewardModel, seed: int, n_envs: int = 1
) -> VecEnv:
    return make_instructed_venv(
        env_id, model, n_envs=n_envs, seed=seed, env_kwargs=config.env_kwargs()
    )


def pretrain(
    config: PPOConfig, alpha: float, novelty: str, steps: int, folder: Path, model: RewardModel,
    seed: int = 0, prompt_style: int = DEFAULT_PROMPT_STYLE, eval_every: int = 5_000,
    device: str = "cpu", callbacks: Sequence[BaseCallback] = (),
) -> PPO:  # fmt: skip
    """PPO on ``alpha * r_RND + (1 - alpha) * r_LAMP``; evaluations log the pretraining env's
    reach-and-grasp return on unseen scenes."""
    seed = check_run_seed(seed)
    if novelty != "rnd" and alpha > 0:
        raise ValueError(f"PPO's novelty is RND only, got {novelty!r}")
    env_kwargs = {"max_episode_steps": config.max_episode_steps}
    venv = make_pretrain_venv(
        lamp_envs.PRETRAIN_ENV_ID, n_envs=1, alpha=alpha, model=model,
        prompt_style=prompt_style, image_size=config.image_size, seed=seed, env_kwargs=env_kwargs,
    )  # fmt: skip
    eval_venv = make_vec_env(
        lamp_envs.PRETRAIN_ENV_ID, n_envs=config.eval_sub_envs, seed=EVAL_SEED_BASE,
        env_kwargs={"image_size": config.image_size, **env_kwargs},
    )  # fmt: skip
    eval_venv = LanguageRewardVecWrapper(eval_venv, model, prompt_style=prompt_style, seed=seed)
    agent = PPO(
        "MultiInputPolicy", venv, seed=seed, device=device,
        policy_kwargs={"share_features_extractor": False}, **config.ppo_kwargs(),
    )  # fmt: skip
    return _learn(agent, eval_venv, config, steps, folder, eval_every, callbacks)


def train(
    env_id: str, config: PPOConfig, steps: int, folder: Path, model: RewardModel,
    pretrained: Path | None = None, seed: int = 0, eval_every: int = 5_000,
    device: str = "cpu", callbacks: Sequence[BaseCallback] = (),
) -> PPO:  # fmt: skip
    """From scratch (every part trained), or finetuning ``pretrained`` (its ``model.zip``) with
    the critic's body frozen, conditioned on the task's first instruction."""
    seed = check_run_seed(seed)
    eval_venv = _task_venv(env_id, config, model, EVAL_SEED_BASE, config.eval_sub_envs)
    if pretrained is None:
        agent = PPO(
            "MultiInputPolicy", _task_venv(env_id, config, model, seed), seed=seed,
            device=device, policy_kwargs={"share_features_extractor": False},
            **config.ppo_kwargs(),
        )  # fmt: skip
        return _learn(agent, eval_venv, config, steps, folder, eval_every, callbacks)
    curve = EvaluationCallback(eval_venv, config.eval_episodes, eval_every, folder / CURVE_FILE, 0)
    try:
        agent = finetune(
            pretrained / MODEL_FILE, env_id, total_timesteps=steps, probe_critic=True,
            seed=seed, model=model, env_kwargs=config.env_kwargs(), device=device,
            callback=CallbackList([curve, *callbacks]), **config.ppo_kwargs(),
        )  # fmt: skip
    finally:
        eval_venv.close()
    with replacing(folder / MODEL_FILE) as tmp:
        agent.save(tmp)
    return agent


__all__ = ["PRESETS", "PPOConfig", "get_config", "pretrain", "train"]
