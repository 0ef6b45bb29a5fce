"""Stable-Baselines3 building blocks for LAMP: VecEnv wrappers for the RND bonus and the
language reward, the pretraining mix ``alpha * r_RND + (1 - alpha) * r_LAMP``, and finetuning
of a pretrained PPO on a downstream task."""

from lamp_agents.sb3.finetune import (
    check_spaces,
    finetune,
    linear_probe_critic,
    load_for_finetuning,
    make_instructed_venv,
)
from lamp_agents.sb3.language import LanguageRewardVecWrapper
from lamp_agents.sb3.mix import make_pretrain_venv
from lamp_agents.sb3.rnd import RNDRewardWrapper

__all__ = [
    "LanguageRewardVecWrapper",
    "RNDRewardWrapper",
    "check_spaces",
    "finetune",
    "linear_probe_critic",
    "load_for_finetuning",
    "make_instructed_venv",
    "make_pretrain_venv",
]
