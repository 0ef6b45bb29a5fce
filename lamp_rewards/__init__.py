"""lamp_rewards: language prompt sets and swappable VLM reward wrappers for any Gymnasium env."""

from lamp_rewards.models import MODEL_LOADERS, RewardModel, load_reward_model

__all__ = ["MODEL_LOADERS", "RewardModel", "load_reward_model"]
