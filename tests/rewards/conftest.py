"""Tiny reward-model checkpoints in the official formats, shared by the reward tests."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import torchvision
from torch import nn
from transformers import DistilBertConfig, DistilBertModel

HIDDEN = 16
TEXT_DIM = 32


def r3m_head(feature_dim: int, text_dim: int = TEXT_DIM, hidden: int = HIDDEN) -> nn.Sequential:
    sizes = [2 * feature_dim + text_dim] + [hidden] * 4
    layers: list[nn.Module] = []
    for a, b in zip(sizes, sizes[1:], strict=False):
        layers += [nn.Linear(a, b), nn.ReLU()]
    return nn.Sequential(*layers, nn.Linear(hidden, 1))


def official_r3m_state(convnet: nn.Module, language: nn.Module, head: nn.Module) -> dict:
    """R3M's model.pt layout: a DataParallel state dict under "r3m"."""
    sd = {f"module.convnet.{k}": v for k, v in convnet.state_dict().items()}
    sd |= {f"module.lang_enc.model.{k}": v for k, v in language.state_dict().items()}
    sd |= {f"module.lang_rew.pred.{k}": v for k, v in head.state_dict().items()}
    return sd


@pytest.fixture(scope="session")
def r3m_parts() -> tuple[nn.Module, nn.Module, nn.Module]:
    torch.manual_seed(0)
    convnet = torchvision.models.resnet18(weights=None)
    convnet.fc = nn.Identity()
    for m in convnet.modules():  # non-trivial BatchNorm, so train-mode statistics would show
        if isinstance(m, nn.BatchNorm2d):
            m.running_mean.uniform_(-0.2, 0.2)
            m.running_var.uniform_(0.5, 2.0)
            m.weight.data.uniform_(0.5, 1.5)
            m.bias.data.uniform_(-0.2, 0.2)
    config = DistilBertConfig(vocab_size=30522, dim=TEXT_DIM, n_layers=1, n_heads=2, hidden_dim=64)
    language = DistilBertModel(config)
    head = r3m_head(512)
    with torch.no_grad():  # larger weights: rewards that vary with the frame, not just biases
        for m in head:
            if isinstance(m, nn.Linear):
                m.weight.mul_(2.0)
                m.bias.uniform_(-0.1, 0.1)
    return convnet.eval(), language.eval(), head.eval()


@pytest.fixture(scope="session")
def r3m_checkpoint(tmp_path_factory, r3m_parts) -> Path:
    path = tmp_path_factory.mktemp("r3m") / "model.pt"
    torch.save({"r3m": official_r3m_state(*r3m_parts), "lang_config": {"n_heads": 2}}, path)
    return path


