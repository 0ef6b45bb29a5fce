"""Random Network Distillation (Burda et al., 2018), framework-free.

A fixed, randomly initialised *target* CNN ``f`` and a trained *predictor* ``f_hat`` embed an
observation; the bonus is their disagreement

    b(o) = mean_k (f_hat(norm(o))_k - f(norm(o))_k) ** 2

which is large on rarely seen observations and shrinks as the predictor learns them. As in RND,
``norm`` standardises each pixel with a running mean and std and clips to [-5, 5], so the random
target's outputs have a useful spread. The paper's table: embedding 512, the predictor's extra
Dense 256, Adam lr 3e-4 with a 2500-update warmup.

The one normalisation of the bonus, for every agent, is the reference's reward normaliser: divide
by a running mean of its magnitude (``StreamNorm``, momentum 0.99), so its scale stays stable
while the predictor, and with it the raw bonus, shrinks.
"""

from __future__ import annotations

import copy
import math

import torch
from torch import nn

from lamp_agents.common.nets import Optimizer, OptimizerConfig, StreamNorm
from lamp_rewards import RunningMeanStd

OBS_CLIP = 5.0
MIN_IMAGE_SIZE = 36  # the Nature-CNN's 8/4, 4/2, 3/1 convolutions need at least 36x36 pixels
RND_OPTIMIZER = OptimizerConfig(lr=3e-4, warmup=2500)  # the paper's RND table
BONUS_NORM_MOMENTUM = 0.99  # the reference's reward normaliser


def nature_cnn(in_channels: int) -> nn.Sequential:
    """The Nature-DQN conv stack RND uses (leaky ReLUs, as in the RND code)."""
    return nn.Sequential(
        nn.Conv2d(in_channels, 32, 8, stride=4),
        nn.LeakyReLU(),
        nn.Conv2d(32, 64, 4, stride=2),
        nn.LeakyReLU(),
        nn.Conv2d(64, 64, 3, stride=1),
        nn.LeakyReLU(),
        nn.Flatten(),
    )


def _orthogonal_init(module: nn.Module) -> None:
    """RND's initialisation: orthogonal weights (gain sqrt 2), zero biases."""
    for layer in module.modules():
        if isinstance(layer, nn.Conv2d | nn.Linear):
            nn.init.orthogonal_(layer.weight, gain=math.sqrt(2))
            nn.init.zeros_(layer.bias)


class RNDNetworks(nn.Module):
    """The frozen target ``f`` and the trained predictor ``f_hat`` (one more Dense layer)."""

    def __init__(self, image_shape: tuple[int, int, int], embedding_dim: int, hidden_dim: int):
        super().__init__()
        height, width, channels = image_shape
        if min(height, width) < MIN_IMAGE_SIZE:
            raise ValueError(
                f"RND's Nature-CNN needs images of at least {MIN_IMAGE_SIZE}x{MIN_IMAGE_SIZE}, "
                f"got {height}x{width}: make the env with image_size>={MIN_IMAGE_SIZE}"
            )
        with torch.no_grad():
            flat = nature_cnn(channels)(torch.zeros(1, channels, height, width)).shape[1]
        self.target = nn.Sequential(nature_cnn(channels), nn.Linear(flat, embedding_dim))
        self.predictor = nn.Sequential(
            nature_cnn(channels),
            nn.Linear(flat, hidden_dim),
            nn.ReLU(),
            nn.Linear(hidden_dim, embedding_dim),
        )
        _orthogonal_init(self)
        self.target.requires_grad_(False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Per-sample bonus ``[N]``: the mean squared prediction error of normalised ``x``."""
        return (self.predictor(x) - self.target(x)).pow(2).mean(dim=1)


class RND(nn.Module):
    """RND's networks, observation normaliser, bonus scale, and the predictor's training step.

    Images are uint8 ``[..., H, W, C]`` tensors; bonuses come back with the leading shape. The
    predictor's optimiser state and the pixel statistics are saved with the module
    (``state_dict()["_extra_state"]``).
    """

    def __init__(
        self,
        image_shape: tuple[int, int, int],
        embedding_dim: int = 512,
        hidden_dim: int = 256,
        optimizer: OptimizerConfig = RND_OPTIMIZER,
        normalize_obs: bool = True,
    ):
        super().__init__()
        height, width, channels = image_shape
        self.image_shape = tuple(image_shape)
        self.normalize_obs = normalize_obs
        self.networks = RNDNetworks(image_shape, embedding_dim, hidden_dim)
        self.obs_rms = RunningMeanStd((channels, height, width))
        self.bonus_norm = StreamNorm(BONUS_NORM_MOMENTUM)
        self.optimizer = Optimizer(self.networks.predictor.parameters(), optimizer, name="rnd")

    def normalize(self, images: torch.Tensor) -> torch.Tensor:
        """``clip((x - mean) / std, -5, 5)`` per pixel (``x / 255`` without ``normalize_obs``),
        as float32 ``[N, C, H, W]``."""
        x = images.reshape(-1, *self.image_shape).permute(0, 3, 1, 2).float()
        if not self.normalize_obs:
            return x / 255.0
        mean = torch.as_tensor(self.obs_rms.mean, dtype=torch.float32, device=x.device)
        std = torch.as_tensor(self.obs_rms.std, dtype=torch.float32, device=x.device)
        return ((x - mean) / (std + 1e-8)).clamp(-OBS_CLIP, OBS_CLIP)

    @torch.no_grad()
    def bonus(self, images: torch.Tensor) -> torch.Tensor:
        """The raw bonus ``b(o)``, ``[...]``, with the current statistics and predictor."""
        return self.networks(self.normalize(images)).reshape(images.shape[:-3])

    @torch.no_grad()
    def normalized_bonus(self, images: torch.Tensor) -> torch.Tensor:
        """``b(o) / mag``, ``mag`` the running mean of ``|b|`` over the batches :meth:`update`
        has seen (see the module docs)."""
        return self.bonus_norm(self.bonus(images), update=False)

    def update(self, images: torch.Tensor) -> dict[str, float]:
        """Fold the batch into the pixel statistics, then one predictor step on its mean bonus
        (whose values also update the bonus's running magnitude)."""
        if self.normalize_obs:
            pixels = images.reshape(-1, *self.image_shape).permute(0, 3, 1, 2).float()
            moments = pixels.mean(dim=0), pixels.var(dim=0, correction=0)
            self.obs_rms.update_from_moments(*(m.cpu().numpy() for m in moments), len(pixels))
        errors = self.networks(self.normalize(images))
        self.bonus_norm(errors.detach())
        metrics = self.optimizer.step(errors.mean())
        return {**metrics, "rnd_bonus_scale": self.bonus_norm.mag.item()}

    def get_extra_state(self) -> dict:
        return {"optimizer": self.optimizer.state_dict(), "obs_rms": self.obs_rms.state_dict()}

    def set_extra_state(self, state: dict) -> None:
        # A copy: the optimiser's load keeps the given moment tensors, which may be live ones.
        self.optimizer.load_state_dict(copy.deepcopy(state["optimizer"]))
        self.obs_rms.load_state_dict(state["obs_rms"])


__all__ = [
    "BONUS_NORM_MOMENTUM",
    "MIN_IMAGE_SIZE",
    "OBS_CLIP",
    "RND",
    "RND_OPTIMIZER",
    "RNDNetworks",
    "nature_cnn",
]
