"""SB3 PPO on pixels (``--agent ppo``): its config, LAMP pretraining with RND novelty, and
from-scratch or finetuned task training, each evaluated greedily on held-out layouts; its runs
keep the run contract (:mod:`lamp_agents.common.runs`, :mod:`lamp_agents.sb3.runs`).

The baseline the package started with, kept for comparison: PPO's conv encoder trains from
pixels, where feature-SAC's encoder is frozen.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv

import lamp_envs
from lamp_agents.common.runs import (
    EVAL_EVERY,
    OpenRun,
    RunResult,
    check_pretrain_env,
    check_pretrained,
    check_task,
    reward_settings,
    run_once,
    run_record,
)
from lamp_agents.common.settings import (
    SideBySideEvaluation,
    check_finetune_critic,
    check_finite,
    check_positive,
    finetuning_config,
    preset_config,
)
from lamp_agents.sb3.finetune import load_for_finetuning, make_instructed_venv
from lamp_agents.sb3.language import LanguageRewardVecWrapper
from lamp_agents.sb3.mix import make_pretrain_venv
from lamp_agents.sb3.runs import MODEL_FILE, learn
from lamp_envs.seeds import EVAL_SEED_BASE
from lamp_rewards import DEFAULT_PROMPT_STYLE, RewardModel, load_reward_model

AGENT = "ppo"
DEFAULT_PRESET = "default"


# The field that shapes the pretrained networks (the CNN's input): a finetuning keeps it.
NETWORK_FIELDS = ("image_size",)


@dataclass(frozen=True)
class PPOConfig(SideBySideEvaluation):
    """PPO's sizes and schedule (SB3's defaults but shorter rollouts for small budgets)."""

    n_steps: int = 256
    batch_size: int = 64
    n_epochs: int = 4
    learning_rate: float = 3e-4
    gamma: float = 0.99
    ent_coef: float = 0.0
    alpha: float = 0.9  # pretraining: r = alpha * r_RND + (1 - alpha) * r_LAMP
    image_size: int = 64
    max_episode_steps: int = 150
    eval_episodes: int = 20
    eval_envs: int = 20  # evaluation episodes run side by side (one batch per step)
    # Finetuning: what the pretrained value function becomes (feature-SAC's FINETUNE_CRITICS,
    # lamp_agents.sb3.finetune); the actor is always kept and trained.
    finetune_critic: str = "probe"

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
        if not 0.0 <= self.alpha <= 1.0:
            raise ValueError(f"alpha must be in [0, 1], got {self.alpha}")
        if self.ent_coef < 0:
            raise ValueError(f"ent_coef must be >= 0, got {self.ent_coef}")
        check_finetune_critic(self.finetune_critic)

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


def get_config(preset: str = DEFAULT_PRESET, **overrides: Any) -> PPOConfig:
    """A preset with fields replaced; unknown preset or field names raise a ``ValueError``."""
    return preset_config("PPO", PRESETS, preset, **overrides)


def _task_venv(
    env_id: str, config: PPOConfig, model: RewardModel, seed: int, n_envs: int = 1,
    instruction: str | None = None,
) -> VecEnv:  # fmt: skip
    return make_instructed_venv(
        env_id, model, instruction, n_envs=n_envs, seed=seed, env_kwargs=config.env_kwargs()
    )


def _new_agent(config: PPOConfig, venv: VecEnv, seed: int, device: str) -> PPO:
    return PPO(
        "MultiInputPolicy", venv, seed=seed, device=device,
        policy_kwargs={"share_features_extractor": False}, **config.ppo_kwargs(),
    )  # fmt: skip


def _record(kind: str, config: PPOConfig, **settings: Any) -> dict[str, Any]:
    return run_record(AGENT, kind, config, PRESETS, **settings)


def train_from_scratch(
    env_id: str,
    logdir: str | Path,
    steps: int,
    config: PPOConfig | None = None,
    *,
    seed: int = 0,
    reward_model: str = "builtin",
    reward_checkpoint: str | None = None,
    eval_every: int = EVAL_EVERY,
    device: str = "cpu",
    progress: bool = True,
    report: Callable[[int], object] | None = None,
) -> RunResult:
    """Every part trained on ``env_id``'s shaped reward, conditioned on the task's first
    instruction (embedded by ``reward_model``)."""
    check_task(env_id)
    config = get_config() if config is None else config
    record = _record("scratch", config, env_id=env_id, steps=steps, eval_every=eval_every,
                     seed=seed, device=device, reward_model=reward_model,
                     reward_checkpoint=reward_checkpoint)  # fmt: skip

    def start(run: OpenRun) -> RunResult:
        model = load_reward_model(reward_model, reward_checkpoint, device=device)
        eval_venv = _task_venv(env_id, config, model, EVAL_SEED_BASE, config.eval_sub_envs)
        agent = _new_agent(config, _task_venv(env_id, config, model, seed), seed, device)
        return learn(agent, run, eval_venv, config.eval_episodes, steps, eval_every,
                     progress=progress, report=report)  # fmt: skip

    return run_once(logdir, record, start)


def pretrain(
    env_id: str,
    logdir: str | Path,
    steps: int,
    config: PPOConfig | None = None,
    *,
    seed: int = 0,
    prompt_style: int = DEFAULT_PROMPT_STYLE,
    reward_model: str = "builtin",
    reward_checkpoint: str | None = None,
    eval_every: int = EVAL_EVERY,
    device: str = "cpu",
    progress: bool = True,
    report: Callable[[int], object] | None = None,
) -> RunResult:
    """PPO on ``LampPretrain-v0``'s ``alpha * r_RND + (1 - alpha) * r_LAMP`` (the only
    ``env_id`` it takes); evaluations log its reach-and-grasp return on unseen scenes."""
    check_pretrain_env(env_id, "PPO")
    config = get_config() if config is None else config
    record = _record("pretrain", config, env_id=env_id, steps=steps, eval_every=eval_every,
                     seed=seed, device=device, prompt_style=prompt_style,
                     reward_model=reward_model, reward_checkpoint=reward_checkpoint)  # fmt: skip

    def start(run: OpenRun) -> RunResult:
        model = load_reward_model(reward_model, reward_checkpoint, device=device)
        env_kwargs = {"max_episode_steps": config.max_episode_steps}
        venv = make_pretrain_venv(
            env_id, n_envs=1, alpha=config.alpha, model=model, prompt_style=prompt_style,
            image_size=config.image_size, seed=seed, env_kwargs=env_kwargs,
        )  # fmt: skip
        eval_venv = make_vec_env(
            env_id, n_envs=config.eval_sub_envs, seed=EVAL_SEED_BASE,
            env_kwargs={"image_size": config.image_size, **env_kwargs},
        )  # fmt: skip
        eval_venv = LanguageRewardVecWrapper(eval_venv, model, prompt_style=prompt_style, seed=seed)
        agent = _new_agent(config, venv, seed, device)
        return learn(agent, run, eval_venv, config.eval_episodes, steps, eval_every,
                     progress=progress, report=report)  # fmt: skip

    return run_once(logdir, record, start)


def read_run(logdir: str | Path) -> dict[str, Any]:
    """A PPO logdir's saved settings, with its config as a :class:`PPOConfig`."""
    saved = check_pretrained(logdir, AGENT)
    return saved | {"config": get_config("default", **saved["config"])}


