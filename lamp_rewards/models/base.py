"""The one interface every reward model implements: encode frames, encode text, score.

A reward model turns an episode's frames and an instruction into one reward per frame. The
wrappers and relabelling code only ever call this interface, so models are swappable:

- :meth:`RewardModel.encode_frames`: uint8 frames ``[N, H, W, 3]`` -> per-frame features
  ``[N, F]`` (batched, no gradient, channels-last, bf16 autocast where the device has native
  bf16: :mod:`lamp_rewards.models.precision`).
- :meth:`RewardModel.encode_text`: instructions -> text embeddings ``[N, D]`` (cached per string).
- :meth:`RewardModel.instruction_context`: what :meth:`score` needs of an instruction (the text
  embedding; CLIP-ZeST's difference to the inverted instruction).
- :meth:`RewardModel.score`: one episode's frame features so far and an instruction context ->
  the rewards of the requested steps (reward ``i`` depends on frames ``0..i`` only).
- :meth:`RewardModel.score_episode`: the whole-episode convenience built on the three above.

Per-step use caches the frame features of the episode as they arrive and the instruction
context, so each step costs one image encoding (batched across sub-envs) and a small head.
"""

from __future__ import annotations

import contextlib
import math
from abc import ABC, abstractmethod
from collections.abc import Iterator, Sequence

import numpy as np
import torch

from lamp_rewards.models.precision import bf16_pays

# ImageNet normalisation (R3M's ResNets, X-CLIP), per RGB channel of pixels in 0-1.
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def default_device(device: str | torch.device | None = None) -> torch.device:
    """``device`` if given, else the GPU when there is one, else the CPU."""
    if device is not None:
        return torch.device(device)
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


@contextlib.contextmanager
def fast_inference(device: torch.device, bf16: bool = True) -> Iterator[None]:
    """No gradient, and bf16 autocast if ``bf16``."""
    with torch.inference_mode():
        if bf16:
            with torch.autocast(device.type, dtype=torch.bfloat16):
                yield
        else:
            yield


def frames_to_tensor(frames: np.ndarray, device: torch.device) -> torch.Tensor:
    """uint8 ``[N, H, W, 3]`` (or one ``[H, W, 3]`` frame) -> float ``[N, 3, H, W]`` in 0-255,
    channels-last in memory (faster convolutions on the CPU)."""
    array = np.asarray(frames)
    if array.ndim == 3:
        array = array[None]
    if array.ndim != 4 or array.shape[-1] != 3:
        raise ValueError(f"frames must be uint8 [N, H, W, 3], got shape {array.shape}")
    if array.dtype != np.uint8:
        raise ValueError(f"frames must be uint8 (0-255), got {array.dtype}")
    if not len(array):
        raise ValueError("frames is empty: give at least one frame")
    tensor = torch.from_numpy(np.ascontiguousarray(array)).to(device)
    return tensor.permute(0, 3, 1, 2).float().contiguous(memory_format=torch.channels_last)


def first_and_step_features(
    frame_features: torch.Tensor,
    context: torch.Tensor,
    steps: Sequence[int],
    feature_dim: int,
    text_dim: int,
    device: torch.device,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """For R3M-form rewards G(F(o_1), F(o_i), L(x)): the checked first frame's features
    ``[1, F]``, the features of ``steps`` ``[S, F]`` and the context ``[D]``, on ``device``."""
    if frame_features.ndim != 2 or frame_features.shape[1] != feature_dim:
        raise ValueError(
            f"frame_features must be [T, {feature_dim}], got {tuple(frame_features.shape)}"
        )
    if context.shape != (text_dim,):
        raise ValueError(f"context must be [{text_dim}], got {tuple(context.shape)}")
    features = frame_features.to(device)
    index = torch.as_tensor(list(steps), dtype=torch.long, device=device)
    return features[:1], features[index], context.to(device)


class RewardModel(ABC):
    """A frozen vision-language model that scores frames against an instruction."""

    name: str
    text_dim: int  # size of encode_text's embeddings (the agent's ``lang_embedding``)
    text_bound: float = math.inf  # |entry| <= this for every embedding (1 for unit vectors)

    def __init__(self, device: str | torch.device | None = None, bf16: bool | None = None):
        self.device = default_device(device)
        self.bf16 = bf16_pays(self.device) if bf16 is None else bf16  # None: where it pays
        self._text_cache: dict[str, torch.Tensor] = {}

    def __deepcopy__(self, memo: dict) -> RewardModel:
        """Frozen models are shared, never copied (wrappers' specs deep-copy their arguments)."""
        return self

    # --- what each model implements -----------------------------------------------------------

    @abstractmethod
    def _encode_frames(self, pixels: torch.Tensor) -> torch.Tensor:
        """float ``[N, 3, H, W]`` in 0-255 on ``self.device`` -> features ``[N, F]``."""

    @abstractmethod
    def _encode_text(self, texts: list[str]) -> torch.Tensor:
        """Instructions -> embeddings ``[N, D]`` (each encoded as the model prescribes)."""

    @abstractmethod
    def score(
        self, frame_features: torch.Tensor, context: torch.Tensor, steps: Sequence[int]
    ) -> torch.Tensor:
        """Rewards ``[len(steps)]`` of an episode whose frame features so far are ``[T, F]``."""

    # --- shared behaviour ---------------------------------------------------------------------

    def encode_frames(self, frames: np.ndarray, batch_size: int = 64) -> torch.Tensor:
        """Features ``[N, F]`` (float32) of uint8 frames ``[N, H, W, 3]``, in batches."""
        if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
            raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")
        pixels = frames_to_tensor(frames, self.device)
        with fast_inference(self.device, self.bf16):
            chunks = [
                self._encode_frames(pixels[i : i + batch_size])
                for i in range(0, len(pixels), batch_size)
            ]
        return torch.cat(chunks).float()

    def encode_text(self, texts: Sequence[str]) -> torch.Tensor:
        """Embeddings ``[N, D]`` (float32) of instructions, each computed once and cached."""
        if isinstance(texts, str):
            raise TypeError("encode_text takes a list of strings, not one string")
        missing = [t for t in dict.fromkeys(texts) if t not in self._text_cache]
        if missing:
            with fast_inference(self.device, self.bf16):
                embeddings = self._encode_text(missing).float()
            self._text_cache.update(zip(missing, embeddings, strict=True))
        return torch.stack([self._text_cache[t] for t in texts])

    def instruction_context(self, instruction: str, **kwargs) -> torch.Tensor:
        """What :meth:`score` needs of an instruction; by default its text embedding."""
        if kwargs:
            raise TypeError(f"{self.name} takes no instruction options, got {sorted(kwargs)}")
        return self.encode_text([instruction])[0]

    def score_episode(self, frames: np.ndarray, instruction: str, **kwargs) -> np.ndarray:
        """Rewards ``[T]`` (float32) of a whole episode's frames ``[T, H, W, 3]``, in one pass."""
        features = self.encode_frames(frames)
        context = self.instruction_context(instruction, **kwargs)
        with fast_inference(self.device, self.bf16):
            rewards = self.score(features, context, range(len(features)))
        return rewards.float().cpu().numpy().astype(np.float32)
