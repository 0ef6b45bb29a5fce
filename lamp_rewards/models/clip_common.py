"""What the CLIP-family reward models share: checkpoint checks, image preprocessing, text towers.

CLIP-ZeST and the X-CLIP video reward load transformers checkpoints the same way, preprocess
frames the same way (only the normalisation statistics differ) and embed text through the same
``text_projection(text_model(...).pooler_output)`` path, so all of it lives here once.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import torch
import torch.nn.functional as F
from transformers import PreTrainedModel, PreTrainedTokenizerBase

from lamp_rewards.models.clip_tokenizer import tokenize

CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)
CLIP_STD = (0.26862954, 0.26130258, 0.27577711)
# X-CLIP was trained with ImageNet statistics (mean 123.675, 116.28, 103.53 in 0-255).


def require_checkpoint(checkpoint: str | Path | None, model: str, expected: str) -> Path:
    """``checkpoint`` as an existing path, or an error that says which local file to provide."""
    if checkpoint is None:
        raise ValueError(
            f"reward model {model!r} needs a local checkpoint (nothing is downloaded): {expected}"
        )
    path = Path(checkpoint).expanduser()
    if not path.exists():
        raise FileNotFoundError(
            f"{model} checkpoint {str(path)!r} does not exist; expected {expected}"
        )
    return path


def require_model_dir(path: Path, model_types: Sequence[str], model: str, expected: str) -> str:
    """The ``model_type`` of a ``save_pretrained`` directory, checked against ``model_types``."""
    config_file = path / "config.json"
    if not path.is_dir() or not config_file.is_file():
        raise ValueError(
            f"{str(path)!r} is not a transformers model directory (no config.json); "
            f"{model} expects {expected}"
        )
    model_type = json.loads(config_file.read_text(encoding="utf-8")).get("model_type")
    if model_type not in model_types:
        raise ValueError(
            f"{str(path)!r} holds a {model_type!r} model; {model} expects {expected} "
            f"(model_type {' or '.join(map(repr, model_types))})"
        )
    return model_type


class ImagePreprocessor:
    """CLIP-style preprocessing in torch, batched on the model's device.

    Shortest side to ``resize`` with antialiased bicubic (torch's antialias kernel is PIL's
    bicubic, so up- and down-scaling match OpenAI's PIL pipeline to one grey level), rounded and
    clamped to 0-255 as PIL's uint8 output is, centre crop to ``crop``, then /255 and
    ``(x - mean) / std``. Torch keeps the frames on the device and avoids a PIL round trip per
    frame; it runs in float32 even under autocast.
    """

    def __init__(
        self,
        crop: int,
        mean: Sequence[float],
        std: Sequence[float],
        resize: int | None = None,
        device: torch.device | str = "cpu",
    ):
        self.crop = int(crop)
        self.resize = int(resize or crop)
        self.mean = torch.tensor(mean, dtype=torch.float32, device=device).view(1, 3, 1, 1) * 255
        self.std = torch.tensor(std, dtype=torch.float32, device=device).view(1, 3, 1, 1) * 255

    def output_size(self, height: int, width: int) -> tuple[int, int]:
        """Size after the shortest-side resize (long side truncated, as torchvision does)."""
        if height <= width:
            return self.resize, int(self.resize * width / height)
        return int(self.resize * height / width), self.resize

    def __call__(self, pixels: torch.Tensor) -> torch.Tensor:
        """float ``[N, 3, H, W]`` in 0-255 -> normalised ``[N, 3, crop, crop]`` float32."""
        with torch.autocast(pixels.device.type, enabled=False):
            pixels = pixels.float()
            size = self.output_size(*pixels.shape[-2:])
            if size != tuple(pixels.shape[-2:]):
                pixels = F.interpolate(
                    pixels, size=size, mode="bicubic", align_corners=False, antialias=True
                )
                pixels = pixels.clamp_(0, 255).round_()
            top = int(round((size[0] - self.crop) / 2.0))
            left = int(round((size[1] - self.crop) / 2.0))
            pixels = pixels[..., top : top + self.crop, left : left + self.crop]
            return (pixels - self.mean.to(pixels.device)) / self.std.to(pixels.device)

    @classmethod
    def for_checkpoint(
        cls,
        checkpoint_dir: Path | None,
        image_size: int,
        mean: Sequence[float],
        std: Sequence[float],
        device: torch.device | str = "cpu",
    ) -> ImagePreprocessor:
        """The statistics and resize edge of a directory's ``preprocessor_config.json`` if it has
        one (so a checkpoint is fed as it was trained), else the given defaults."""
        resize = image_size
        config_file = checkpoint_dir / "preprocessor_config.json" if checkpoint_dir else None
        if config_file is not None and config_file.is_file():
            config = json.loads(config_file.read_text(encoding="utf-8"))
            mean = config.get("image_mean", mean)
            std = config.get("image_std", std)
            size = config.get("size", image_size)
            if isinstance(size, dict):
                size = size.get("shortest_edge", size.get("height", image_size))
            resize = int(size)
        return cls(image_size, mean, std, resize=resize, device=device)


def embed_text(
    model: PreTrainedModel,
    tokenizer: PreTrainedTokenizerBase,
    texts: Sequence[str],
    device: torch.device,
) -> torch.Tensor:
    """``text_projection(text_model(ids).pooler_output)`` ``[N, D]`` (not normalised) of a CLIP or
    X-CLIP model; the attribute path is the same in transformers 4 and 5."""
    max_length = model.config.text_config.max_position_embeddings
    input_ids, attention_mask = tokenize(tokenizer, texts, max_length, device)
    pooled = model.text_model(input_ids=input_ids, attention_mask=attention_mask).pooler_output
    return model.text_projection(pooled)


def steps_tensor(steps: Sequence[int], num_frames: int, device: torch.device) -> torch.Tensor:
    """``steps`` as a long tensor, each checked to be a frame the episode already has."""
    index = torch.as_tensor(list(steps), dtype=torch.long, device=device)
    if index.numel() and (int(index.min()) < 0 or int(index.max()) >= num_frames):
        raise IndexError(f"steps must lie in [0, {num_frames}) (frames so far), got {list(steps)}")
    return index
