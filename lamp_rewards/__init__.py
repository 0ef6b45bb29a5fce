"""lamp_rewards: language prompt sets and swappable VLM reward wrappers for any Gymnasium env.

What agents build on is exported here (and only here): the reward models, the reward wrappers,
the one wrapper that conditions an env on an instruction, the per-episode scoring core the SB3
wrapper reuses, and the observation key and spaces of the instruction embedding.
"""

from lamp_rewards.instruction import InstructionWrapper
from lamp_rewards.models import MODEL_LOADERS, RewardModel, load_reward_model
from lamp_rewards.models.precision import bf16_pays, describe_bf16
from lamp_rewards.prompts import DEFAULT_PROMPT_STYLE, PROMPT_STYLES, PromptSampler
from lamp_rewards.running_stats import RunningMeanStd
from lamp_rewards.wrappers import (
    LANG_KEY,
    REWARD_MODES,
    EpisodeScorer,
    FrameSource,
    LanguageReward,
    LanguageRewardWrapper,
    Prompts,
    VectorLanguageRewardWrapper,
    check_frame,
    check_reward_mode,
    instruction_embedding,
    relabel_episode,
    with_lang,
    with_lang_space,
)

__all__ = [
    "DEFAULT_PROMPT_STYLE",
    "LANG_KEY",
    "MODEL_LOADERS",
    "PROMPT_STYLES",
    "REWARD_MODES",
    "EpisodeScorer",
    "FrameSource",
    "InstructionWrapper",
    "LanguageReward",
    "LanguageRewardWrapper",
    "PromptSampler",
    "Prompts",
    "RewardModel",
    "RunningMeanStd",
    "VectorLanguageRewardWrapper",
    "bf16_pays",
    "check_frame",
    "check_reward_mode",
    "describe_bf16",
    "instruction_embedding",
    "load_reward_model",
    "relabel_episode",
    "with_lang",
    "with_lang_space",
]
