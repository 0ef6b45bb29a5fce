"""Video-text reward (the LAMP paper's InternVideo baseline), backed by X-CLIP.

The reward of step ``i`` is the cosine between the video embedding of 8 frames spread over the
agent's history so far and the instruction's text embedding:

    r_i = F([s_{i//8}, s_{2i//8}, ..., s_{8i//8}]) . L(x)

:func:`frame_indices` gives the frames: the paper's ``k * i // 8`` for ``k = 1..8`` by default, or
the reference code's ``ceil(linspace(0, i, 8))`` (``sampling="reference"``), which always starts
at the first frame. While the history has fewer than 8 frames both pad the clip by repeating
frames: the paper's rounds down, so the repeats are of earlier frames (``i = 1`` gives
``[0, 0, 0, 0, 0, 0, 0, 1]``), the reference's rounds up, so they are of later ones (``[0, 1, 1,
1, 1, 1, 1, 1]``); ``i = 0`` gives the first frame 8 times. Both end at the current frame and
never look ahead.

X-CLIP, faithfully: the score is X-CLIP's ``logits_per_video`` before the logit scale, computed
as ``XCLIPModel.forward`` does: frames -> cross-frame vision tower -> visual projection ->
multi-frame integration transformer (MIT) = video embedding; text embedding + the video-specific
prompt generator (text cross-attends to the clip's patch tokens) = text embedding; cosine.
So the text side is conditioned on the video, and ``L(x)`` above is that conditioned embedding.

Caching: X-CLIP's vision tower is *not* per-frame. Every layer exchanges "message" tokens across
the clip's 8 frames, so a frame's tower output depends on which frames share its clip. What is
truly per frame, and cached by ``encode_frames``, is the preprocessing and the patch + position
embedding (``[N, (patches + 1) * width]``, about 38k floats a frame for base/32); ``score`` runs
the tower, MIT and prompt generator once per step's clip, batched across steps. A step costs one
8-frame clip: every step samples a new clip, so nothing past the per-frame part is reusable.

Other video-text models (InternVideo's checkpoints, for instance) plug in as another
:class:`VideoTextBackbone`, keyed by the checkpoint's ``model_type`` in :data:`BACKBONES`; one
whose tower is per-frame can cache its full frame embeddings and make :meth:`clip_similarity`
cheap.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Literal

import torch
import torch.nn.functional as F
from transformers import PreTrainedTokenizerBase, XCLIPModel

from lamp_envs.checks import check_choice
from lamp_rewards.models.base import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    RewardModel,
    default_device,
    fast_inference,
)
from lamp_rewards.models.clip_common import (
    ImagePreprocessor,
    embed_text,
    require_checkpoint,
    require_model_dir,
    steps_tensor,
)
from lamp_rewards.models.clip_tokenizer import clip_tokenizer

Sampling = Literal["paper", "reference"]
SAMPLINGS: tuple[str, ...] = ("paper", "reference")
EXPECTED = (
    "a transformers XCLIPModel directory (save_pretrained: config.json + weights, e.g. "
    "microsoft/xclip-base-patch32 saved locally)"
)


def frame_indices(i: int, n: int = 8, sampling: Sampling = "paper") -> list[int]:
    """The ``n`` history frames (indices ``<= i``) whose clip scores step ``i``.

    ``"paper"``: ``[k * i // n for k in 1..n]``. ``"reference"``: ``ceil(linspace(0, i, n))``,
    computed in exact integers (``ceil(k * i / (n - 1))``; equal to numpy's for every ``i``).
    """
    if i < 0:
        raise ValueError(f"step must be >= 0, got {i}")
    if sampling == "paper":
        return [k * i // n for k in range(1, n + 1)]
    if sampling == "reference":
        return [-(-k * i // (n - 1)) for k in range(n)]
    check_choice("sampling", sampling, SAMPLINGS)
    raise AssertionError(f"{sampling!r} is in SAMPLINGS but has no rule")


class VideoTextBackbone(ABC):
    """What the video reward needs of a video-text model, split where caching can cut."""

    num_frames: int  # frames per clip, fixed by the checkpoint
    text_dim: int

    @abstractmethod
    def frame_features(self, pixels: torch.Tensor) -> torch.Tensor:
        """float ``[N, 3, H, W]`` in 0-255 -> the per-frame part of the encoding, ``[N, F]``."""

    @abstractmethod
    def text_embeddings(self, texts: list[str]) -> torch.Tensor:
        """Instructions -> the clip-independent text embeddings ``[N, D]``."""

    @abstractmethod
    def clip_similarity(self, clips: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        """Frame features ``[S, num_frames, F]`` and a text embedding ``[D]`` -> cosines ``[S]``."""


class XCLIPBackbone(VideoTextBackbone):
    """X-CLIP through its own modules, in the order ``XCLIPModel.forward`` applies them."""

    def __init__(
        self,
        model: XCLIPModel,
        tokenizer: PreTrainedTokenizerBase,
        preprocess: ImagePreprocessor,
        device: torch.device,
    ):
        self.model = model.eval().requires_grad_(False).to(device)
        self.tokenizer = tokenizer
        self.preprocess = preprocess
        self.device = device
        vision = model.config.vision_config
        self.num_frames = int(vision.num_frames)
        self.text_dim = int(model.config.projection_dim)
        self.width = int(vision.hidden_size)

    @classmethod
    def from_pretrained(cls, path: Path, device: torch.device) -> XCLIPBackbone:
        model = XCLIPModel.from_pretrained(str(path), local_files_only=True)
        preprocess = ImagePreprocessor.for_checkpoint(
            path, model.config.vision_config.image_size, IMAGENET_MEAN, IMAGENET_STD, device
        )
        return cls(model, clip_tokenizer(path), preprocess, device)

    def frame_features(self, pixels: torch.Tensor) -> torch.Tensor:
        vision = self.model.vision_model
        tokens = vision.pre_layernorm(vision.embeddings(self.preprocess(pixels)))
        return tokens.flatten(1)

    def text_embeddings(self, texts: list[str]) -> torch.Tensor:
        return embed_text(self.model, self.tokenizer, texts, self.device)

    def clip_similarity(self, clips: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        model, vision = self.model, self.model.vision_model
        num_clips, num_frames = clips.shape[:2]
        if num_frames != self.num_frames:
            raise ValueError(f"X-CLIP takes {self.num_frames}-frame clips, got {num_frames}")
        hidden = clips.reshape(num_clips * num_frames, -1, self.width)
        hidden = vision.encoder(inputs_embeds=hidden)[0]  # cross-frame attention inside
        frames = model.visual_projection(vision.post_layernorm(hidden[:, 0]))
        video = model.mit(frames.view(num_clips, num_frames, -1))[1]  # [S, D]
        patches = model.prompts_visual_layernorm(hidden[:, 1:]) @ model.prompts_visual_projection
        patches = patches.view(num_clips, num_frames, -1, video.shape[-1]).mean(dim=1)
        text = text.to(video.dtype).expand(num_clips, 1, -1)
        text = (text + model.prompts_generator(text, patches))[:, 0]
        return (F.normalize(video.float(), dim=-1) * F.normalize(text.float(), dim=-1)).sum(-1)


class VideoRewardModel(RewardModel):
    """Video-text rewards over each step's sampled history clip (see the module docstring)."""

    name = "video"

    def __init__(
        self,
        backbone: VideoTextBackbone,
        device: str | torch.device | None = None,
        bf16: bool | None = None,
        sampling: Sampling = "paper",
        clip_batch_size: int = 8,
    ):
        super().__init__(device, bf16)
        check_choice("sampling", sampling, SAMPLINGS)
        self.backbone = backbone
        self.sampling = sampling
        self.clip_batch_size = clip_batch_size
        self.text_dim = backbone.text_dim

    def _encode_frames(self, pixels: torch.Tensor) -> torch.Tensor:
        return self.backbone.frame_features(pixels)

    def _encode_text(self, texts: list[str]) -> torch.Tensor:
        return self.backbone.text_embeddings(texts)

    def score(
        self, frame_features: torch.Tensor, context: torch.Tensor, steps: Sequence[int]
    ) -> torch.Tensor:
        """One clip per step (``clip_batch_size`` clips a forward), no gradient, bf16 if set."""
        steps = steps_tensor(steps, len(frame_features), frame_features.device).tolist()
        if not steps:
            return torch.zeros(0, device=self.device)
        n = self.backbone.num_frames
        index = torch.tensor(
            [frame_indices(i, n, self.sampling) for i in steps], device=frame_features.device
        )
        context = context.to(self.device)
        with fast_inference(self.device, self.bf16):
            rewards = [
                self.backbone.clip_similarity(frame_features[chunk].to(self.device), context)
                for chunk in index.split(self.clip_batch_size)
            ]
        return torch.cat(rewards).float()


# model_type in a checkpoint's config.json -> backbone loader
BACKBONES: dict[str, Callable[[Path, torch.device], VideoTextBackbone]] = {
    "xclip": XCLIPBackbone.from_pretrained,
}


def load(
    checkpoint: str | Path | None,
    device: str | torch.device | None = None,
    bf16: bool | None = None,
    sampling: Sampling = "paper",
    clip_batch_size: int = 8,
) -> VideoRewardModel:
    """The video reward from a local checkpoint directory (X-CLIP; see :data:`BACKBONES`)."""
    path = require_checkpoint(checkpoint, "video", EXPECTED)
    model_type = require_model_dir(path, list(BACKBONES), "video", EXPECTED)
    device = default_device(device)
    backbone = BACKBONES[model_type](path, device)
    return VideoRewardModel(backbone, device, bf16, sampling, clip_batch_size)
