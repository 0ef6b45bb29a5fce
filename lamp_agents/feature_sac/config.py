"""Hyperparameters of the feature-SAC agent, in one dataclass, and its named presets.

The defaults are SAC's usual ones (Haarnoja et al. 2018; stable-baselines3's, with a larger
batch) on frozen features; ``PRESETS`` only change what a CPU budget needs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from lamp_agents.common.settings import (
    FINETUNE_CRITICS,
    SideBySideEvaluation,
    check_count,
    check_finetune_critic,
    check_finite,
    check_positive,
    preset_config,
)
from lamp_envs.checks import check_choice

NOVELTIES = ("p2e", "rnd")


def check_ent_coef(ent_coef: str | float) -> None:
    """SAC's temperature: a positive number, ``"auto"``, or ``"auto_INIT"`` with a positive
    initial value (SB3's forms, refused here rather than at the agent's first update)."""
    if ent_coef == "auto":
        return
    text = ent_coef[len("auto_") :] if str(ent_coef).startswith("auto_") else ent_coef
    try:
        value = math.nan if isinstance(ent_coef, bool) else float(text)
    except (TypeError, ValueError):
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ValueError(
            "ent_coef must be positive, 'auto' or 'auto_INIT' with INIT > 0 (e.g. auto_0.1), "
            f"got {ent_coef!r}"
        )


@dataclass(frozen=True)
class FeatureSACConfig(SideBySideEvaluation):
    """The agent's sizes and schedule (an experiment's step budgets live elsewhere)."""

    encoder: str = "builtin"  # a lamp_rewards model name: its frame tower gives the features
    encoder_checkpoint: str | None = None
    net_arch: tuple[int, ...] = (256, 256)
    lang_dim: int = 32  # the instruction embedding's learned projection, per network
    learning_rate: float = 3e-4
    buffer_size: int = 300_000
    batch_size: int = 256
    learning_starts: int = 1_000  # random actions before the first update
    gamma: float = 0.97  # against SAC's usual 0.99: chosen on the cup (docs/results/grasping.md)
    tau: float = 0.005
    train_freq: int = 1  # env steps per update round
    gradient_steps: int = 1  # updates per round
    ent_coef: str | float = "auto"
    # Levers for long-horizon (grasping) tasks; the defaults are plain SAC's.
    n_steps: int = 1  # n-step returns (lamp_agents.feature_sac.replay)
    success_fraction: float = 0.0  # share of each batch from the agent's successful episodes
    critic_layer_norm: bool = False  # LayerNorm after each critic hidden layer (RLPD, DroQ)
    critic_dropout: float = 0.0  # dropout before it (DroQ); needs critic_layer_norm
    # CrossQ (Bhatt et al. 2024): BatchNorm after each critic hidden layer, no target network
    # (the next state's values come from the critic itself, in one forward pass with the
    # batch's), and Adam's beta1 0.5 for actor and critics.
    crossq: bool = False
    # Rewards minus the replay's mean reward (lamp_agents.feature_sac.replay; Naik et al. 2024).
    reward_centering: bool = False
    action_repeat: int = 1  # env steps per agent step; budgets count env steps
    n_envs: int = 1
    max_episode_steps: int = 150  # the envs' own episode length
    eval_episodes: int = 20  # greedy episodes on layouts no training episode used
    eval_envs: int = 20  # of those, how many run side by side (one encoder batch per step)
    # Pretraining's novelty term on the features (see lamp_agents.feature_sac.novelty).
    novelty: str = "p2e"  # "p2e" (ensemble disagreement) or "rnd"
    novelty_members: int = 5
    novelty_hidden: tuple[int, ...] = (256, 256)
    alpha: float = 0.9  # r = alpha * r_novelty + (1 - alpha) * r_LAMP
    # An exploration lever for training on a task (from scratch or finetuning): the same novelty
    # model's term added to the task's shaped reward, r = r_task + novelty_bonus * r_novelty.
    # Evaluation episodes score the task's reward alone. 0: plain SAC, no novelty model.
    novelty_bonus: float = 0.0
    # Finetuning: what the pretrained critics become (FINETUNE_CRITICS; the actor is always kept
    # and trained), and how many critic-only updates come before the first actor update. The
    # default is the winner of the side-by-side comparison in docs/results/finetune_protocols.md;
    # "probe" is the paper's.
    finetune_critic: str = "fresh"
    critic_warmup: int = 0
    # An optional mode outside the LAMP protocol (lamp_agents.feature_sac.demonstrations):
    # training from scratch with this many scripted-expert episodes in the replay, the share
    # demo_fraction of every batch drawn from them (RLPD's half). 0: none, the protocol's way.
    demo_episodes: int = 0
    demo_fraction: float = 0.5

    def __post_init__(self) -> None:
        """Refuse values SB3 would take and fail on much later (or silently misuse)."""
        check_finite(self)
        positive = ("lang_dim", "buffer_size", "batch_size", "train_freq", "gradient_steps",
                    "n_envs", "max_episode_steps", "eval_episodes", "eval_envs",
                    "novelty_members", "n_steps", "action_repeat")  # fmt: skip
        check_positive(self, positive)
        for name in ("net_arch", "novelty_hidden"):
            if not getattr(self, name) or min(getattr(self, name)) <= 0:
                raise ValueError(f"{name} must be positive layer widths, got {getattr(self, name)}")
        check_count("learning_starts", self.learning_starts, least=0)
        if self.batch_size > self.buffer_size:
            raise ValueError(f"batch_size {self.batch_size} exceeds buffer_size {self.buffer_size}")
        for name in ("gamma", "tau"):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in (0, 1], got {getattr(self, name)}")
        if not 0.0 <= self.success_fraction <= 1.0:
            raise ValueError(f"success_fraction must be in [0, 1], got {self.success_fraction}")
        if not 0.0 <= self.critic_dropout < 1.0:
            raise ValueError(f"critic_dropout must be in [0, 1), got {self.critic_dropout}")
        if self.critic_dropout > 0 and not self.critic_layer_norm:
            raise ValueError("critic_dropout needs critic_layer_norm=True (DroQ's critic)")
        if self.crossq and self.critic_layer_norm:
            raise ValueError("crossq's critics are batch-normed: drop critic_layer_norm")
        if self.crossq and self.finetune_critic == "probe":
            raise ValueError(
                "finetune_critic=probe freezes the critic bodies, whose batch-norm statistics "
                "crossq keeps updating: use finetune_critic=bodies or fresh"
            )
        if self.max_episode_steps % self.action_repeat:
            raise ValueError(
                f"action_repeat {self.action_repeat} must divide max_episode_steps "
                f"{self.max_episode_steps}"
            )
        if not self.learning_rate > 0:
            raise ValueError(f"learning_rate must be positive, got {self.learning_rate}")
        check_finetune_critic(self.finetune_critic)
        check_count("critic_warmup", self.critic_warmup, least=0)
        check_count("demo_episodes", self.demo_episodes, least=0)
        if not 0.0 < self.demo_fraction < 1.0:
            raise ValueError(f"demo_fraction must be in (0, 1), got {self.demo_fraction}")
        if self.demo_episodes and self.demo_fraction + self.success_fraction > 1.0:
            raise ValueError(
                f"demo_fraction {self.demo_fraction} and success_fraction "
                f"{self.success_fraction} are shares of one batch: their sum must be <= 1"
            )
        if self.demo_episodes and self.reward_centering:
            raise ValueError("reward_centering is not built for demo_episodes (the "
                             "demonstrations' rewards would not be centred)")  # fmt: skip
        check_choice("novelty", self.novelty, NOVELTIES)
        if not 0.0 <= self.alpha <= 1.0:
            raise ValueError(f"alpha must be in [0, 1], got {self.alpha}")
        if self.novelty_bonus < 0:
            raise ValueError(f"novelty_bonus must be >= 0, got {self.novelty_bonus}")
        check_ent_coef(self.ent_coef)

    def sac_kwargs(self) -> dict[str, Any]:
        """The arguments of ``stable_baselines3.SAC`` these fields set, but the network sizes
        (:meth:`policy_kwargs`), which a loaded agent keeps."""
        from lamp_agents.feature_sac.replay import FeatureReplayBuffer

        return {
            "replay_buffer_class": FeatureReplayBuffer,
            "replay_buffer_kwargs": {
                "n_steps": self.n_steps,
                "gamma": self.gamma,
                "success_fraction": self.success_fraction,
                "demo_fraction": self.demo_fraction if self.demo_episodes else 0.0,
                "reward_centering": self.reward_centering,
            },
            "learning_rate": self.learning_rate,
            "buffer_size": self.buffer_size,
            "batch_size": self.batch_size,
            "learning_starts": self.learning_starts,
            "gamma": self.gamma,
            "tau": self.tau,
            "train_freq": self.train_freq,
            "gradient_steps": self.gradient_steps,
            "ent_coef": self.ent_coef,
        }

    def policy_kwargs(self) -> dict[str, Any]:
        """SB3's ``policy_kwargs``: the networks, their input layer, the fused Adam kernel."""
        from lamp_agents.feature_sac.policy import FeatureLanguageExtractor

        return {
            "net_arch": list(self.net_arch),
            "features_extractor_class": FeatureLanguageExtractor,
            "features_extractor_kwargs": {"lang_dim": self.lang_dim},
            "optimizer_kwargs": {"fused": True, **({"betas": (0.5, 0.999)} if self.crossq else {})},
            "critic_layer_norm": self.critic_layer_norm,
            "critic_dropout": self.critic_dropout,
            "crossq": self.crossq,
        }


# The fields that shape the pretrained networks (or what their inputs mean): a finetuning
# loads those networks, so it keeps them as the pretraining set them.
NETWORK_FIELDS = ("encoder", "encoder_checkpoint", "net_arch", "lang_dim", "critic_layer_norm",
                  "critic_dropout", "crossq")  # fmt: skip


PRESETS: dict[str, FeatureSACConfig] = {
    "default": FeatureSACConfig(),
    # Tests and smoke runs: a tiny buffer and network, updates from the 50th step.
    "tiny": FeatureSACConfig(
        net_arch=(32, 32),
        buffer_size=2_000,
        batch_size=32,
        learning_starts=50,
        novelty_members=2,
        novelty_hidden=(32,),
        eval_episodes=2,
    ),
}


def get_config(preset: str = "default", **overrides: Any) -> FeatureSACConfig:
    """A preset with fields replaced; unknown preset or field names raise a ``ValueError``."""
    return preset_config("feature-SAC", PRESETS, preset, **overrides)


__all__ = [
    "FINETUNE_CRITICS", "NETWORK_FIELDS", "NOVELTIES", "PRESETS", "FeatureSACConfig", "get_config",
]  # fmt: skip
