"""Random Network Distillation (Burda et al., 2018) as an SB3 ``VecEnvWrapper``.

LAMP's exploration term: a fixed, randomly initialised *target* CNN ``f`` and a trained
*predictor* ``f_hat`` embed the next observation; the bonus is their disagreement

    b(o') = mean_k (f_hat(norm(o'))_k - f(norm(o'))_k) ** 2

which is large on rarely seen observations and shrinks as the predictor learns them. As in RND:

- observations are normalised per pixel with a running mean and std and clipped to [-5, 5]
  (``norm``), so the random target's outputs have a useful spread;
- the bonus is divided by a running std of the non-episodic discounted intrinsic return
  ``R_t = gamma * R_{t-1} + b_t`` (one ``R`` per sub-env), so its scale stays stable while the
  predictor improves;
- the predictor takes a gradient step on the mean bonus of the observations it sees (one step
  per ``step_wait`` batch by default), i.e. it is trained inside the wrapper.

The reward the agent gets is ``scale * b / std(R)`` (``reward_mode="replace"``) or
``r_env + scale * b / std(R)`` (``"add"``); ``info["rnd_bonus"]`` is the raw ``b`` per env.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn
from torch import nn

REWARD_MODES = ("replace", "add")
OBS_CLIP = 5.0
MIN_IMAGE_SIZE = 36  # the Nature-CNN's 8/4, 4/2, 3/1 convolutions need at least 36x36 pixels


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
            nn.init.orthogonal_(layer.weight, gain=np.sqrt(2))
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


class RNDRewardWrapper(VecEnvWrapper):
    """Adds (or substitutes) RND's novelty bonus of the next observation to the reward.

    Args:
        venv: an SB3 VecEnv with uint8 HxWx3 image observations (a Dict's ``image_key``, or an
            image Box).
        image_key: the Dict observation's image key (ignored for a Box observation).
        embedding_dim, hidden_dim: the embedding size of both networks, the predictor's extra
            Dense layer.
        learning_rate: the predictor's Adam learning rate.
        update_every: one predictor step every this many ``step_wait`` calls (0: never train).
        normalize_obs: normalise pixels with a running per-pixel mean/std, clipped to [-5, 5].
        normalize_bonus: divide the bonus by the running std of the intrinsic return.
        gamma: the intrinsic return's discount (only used by ``normalize_bonus``).
        reward_mode: ``"replace"`` (reward = ``scale * bonus``) or ``"add"``.
        scale: the bonus's factor.
        seed: seeds both networks' initialisation.
    """

    def __init__(
        self,
        venv: VecEnv,
        image_key: str = "image_front",
        embedding_dim: int = 512,
        hidden_dim: int = 256,
        learning_rate: float = 1e-4,
        update_every: int = 1,
        normalize_obs: bool = True,
        normalize_bonus: bool = True,
        gamma: float = 0.99,
        reward_mode: str = "replace",
        scale: float = 1.0,
        seed: int = 0,
        device: str | torch.device = "cpu",
    ) -> None:
        super().__init__(venv)
        if reward_mode not in REWARD_MODES:
            raise ValueError(f"reward_mode must be one of {REWARD_MODES}, got {reward_mode!r}")
        space = venv.observation_space
        self.image_key: str | None = image_key if isinstance(space, spaces.Dict) else None
        image_space = space[image_key] if self.image_key is not None else space
        if not (
            isinstance(image_space, spaces.Box)
            and image_space.dtype == np.uint8
            and len(image_space.shape) == 3
            and image_space.shape[-1] == 3
        ):
            raise ValueError(f"RND needs a uint8 HxWx3 image observation, got {image_space}")
        self.device = torch.device(device)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.networks = RNDNetworks(image_space.shape, embedding_dim, hidden_dim)
        self.networks.to(self.device)
        self.optimizer = torch.optim.Adam(self.networks.predictor.parameters(), lr=learning_rate)
        self.update_every = int(update_every)
        self.normalize_obs = normalize_obs
        self.normalize_bonus = normalize_bonus
        self.gamma = float(gamma)
        self.reward_mode = reward_mode
        self.scale = float(scale)
        height, width, channels = image_space.shape
        self.obs_rms = RunningMeanStd(shape=(channels, height, width))
        self.return_rms = RunningMeanStd(shape=())
        self.intrinsic_return = np.zeros(self.num_envs, dtype=np.float64)
        self.steps = 0

    # --- the RND computation ----------------------------------------------------------------

    def _images(self, obs: VecEnvObs | np.ndarray) -> np.ndarray:
        """uint8 ``[N, H, W, 3]`` images of an observation batch (Dict or array)."""
        images = obs[self.image_key] if isinstance(obs, dict) else obs
        images = np.asarray(images)
        if images.ndim == 3:
            images = images[None]
        return images

    def _normalized(self, images: np.ndarray) -> torch.Tensor:
        """``clip((x - mean) / std, -5, 5)`` per pixel, as ``[N, 3, H, W]`` float32."""
        x = torch.as_tensor(images, device=self.device).permute(0, 3, 1, 2).float()
        if self.normalize_obs:
            stats = np.stack([self.obs_rms.mean, np.sqrt(self.obs_rms.var)])
            mean, std = torch.as_tensor(stats, dtype=torch.float32, device=self.device)
            x = ((x - mean) / (std + 1e-8)).clamp(-OBS_CLIP, OBS_CLIP)
        else:
            x = x / 255.0
        return x

    def bonus(self, obs_batch: VecEnvObs | np.ndarray) -> np.ndarray:
        """Raw RND bonuses ``[N]`` of an observation batch, with the current statistics and
        predictor (nothing is updated)."""
        with torch.no_grad():
            return self.networks(self._normalized(self._images(obs_batch))).cpu().numpy()

    def update(self, obs_batch: VecEnvObs | np.ndarray) -> np.ndarray:
        """Update the observation statistics with the batch, then one predictor step on it.

        Returns the raw bonuses ``[N]`` before the step (what the agent is rewarded with)."""
        images = self._images(obs_batch)
        if self.normalize_obs:
            self.obs_rms.update(images.transpose(0, 3, 1, 2).astype(np.float64))
        errors = self.networks(self._normalized(images))
        self.optimizer.zero_grad()
        errors.mean().backward()
        self.optimizer.step()
        return errors.detach().cpu().numpy()

    def _normalized_bonus(self, raw: np.ndarray) -> np.ndarray:
        """``b / std(R)`` with ``R_t = gamma * R_{t-1} + b_t`` per sub-env, never reset."""
        if not self.normalize_bonus:
            return raw
        self.intrinsic_return = self.gamma * self.intrinsic_return + raw
        self.return_rms.update(self.intrinsic_return)
        return raw / (np.sqrt(self.return_rms.var) + 1e-8)

    # --- the VecEnv API ---------------------------------------------------------------------

    def reset(self) -> VecEnvObs:
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        # The bonus is of the NEXT observation: for an episode that ended, its terminal one.
        next_obs = next_observations(obs, dones, infos)
        self.steps += 1
        if self.update_every > 0 and self.steps % self.update_every == 0:
            raw = self.update(next_obs)
        else:
            raw = self.bonus(next_obs)
        term = self.scale * self._normalized_bonus(raw.astype(np.float64))
        if self.reward_mode == "replace":
            rewards = term.astype(np.float32)
        else:
            rewards = (rewards + term).astype(np.float32)
        for info, value in zip(infos, raw, strict=True):
            info["rnd_bonus"] = float(value)
        return obs, rewards, dones, infos


def next_observations(obs: VecEnvObs, dones: np.ndarray, infos: list[dict[str, Any]]) -> Any:
    """The observation each sub-env's transition ended in: SB3 auto-resets, so where ``done``
    the returned obs is the next episode's first and the real one is ``terminal_observation``."""
    if not np.any(dones):
        return obs
    if isinstance(obs, dict):
        next_obs = {key: np.array(value, copy=True) for key, value in obs.items()}
        for i in np.flatnonzero(dones):
            for key, value in infos[i]["terminal_observation"].items():
                if key in next_obs:
                    next_obs[key][i] = value
        return next_obs
    next_obs = np.array(obs, copy=True)
    for i in np.flatnonzero(dones):
        next_obs[i] = infos[i]["terminal_observation"]
    return next_obs


__all__ = ["RNDNetworks", "RNDRewardWrapper", "nature_cnn", "next_observations"]
