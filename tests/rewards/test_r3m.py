"""R3M reward: tiny checkpoints in the official format, checked against a hand computation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import torchvision
from torch import nn
from transformers import DistilBertConfig, DistilBertModel

from lamp_rewards.models import load_reward_model
from lamp_rewards.models.r3m import (
    R3MRewardModel,
    bert_uncased_tokenizer,
    infer_distilbert_config,
    infer_resnet_depth,
)
from tests.rewards.conftest import HIDDEN, TEXT_DIM, official_r3m_state, r3m_head

PICK_UP_THE_MUG = [101, 4060, 2039, 1996, 14757, 102]  # BERT-uncased ids, [CLS] ... [SEP]


@pytest.fixture(scope="module")
def parts(r3m_parts) -> tuple[nn.Module, nn.Module, nn.Module]:
    return r3m_parts


@pytest.fixture(scope="module")
def checkpoint(r3m_checkpoint) -> Path:
    return r3m_checkpoint


@pytest.fixture(scope="module")
def model(checkpoint) -> R3MRewardModel:
    return load_reward_model("r3m", str(checkpoint), device="cpu", bf16=False)


@pytest.fixture(scope="module")
def frames() -> np.ndarray:
    return np.random.default_rng(0).integers(0, 256, (5, 32, 32, 3), dtype=np.uint8)


def _hand_text(language: nn.Module, ids: list[list[int]], mask: list[list[int]]) -> torch.Tensor:
    out = language(input_ids=torch.tensor(ids), attention_mask=torch.tensor(mask))
    return out.last_hidden_state.mean(1)  # all positions, padding included


@torch.no_grad()
def _hand_rewards(parts, frames: np.ndarray, ids: list[int]) -> torch.Tensor:
    convnet, language, head = parts
    x = torch.from_numpy(frames).permute(0, 3, 1, 2).float() / 255.0
    mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
    std = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
    features = convnet((x - mean) / std)
    text = _hand_text(language, [ids], [[1] * len(ids)])[0]
    rows = [torch.cat([features[0], features[i], text]) for i in range(len(features))]
    return head(torch.stack(rows)).squeeze(-1)


def test_tokenizer_gives_bert_ids_offline():
    tokenizer = bert_uncased_tokenizer()
    assert len(tokenizer) == 30522
    assert tokenizer("pick up the mug")["input_ids"] == PICK_UP_THE_MUG
    assert tokenizer("Pick UP the Mug")["input_ids"] == PICK_UP_THE_MUG  # uncased


def test_loads_official_layout(model):
    assert isinstance(model, R3MRewardModel)
    assert (model.name, model.feature_dim, model.text_dim) == ("r3m", 512, TEXT_DIM)
    assert not model.convnet.training and not model.language_model.training
    assert model.head[0].out_features == HIDDEN


def test_reward_matches_hand_computation(model, parts, frames):
    expected = _hand_rewards(parts, frames, PICK_UP_THE_MUG).numpy()
    rewards = model.score_episode(frames, "pick up the mug")
    assert rewards.dtype == np.float32 and rewards.shape == (5,)
    np.testing.assert_allclose(rewards, expected, rtol=1e-4, atol=1e-5)
    assert np.ptp(expected) > 0.05  # the frames matter


def test_bf16_close_to_fp32(checkpoint, parts, frames):
    model = load_reward_model("r3m", str(checkpoint), device="cpu", bf16=True)
    expected = _hand_rewards(parts, frames, PICK_UP_THE_MUG).numpy()
    rewards = model.score_episode(frames, "pick up the mug")
    tolerance = 0.1 * np.abs(expected).max()
    assert np.ptp(expected) > 3 * tolerance  # the check can tell frames apart
    np.testing.assert_allclose(rewards, expected, atol=tolerance)


def test_frame_batching_invariance(model, frames):
    together = model.encode_frames(frames)
    alone = torch.cat([model.encode_frames(frames[i : i + 1]) for i in range(len(frames))])
    torch.testing.assert_close(together, alone, rtol=1e-4, atol=1e-5)
    context = model.instruction_context("pick up the mug")
    with torch.inference_mode():
        all_steps = model.score(together, context, range(5))
        some = model.score(together, context, [3, 1])
        prefix = model.score(together[:3], context, [2])  # reward i uses frames 0..i only
    torch.testing.assert_close(some, all_steps[[3, 1]])
    torch.testing.assert_close(prefix, all_steps[[2]])
    with pytest.raises(ValueError, match="context"):
        model.score(together, context[:-1], [0])


def test_text_alone_or_batched(checkpoint, model, parts):
    short, long = "pick up the mug", "put the red block into the bin on the left"
    language = parts[1]
    tokenizer = bert_uncased_tokenizer()
    long_ids = tokenizer(long)["input_ids"]
    with torch.no_grad():
        alone = _hand_text(language, [PICK_UP_THE_MUG], [[1] * 6])[0]
        long_alone = _hand_text(language, [long_ids], [[1] * len(long_ids)])[0]
        pad = len(long_ids) - 6
        padded = _hand_text(language, [PICK_UP_THE_MUG + [0] * pad], [[1] * 6 + [0] * pad])[0]
    with torch.inference_mode():
        default = model._encode_text([short, long, "a", short])
    torch.testing.assert_close(default[0], alone, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(default[3], alone, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(default[1], long_alone, rtol=1e-4, atol=1e-5)

    batched = load_reward_model("r3m", str(checkpoint), device="cpu", bf16=False, batch_text=True)
    embeddings = batched.encode_text([short, long])
    torch.testing.assert_close(embeddings[0], padded, rtol=1e-4, atol=1e-5)
    assert not torch.allclose(embeddings[0], alone, atol=1e-3)  # padding changes the mean


def test_custom_tokenizer_and_folder_with_config(tmp_path, parts, checkpoint):
    (tmp_path / "model.pt").symlink_to(checkpoint)
    (tmp_path / "config.yaml").write_text(f"agent:\n  size: 18\n  hidden_dim: {HIDDEN}\n")
    model = load_reward_model("r3m", tmp_path, device="cpu", tokenizer=bert_uncased_tokenizer())
    assert model.feature_dim == 512
    (tmp_path / "config.yaml").write_text("agent:\n  size: 50\n")
    with pytest.raises(ValueError, match="agent.size=50"):
        load_reward_model("r3m", tmp_path, device="cpu")


@pytest.mark.parametrize(("depth", "dim"), [(18, 512), (34, 512), (50, 2048)])
def test_resnet_depth_inference(depth, dim):
    with torch.device("meta"):  # shapes only: nothing is allocated or run
        net = getattr(torchvision.models, f"resnet{depth}")(weights=None)
    assert net.fc.in_features == dim
    net.fc = nn.Identity()
    assert infer_resnet_depth(net.state_dict()) == depth


def test_resnet50_checkpoint_loads(tmp_path, parts):
    # A ResNet-50 checkpoint whose tensors are views of one storage: small to save and load.
    with torch.device("meta"):
        net = torchvision.models.resnet50(weights=None)
    net.fc = nn.Identity()
    shapes = {k: v.shape for k, v in net.state_dict().items()}
    base = torch.rand(max(s.numel() for s in shapes.values()))
    sd = {f"module.convnet.{k}": base[: s.numel()].view(s) for k, s in shapes.items()}
    sd = {k: v.long() if k.endswith("num_batches_tracked") else v for k, v in sd.items()}
    _, language, _ = parts
    sd |= {k: v for k, v in official_r3m_state(nn.Identity(), language, r3m_head(2048)).items()}
    torch.save({"r3m": sd, "lang_config": {"n_heads": 2}}, tmp_path / "model.pt")
    model = load_reward_model("r3m", tmp_path / "model.pt", device="cpu")
    assert model.feature_dim == 2048 and model.text_dim == TEXT_DIM


def test_distilbert_head_count_rule(parts):
    sd = parts[1].state_dict()
    assert infer_distilbert_config(sd, {"n_heads": 4}).n_heads == 4
    with pytest.raises(ValueError, match="n_heads"):
        infer_distilbert_config(sd)  # dim 32: no safe default
    config = infer_distilbert_config(sd, {"n_heads": 2})
    assert (config.dim, config.n_layers, config.hidden_dim, config.vocab_size) == (
        TEXT_DIM,
        1,
        64,
        30522,
    )


def test_distilbert_base_config_from_shapes():
    with torch.device("meta"):  # DistilBERT base's shapes, nothing allocated
        sd = DistilBertModel(DistilBertConfig()).state_dict()
    config = infer_distilbert_config(sd)
    assert (config.dim, config.n_layers, config.n_heads, config.hidden_dim) == (768, 6, 12, 3072)


def _save(path: Path, payload) -> Path:
    torch.save(payload, path)
    return path


def test_errors(tmp_path, parts):
    with pytest.raises(ValueError, match="R3M needs a local checkpoint"):
        load_reward_model("r3m", None)
    with pytest.raises(FileNotFoundError, match="model.pt"):
        load_reward_model("r3m", tmp_path / "missing.pt")
    with pytest.raises(FileNotFoundError, match="model.pt"):
        load_reward_model("r3m", tmp_path)  # a folder without model.pt
    (tmp_path / "text.pt").write_text("not a checkpoint")
    with pytest.raises(ValueError, match="not a torch checkpoint"):
        load_reward_model("r3m", tmp_path / "text.pt")
    conv = {"module.convnet.conv1.weight": torch.zeros(1)}
    lang = {"module.lang_enc.model.embeddings.word_embeddings.weight": torch.zeros(1)}
    head = {"module.lang_rew.pred.0.weight": torch.zeros(1)}
    cases = {
        "no 'r3m'": {"model": conv | lang | head},
        "module.convnet": {"r3m": lang | head},
        "lang_rew": {"r3m": conv | lang},
        "lang_enc": {"r3m": conv | head},
    }
    for i, (message, payload) in enumerate(cases.items()):
        with pytest.raises(ValueError, match=message):
            load_reward_model("r3m", _save(tmp_path / f"{i}.pt", payload))


def test_stripped_checkpoint_rejected(tmp_path, parts):
    """What remains after r3m.load_r3m's remove_language_head: the ResNet only."""
    sd = {k: v for k, v in official_r3m_state(*parts).items() if "lang_" not in k}
    path = _save(tmp_path / "model.pt", {"r3m": sd})
    with pytest.raises(ValueError, match="full R3M checkpoint"):
        load_reward_model("r3m", path)
