"""The X-CLIP video reward against X-CLIP's own forward (tiny random models) and its sampling."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from torchvision.transforms.v2 import functional as TF
from transformers import CLIPConfig, CLIPModel, XCLIPConfig, XCLIPModel

from lamp_rewards.models import load_reward_model
from lamp_rewards.models.base import IMAGENET_MEAN, IMAGENET_STD
from lamp_rewards.models.clip_tokenizer import vendored_clip_tokenizer
from lamp_rewards.models.video import frame_indices

TEXT = dict(
    vocab_size=49408, hidden_size=32, intermediate_size=64, num_hidden_layers=2,
    num_attention_heads=4,
)  # fmt: skip
VISION = dict(
    hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=4,
    image_size=32, patch_size=8, num_frames=8, mit_hidden_size=16, mit_intermediate_size=32,
    mit_num_hidden_layers=1, mit_num_attention_heads=2,
)  # fmt: skip


@pytest.fixture(scope="module")
def xclip_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.manual_seed(0)
    config = XCLIPConfig(
        text_config=TEXT, vision_config=VISION, projection_dim=16, prompt_layers=1,
        prompt_num_attention_heads=2,
    )  # fmt: skip
    path = tmp_path_factory.mktemp("xclip")
    XCLIPModel(config).save_pretrained(path)
    return path


@pytest.fixture(scope="module")
def frames() -> np.ndarray:
    """An episode of 12 non-square frames (resize and crop are exercised)."""
    return np.random.default_rng(0).integers(0, 256, (12, 40, 48, 3), dtype=np.uint8)


def hand_reward(model: XCLIPModel, frames: np.ndarray, text: str, indices: list[int]) -> float:
    """X-CLIP's full forward on the clip: ``logits_per_video`` without the logit scale."""
    x = torch.from_numpy(frames[indices]).permute(0, 3, 1, 2).float()
    x = TF.resize(x, [32], interpolation=TF.InterpolationMode.BICUBIC, antialias=True)
    x = TF.center_crop(x.clamp(0, 255).round(), [32, 32]) / 255
    clip = TF.normalize(x, list(IMAGENET_MEAN), list(IMAGENET_STD))[None]
    batch = vendored_clip_tokenizer()([text], return_tensors="pt")
    with torch.no_grad():
        logits = model(**batch, pixel_values=clip).logits_per_video
        return float(logits[0, 0] / model.logit_scale.exp())


# --- frame sampling ---------------------------------------------------------------------------


def test_paper_sampling():
    assert frame_indices(0) == [0] * 8
    assert frame_indices(1) == [0, 0, 0, 0, 0, 0, 0, 1]
    assert frame_indices(5) == [0, 1, 1, 2, 3, 3, 4, 5]
    assert frame_indices(80) == [10, 20, 30, 40, 50, 60, 70, 80]
    assert frame_indices(100) == [12, 25, 37, 50, 62, 75, 87, 100]
    assert frame_indices(3, n=4) == [0, 1, 2, 3]


def test_reference_sampling_is_ceil_linspace():
    assert frame_indices(0, sampling="reference") == [0] * 8
    assert frame_indices(1, sampling="reference") == [0, 1, 1, 1, 1, 1, 1, 1]
    assert frame_indices(7, sampling="reference") == list(range(8))
    assert frame_indices(70, sampling="reference") == list(range(0, 71, 10))
    for i in range(1000):
        expected = np.ceil(np.linspace(0, i, 8)).astype(int).tolist()
        assert frame_indices(i, sampling="reference") == expected


@pytest.mark.parametrize("sampling", ["paper", "reference"])
def test_sampling_is_causal_and_ends_now(sampling: str):
    for i in range(300):
        indices = frame_indices(i, sampling=sampling)
        assert len(indices) == 8 and indices == sorted(indices) and indices[-1] == i
        assert min(indices) >= 0
    with pytest.raises(ValueError):
        frame_indices(-1)
    with pytest.raises(ValueError, match="unknown sampling"):
        frame_indices(3, sampling="uniform")


# --- the reward -------------------------------------------------------------------------------


