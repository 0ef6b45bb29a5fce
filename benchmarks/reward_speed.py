"""Reward-model frames/s: the naive path against the package's path, measured in the same run.

    python benchmarks/reward_speed.py [--frames 32] [--models r3m18 r3m50 clip xclip]

Full-size models with random weights (nothing is downloaded): R3M ResNet-18 at 224x224 and
ResNet-50 at 128x128 (with DistilBERT-base and the 1024-wide head), CLIP ViT-B/32 (CLIP-ZeST)
and X-CLIP base/32 (the video reward) at 224x224.

- naive: one frame at a time, fp32 (the package's own fp32 path, unbatched) — for the video
  reward, every step encodes its 8-frame clip on its own, as the reference code does.
- package: ``score_episode`` — the whole episode in batches, bf16 autocast, channels-last,
  per-frame work done once (for X-CLIP only the patch embedding is per frame: its vision tower
  mixes the frames of a clip, so each step's clip still costs a tower pass).

Prints frames/s of both (the best of ``--repeats`` runs each, since a shared machine is noisy)
and their ratio. Target: at least 3x for R3M.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from lamp_rewards import describe_bf16
from lamp_rewards.models.base import RewardModel

INSTRUCTION = "pick up the mug"


def r3m_model(depth: int, bf16: bool | None) -> RewardModel:
    import torchvision
    from transformers import DistilBertConfig, DistilBertModel

    from lamp_rewards.models.r3m import R3MRewardModel, bert_uncased_tokenizer

    torch.manual_seed(0)
    convnet = getattr(torchvision.models, f"resnet{depth}")()
    feature_dim = convnet.fc.in_features
    convnet.fc = nn.Identity()
    language = DistilBertModel(DistilBertConfig())
    width = 1024
    layers: list[nn.Module] = [nn.Linear(2 * feature_dim + 768, width), nn.ReLU()]
    for _ in range(3):
        layers += [nn.Linear(width, width), nn.ReLU()]
    head = nn.Sequential(*layers, nn.Linear(width, 1))
    return R3MRewardModel(
        convnet, language, head, bert_uncased_tokenizer(), feature_dim, 768, device="cpu",
        bf16=bf16,
    )


def clip_model(bf16: bool | None) -> RewardModel:
    from transformers import CLIPConfig, CLIPModel

    from lamp_rewards.models.clip_common import CLIP_MEAN, CLIP_STD, ImagePreprocessor
    from lamp_rewards.models.clip_tokenizer import vendored_clip_tokenizer
    from lamp_rewards.models.clip_zest import ClipZestRewardModel

    torch.manual_seed(0)
    model = CLIPModel(CLIPConfig())  # the defaults are ViT-B/32
    preprocess = ImagePreprocessor(224, CLIP_MEAN, CLIP_STD)
    return ClipZestRewardModel(model, vendored_clip_tokenizer(), preprocess, "cpu", bf16)


def xclip_model(bf16: bool | None) -> RewardModel:
    from transformers import XCLIPConfig, XCLIPModel

    from lamp_rewards.models.base import IMAGENET_MEAN, IMAGENET_STD
    from lamp_rewards.models.clip_common import ImagePreprocessor
    from lamp_rewards.models.clip_tokenizer import vendored_clip_tokenizer
    from lamp_rewards.models.video import VideoRewardModel, XCLIPBackbone

    torch.manual_seed(0)
    model = XCLIPModel(XCLIPConfig())  # the defaults are X-CLIP base/32, 8 frames
    preprocess = ImagePreprocessor(224, IMAGENET_MEAN, IMAGENET_STD)
    backbone = XCLIPBackbone(model, vendored_clip_tokenizer(), preprocess, torch.device("cpu"))
    return VideoRewardModel(backbone, "cpu", bf16)


def naive_video_rate(model: RewardModel, frames: np.ndarray) -> float:
    """Every step encodes its own 8-frame clip from pixels and scores it."""
    from lamp_rewards.models.video import frame_indices

    context = model.instruction_context(INSTRUCTION)
    start = time.perf_counter()
    for i in range(len(frames)):
        clip = model.encode_frames(frames[frame_indices(i)])
        with torch.inference_mode():
            model.backbone.clip_similarity(clip[None], context)
    return len(frames) / (time.perf_counter() - start)


def naive_rate(model: RewardModel, frames: np.ndarray) -> float:
    """One frame at a time: encode it, score it against the cached first frame."""
    context = model.instruction_context(INSTRUCTION)
    start = time.perf_counter()
    features = []
    for i, frame in enumerate(frames):
        features.append(model.encode_frames(frame[None])[0])
        with torch.inference_mode():
            model.score(torch.stack([features[0], features[-1]]), context, [1 if i else 0])
    return len(frames) / (time.perf_counter() - start)


def package_rate(model: RewardModel, frames: np.ndarray) -> float:
    model.score_episode(frames[:2], INSTRUCTION)  # warm-up (first-call allocations)
    start = time.perf_counter()
    model.score_episode(frames, INSTRUCTION)
    return len(frames) / (time.perf_counter() - start)


Naive = Callable[[RewardModel, np.ndarray], float]
BENCHMARKS: dict[str, tuple[str, int, Callable[[bool | None], RewardModel], Naive]] = {
    "r3m18": ("R3M ResNet-18", 224, lambda bf16: r3m_model(18, bf16), naive_rate),
    "r3m50": ("R3M ResNet-50", 128, lambda bf16: r3m_model(50, bf16), naive_rate),
    "clip": ("CLIP-ZeST ViT-B/32", 224, clip_model, naive_rate),
    "xclip": ("X-CLIP base/32 video", 224, xclip_model, naive_video_rate),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=32, help="frames in the episode")
    parser.add_argument("--models", nargs="*", default=list(BENCHMARKS), choices=list(BENCHMARKS))
    parser.add_argument("--repeats", type=int, default=3, help="runs of each path; best counts")
    args = parser.parse_args()
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads, CPU capability "
        f"{torch.backends.cpu.get_cpu_capability()}; {describe_bf16('cpu')}"
    )
    print(f"{'model':22s} {'size':>5s} {'naive f/s':>10s} {'package f/s':>12s} {'ratio':>7s}")
    for key in args.models:
        label, size, build, naive_path = BENCHMARKS[key]
        frames = np.random.default_rng(0).integers(0, 256, (args.frames, size, size, 3), np.uint8)
        naive_model, package_model = build(False), build(None)  # None: the package's default
        naive = max(naive_path(naive_model, frames) for _ in range(args.repeats))
        package = max(package_rate(package_model, frames) for _ in range(args.repeats))
        print(f"{label:22s} {size:5d} {naive:10.1f} {package:12.1f} {package / naive:6.1f}x")


if __name__ == "__main__":
    main()
