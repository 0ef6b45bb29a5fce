"""The reward wrappers' inputs: checks, where an env's frames come from, and what its
observation becomes."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from os import PathLike
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import VectorEnv

import lamp_envs
from lamp_envs.checks import check_choice
from lamp_rewards.models.base import RewardModel

REWARD_MODES = ("replace", "add")
LANG_KEY = "lang_embedding"
DEFAULT_IMAGE_KEY = "image_front"
STD_EPS = 1e-8

Prompts = Sequence[str] | str | PathLike | None


# --- input checks -----------------------------------------------------------------------------


def check_reward_mode(reward_mode: str) -> None:
    """``"replace"`` (the reward is the term alone) or ``"add"`` (the env's reward plus it)."""
    check_choice("reward_mode", reward_mode, REWARD_MODES)


def check_finite(values: torch.Tensor | np.ndarray, what: str) -> None:
    """Raise instead of letting a NaN or inf from a model reach the agent or a replay buffer."""
    if isinstance(values, torch.Tensor):
        finite = bool(torch.isfinite(values).all())
    else:
        finite = bool(np.isfinite(values).all())
    if not finite:
        raise FloatingPointError(f"{what} is not finite (contains NaN or inf)")


def instruction_embedding(model: RewardModel, instruction: str) -> np.ndarray:
    """``model``'s text embedding of ``instruction`` as float32 numpy (the ``lang_embedding``
    observation), checked finite."""
    embedding = model.encode_text([instruction])[0]
    check_finite(embedding, f"{model.name}'s text embedding of {instruction!r}")
    return embedding.detach().float().cpu().numpy()


def check_frame(frame: Any, source: str) -> np.ndarray:
    """One uint8 HxWx3 frame, or a clear error naming where it came from."""
    if not isinstance(frame, np.ndarray):
        raise TypeError(f"{source} must be a numpy uint8 [H, W, 3] frame, got {type(frame)}")
    if frame.dtype != np.uint8:
        raise ValueError(f"{source} must be uint8 (0-255), got {frame.dtype}")
    if frame.ndim != 3 or frame.shape[-1] != 3:
        raise ValueError(f"{source} must have shape [H, W, 3], got {frame.shape}")
    return frame


def _as_frames(frames: np.ndarray | Sequence[np.ndarray]) -> np.ndarray:
    """uint8 ``[T, H, W, 3]`` from an array or a list of ``[H, W, 3]`` frames."""
    if not isinstance(frames, np.ndarray):
        if len(frames) == 0:
            raise ValueError("an episode needs at least one frame")
        frames = np.stack([check_frame(f, f"frame {i}") for i, f in enumerate(frames)])
    if frames.ndim != 4 or frames.shape[-1] != 3:
        raise ValueError(f"frames must have shape [T, H, W, 3], got {frames.shape}")
    if frames.dtype != np.uint8:
        raise ValueError(f"frames must be uint8 (0-255), got {frames.dtype}")
    return frames


def _is_image_space(space: spaces.Space) -> bool:
    return (
        isinstance(space, spaces.Box)
        and space.dtype == np.uint8
        and len(space.shape) == 3
        and space.shape[-1] == 3
    )


# --- where frames come from and what the observation becomes ----------------------------------


@dataclass(frozen=True)
class FrameSource:
    """Where an env's frames are: a Dict observation's key, the observation itself, or render()."""

    kind: str  # "key", "observation" or "render"
    key: str | None = None

    @classmethod
    def of(
        cls,
        space: spaces.Space,
        image_key: str | None,
        render_mode: str | None,
        allow_render: bool = True,
    ) -> FrameSource:
        if isinstance(space, spaces.Dict):
            if LANG_KEY in space.spaces:
                raise ValueError(f"the observation already has a {LANG_KEY!r} key")
            if image_key is not None:
                if image_key not in space.spaces:
                    raise KeyError(f"image_key {image_key!r} not in {list(space.spaces)}")
                if not _is_image_space(space[image_key]):
                    raise ValueError(
                        f"observation {image_key!r} must be a uint8 HxWx3 Box, got "
                        f"{space[image_key]}"
                    )
                return cls("key", image_key)
            images = [k for k, s in space.spaces.items() if _is_image_space(s)]
            if DEFAULT_IMAGE_KEY in images:
                return cls("key", DEFAULT_IMAGE_KEY)
            if len(images) == 1:
                return cls("key", images[0])
            if len(images) > 1:
                raise ValueError(f"several image keys {images}: choose one with image_key=")
        elif image_key is not None:
            raise ValueError(f"image_key={image_key!r} needs a Dict observation space, got {space}")
        elif _is_image_space(space):
            return cls("observation")
        if not allow_render:
            raise ValueError(f"the observation space {space} has no uint8 HxWx3 image key")
        if render_mode != "rgb_array":
            raise ValueError(
                f"the observation space {space} has no uint8 HxWx3 image and the env does not "
                f"render frames (render_mode={render_mode!r}): make the env with "
                "render_mode='rgb_array' or give it image observations"
            )
        return cls("render")

    def frame(self, observation: Any, render: Callable[[], Any]) -> np.ndarray:
        if self.kind == "key":
            return check_frame(observation[self.key], f"observation[{self.key!r}]")
        if self.kind == "observation":
            return check_frame(observation, "the observation")
        return check_frame(render(), "env.render()")


def with_lang_space(space: spaces.Space, model: RewardModel) -> spaces.Dict:
    """A Dict space gains ``lang_embedding`` (``model``'s size and bounds); any other is nested
    as ``observation``."""
    bound = model.text_bound
    lang = spaces.Box(-bound, bound, (int(model.text_dim),), np.float32)
    if isinstance(space, spaces.Dict):
        return spaces.Dict({**space.spaces, LANG_KEY: lang})
    return spaces.Dict({"observation": space, LANG_KEY: lang})


def with_lang(obs: Any, embedding: np.ndarray, dict_obs: bool) -> dict[str, Any]:
    """An observation (or a batch, with ``embedding`` ``[n, D]``) in :func:`with_lang_space`'s
    layout: a Dict observation gains ``lang_embedding``, any other is nested as
    ``observation``."""
    if dict_obs:
        return {**obs, LANG_KEY: embedding}
    return {"observation": obs, LANG_KEY: embedding}


def task_prompts(env: gym.Env | VectorEnv, prompts: Prompts) -> Prompts:
    """``prompts``, or on a lamp downstream task given none, the task's own instructions: task
    envs report no ``info["objects"]`` for the paper's prompt styles to describe."""
    if prompts is None and (env_id := _env_id(env)) in lamp_envs.TASK_ENV_IDS:
        return lamp_envs.instructions(env_id)
    return prompts


def _env_id(env: gym.Env | VectorEnv) -> str | None:
    """The id ``env`` was made with; for a vector env built from its sub-envs (no spec of its
    own), theirs where they share one."""
    spec = getattr(env, "spec", None)
    if spec is None and isinstance(env, VectorEnv):
        ids = {s.id for s in env.get_attr("spec") if s is not None}
        return ids.pop() if len(ids) == 1 else None
    return None if spec is None else spec.id


def _prompt_rng(wrapper_seed: int | None, reset_seed: int) -> np.random.Generator:
    """The instruction stream of an env reset with ``reset_seed``: reproducible per reset seed
    (as Gymnasium's reset determinism asks), and distinct across wrapper seeds."""
    entropy = reset_seed if wrapper_seed is None else [wrapper_seed, reset_seed]
    return np.random.default_rng(entropy)