def finetune(
    env_id: str,
    logdir: str | Path,
    steps: int,
    pretrained: str | Path,
    *,
    seed: int = 0,
    instruction: str | None = None,
    tune_instruction: int = 0,
    eval_every: int = EVAL_EVERY,
    device: str = "cpu",
    progress: bool = True,
    report: Callable[[int], object] | None = None,
    **overrides: Any,
) -> RunResult:
    """A pretrained PPO (its logdir) on ``env_id``'s shaped reward, its critic as the config's
    ``finetune_critic`` names (default ``"probe"``: the body frozen under a fresh value head,
    :func:`~lamp_agents.sb3.finetune.start_critic`), conditioned on one instruction (the task's
    first, or the one given) embedded by the pretraining's language model; ``overrides``
    replace config fields."""
    check_task(env_id)
    if tune_instruction:
        raise ValueError("tune_instruction is not built for the PPO agent: give --instruction")
    saved = read_run(pretrained)
    config = finetuning_config(saved["config"], overrides, NETWORK_FIELDS)
    instruction = instruction or lamp_envs.instructions(env_id)[0]
    settings = reward_settings(saved)
    record = _record("finetune", config, env_id=env_id, steps=steps, eval_every=eval_every,
                     seed=seed, device=device, pretrained=str(pretrained),
                     instruction=instruction, tune_instruction=tune_instruction,
                     **settings)  # fmt: skip

    def start(run: OpenRun) -> RunResult:
        model = load_reward_model(*settings.values(), device=device)
        venv = _task_venv(env_id, config, model, seed, instruction=instruction)
        agent = load_for_finetuning(Path(pretrained) / MODEL_FILE, venv, config.finetune_critic,
                                    device, **config.ppo_kwargs())  # fmt: skip
        agent.set_random_seed(seed)
        eval_venv = _task_venv(env_id, config, model, EVAL_SEED_BASE, config.eval_sub_envs,
                               instruction)  # fmt: skip
        return learn(agent, run, eval_venv, config.eval_episodes, steps, eval_every,
                     progress=progress, report=report)  # fmt: skip

    return run_once(logdir, record, start)


def with_novelty(config: PPOConfig, alpha: float, novelty: str) -> PPOConfig:
    """``config`` pretraining on ``alpha * r_RND + (1 - alpha) * r_LAMP``: RND is PPO's only
    novelty, so it stands for the one ``novelty`` names (an experiment's arm)."""
    return replace(config, alpha=alpha)


__all__ = [
    "AGENT",
    "DEFAULT_PRESET",
    "PRESETS",
    "PPOConfig",
    "finetune",
    "get_config",
    "pretrain",
    "read_run",
    "train_from_scratch",
    "with_novelty",
]
