"""Language reward wrappers: a frozen vision-language model's score of the agent's frames as reward.

LAMP pretrains an agent on rewards that a frozen VLM gives its camera frames for a sampled
instruction. These wrappers add that to any Gymnasium env with pixels, for any
:class:`~lamp_rewards.models.base.RewardModel`:

- :class:`LanguageRewardWrapper` wraps one env. Frames come from a Dict observation's image key
  (``image_front`` if present, else the only uint8 HxWx3 Box), an image Box observation, or,
  when the observation has no image, ``env.render()`` (the env must use
  ``render_mode="rgb_array"``).
- :class:`VectorLanguageRewardWrapper` wraps a vector env with Dict image observations: one model
  for all sub-envs and one batched image encoding per step.
- :func:`relabel_episode` scores a stored episode in one batched pass (replay-buffer relabelling).

Each reset samples an instruction with a :class:`~lamp_rewards.prompts.PromptSampler` (from the
class names in ``info["objects"]`` when the env reports them) and adds its text embedding to the
observation as ``lang_embedding`` (float32 ``[model.text_dim]``), so the agent knows what it is
rewarded for; the text itself goes in ``info["instruction"]``, keeping observations to numeric
Boxes as Stable-Baselines3 requires. A Dict observation space gains the ``lang_embedding`` key; any
other observation becomes ``Dict(observation=<original>, lang_embedding=...)``.

The per-step reward of step ``t`` (whose new frame is frame ``t``; frame 0 is the reset frame) is
``model.score(features[0..t], context, [t])``, with the features of earlier frames and the
instruction's context cached, so a step costs one image encoding and a small head, and equals
``model.score_episode(frames, instruction)[t]`` of the same frames. A model output that is NaN or
infinite raises :class:`FloatingPointError` rather than reaching the agent.

    inputs.py    input checks, frame sources, the observation with ``lang_embedding``
    scoring.py   the scoring core: reward arithmetic, per-episode state, one env's reward
    single.py    LanguageRewardWrapper
    vector.py    VectorLanguageRewardWrapper
    relabel.py   relabel_episode
"""

from lamp_rewards.wrappers.inputs import (
    LANG_KEY,
    REWARD_MODES,
    FrameSource,
    Prompts,
    check_frame,
    check_reward_mode,
    instruction_embedding,
    with_lang,
    with_lang_space,
)
from lamp_rewards.wrappers.relabel import relabel_episode
from lamp_rewards.wrappers.scoring import EpisodeScorer, LanguageReward
from lamp_rewards.wrappers.single import LanguageRewardWrapper
from lamp_rewards.wrappers.vector import VectorLanguageRewardWrapper

__all__ = [
    "LANG_KEY",
    "REWARD_MODES",
    "EpisodeScorer",
    "FrameSource",
    "LanguageReward",
    "LanguageRewardWrapper",
    "Prompts",
    "VectorLanguageRewardWrapper",
    "check_frame",
    "check_reward_mode",
    "instruction_embedding",
    "relabel_episode",
    "with_lang",
    "with_lang_space",
]