@pytest.mark.parametrize("sampling", ["paper", "reference"])
def test_video_reward_equals_xclip_forward(xclip_dir: Path, frames: np.ndarray, sampling: str):
    reward_model = load_reward_model(
        "video", xclip_dir, device="cpu", bf16=False, sampling=sampling, clip_batch_size=2
    )
    assert reward_model.name == "video" and reward_model.text_dim == 16
    raw = XCLIPModel.from_pretrained(xclip_dir, local_files_only=True).eval()
    text = "open the drawer"
    rewards = reward_model.score_episode(frames, text)
    assert rewards.dtype == np.float32 and rewards.shape == (len(frames),)
    for step in (0, 3, 11):
        expected = hand_reward(raw, frames, text, frame_indices(step, sampling=sampling))
        assert rewards[step] == pytest.approx(expected, abs=1e-5)


def test_per_step_scoring_reuses_cached_frames(xclip_dir: Path, frames: np.ndarray):
    reward_model = load_reward_model("video", xclip_dir, device="cpu", bf16=False)
    context = reward_model.instruction_context("pick up the mug")
    features = torch.cat([reward_model.encode_frames(frame) for frame in frames])
    assert features.shape == (12, 17 * 32)  # patch + class tokens x width, per frame
    per_step = [float(reward_model.score(features[: t + 1], context, [t])[0]) for t in range(12)]
    np.testing.assert_allclose(per_step, reward_model.score_episode(frames, "pick up the mug"),
                               atol=1e-6)  # fmt: skip
    assert reward_model.score(features, context, []).shape == (0,)
    with pytest.raises(IndexError):
        reward_model.score(features[:3], context, [3])


def test_bf16_runs(xclip_dir: Path, frames: np.ndarray):
    reward_model = load_reward_model("video", xclip_dir, device="cpu", bf16=True)
    rewards = reward_model.score_episode(frames[:4], "open the drawer")
    assert rewards.shape == (4,) and np.isfinite(rewards).all()
    assert np.abs(rewards).max() <= 1.0 + 1e-3  # cosines


# --- checkpoints and errors -------------------------------------------------------------------


def test_missing_or_wrong_checkpoints_say_what_is_expected(tmp_path: Path):
    with pytest.raises(ValueError, match="XCLIPModel directory"):
        load_reward_model("video", None)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_reward_model("video", tmp_path / "nope")
    with pytest.raises(ValueError, match="no config.json"):
        load_reward_model("video", tmp_path)
    clip = CLIPModel(CLIPConfig(text_config=dict(TEXT, projection_dim=16), projection_dim=16,
                                vision_config=dict(hidden_size=32, num_hidden_layers=1,
                                                   num_attention_heads=4, intermediate_size=64,
                                                   image_size=32, patch_size=8)))  # fmt: skip
    clip.save_pretrained(tmp_path / "clip")
    with pytest.raises(ValueError, match="'clip' model"):
        load_reward_model("video", tmp_path / "clip")


def test_preprocessor_config_of_the_checkpoint_is_used(xclip_dir: Path, tmp_path: Path):
    reward_model = load_reward_model("video", xclip_dir, device="cpu")
    torch.testing.assert_close(
        reward_model.backbone.preprocess.mean.flatten(), torch.tensor(IMAGENET_MEAN) * 255
    )  # X-CLIP's training statistics by default
    copy = shutil.copytree(xclip_dir, tmp_path / "xclip")
    (copy / "preprocessor_config.json").write_text(
        json.dumps({"image_mean": [0.5] * 3, "image_std": [0.25] * 3, "size": 40})
    )
    preprocess = load_reward_model("video", copy, device="cpu").backbone.preprocess
    assert preprocess.mean.flatten().tolist() == [127.5] * 3 and preprocess.resize == 40
    assert preprocess(torch.zeros(1, 3, 50, 60)).shape == (1, 3, 32, 32)


def test_unknown_sampling_is_refused_at_load(xclip_dir: Path):
    with pytest.raises(ValueError, match="unknown sampling"):
        load_reward_model("video", xclip_dir, sampling="uniform")
