"""lamp_rewards: language prompt sets and swappable VLM reward wrappers for any Gymnasium env."""

from lamp_rewards.models import MODEL_LOADERS, RewardModel, load_reward_model
from lamp_rewards.wrappers import (
    LANG_KEY,
    LanguageRewardWrapper,
    VectorLanguageRewardWrapper,
    relabel_episode,
)

__all__ = [
    "LANG_KEY",
    "MODEL_LOADERS",
    "LanguageRewardWrapper",
    "RewardModel",
    "VectorLanguageRewardWrapper",
    "load_reward_model",
    "relabel_episode",
]
