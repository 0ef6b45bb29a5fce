"""Random Network Distillation (Burda et al., 2018) as an SB3 ``VecEnvWrapper``.

LAMP's exploration term for SB3 agents: the novelty bonus ``b(o')`` of each next observation,
computed, normalised and learned by :class:`lamp_agents.explore.rnd.RND` (frozen random target,
trained predictor, per-pixel observation normalisation clipped to [-5, 5], the bonus divided by
its running magnitude: the same RND and normalisation as the MWM agent's). The predictor takes a
gradient step on the mean bonus of the observations it sees (one step per ``step_wait`` batch by
default), i.e. it is trained inside the wrapper.

The reward the agent gets is ``scale * b / mag`` (``reward_mode="replace"``) or
``r_env + scale * b / mag`` (``"add"``); ``info["rnd_bonus"]`` is the raw ``b`` per env.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from lamp_agents.common.nets import OptimizerConfig
from lamp_agents.common.settings import check_count
from lamp_agents.explore.rnd import RND
from lamp_agents.sb3.terminal import next_observations
from lamp_rewards import check_reward_mode


class RNDRewardWrapper(VecEnvWrapper):
    """Adds (or substitutes) RND's novelty bonus of the next observation to the reward.

    Args:
        venv: an SB3 VecEnv with uint8 HxWx3 image observations (a Dict's ``image_key``, or an
            image Box).
        image_key: the Dict observation's image key (ignored for a Box observation).
        embedding_dim, hidden_dim: the embedding size of both networks, the predictor's extra
            Dense layer.
        learning_rate: the predictor's learning rate (the paper's Adam recipe otherwise:
            eps 1e-5, gradient clip 100, weight decay 1e-6; no warmup).
        update_every: one predictor step every this many ``step_wait`` calls (0: never train).
        normalize_obs: normalise pixels with a running per-pixel mean/std, clipped to [-5, 5].
        normalize_bonus: divide the bonus by its running magnitude (RND's normalisation).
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
        reward_mode: str = "replace",
        scale: float = 1.0,
        seed: int = 0,
        device: str | torch.device = "cpu",
    ) -> None:
        super().__init__(venv)
        check_reward_mode(reward_mode)
        for name, value in (("embedding_dim", embedding_dim), ("hidden_dim", hidden_dim)):
            check_count(name, value)
        check_count("update_every", update_every, least=0)
        if not math.isfinite(scale):
            raise ValueError(f"scale must be finite, got {scale}")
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
            self.rnd = RND(
                image_space.shape,
                embedding_dim,
                hidden_dim,
                OptimizerConfig(lr=learning_rate),
                normalize_obs=normalize_obs,
            )
        self.rnd.to(self.device)
        self.update_every = int(update_every)
        self.normalize_bonus = normalize_bonus
        self.reward_mode = reward_mode
        self.scale = float(scale)
        self.steps = 0

    # --- the RND computation (lamp_agents.explore.rnd.RND) ----------------------------------

    def _images(self, obs: VecEnvObs | np.ndarray) -> torch.Tensor:
        """uint8 ``[N, H, W, 3]`` images of an observation batch (Dict or array)."""
        images = obs[self.image_key] if isinstance(obs, dict) else obs
        images = torch.as_tensor(np.asarray(images), device=self.device)
        return images[None] if images.ndim == 3 else images

    def bonus(self, obs_batch: VecEnvObs | np.ndarray) -> np.ndarray:
        """Raw RND bonuses ``[N]`` of an observation batch, with the current statistics and
        predictor (nothing is updated)."""
        return self.rnd.bonus(self._images(obs_batch)).cpu().numpy()

    def update(self, obs_batch: VecEnvObs | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The raw bonuses ``[N]`` and the agent's reward terms (normalised unless
        ``normalize_bonus=False``, unscaled), then the batch updates the statistics and takes one
        predictor step, as RND rewards a rollout before learning from it."""
        return self._bonuses(obs_batch, learn=True)

    def _bonuses(self, obs_batch: VecEnvObs, learn: bool) -> tuple[np.ndarray, np.ndarray]:
        images = self._images(obs_batch)
        raw = self.rnd.bonus(images)
        term = self.rnd.bonus_norm(raw, update=False) if self.normalize_bonus else raw
        if learn:
            self.rnd.update(images)
        return raw.cpu().numpy(), term.cpu().numpy()

    def state_dict(self) -> dict[str, Any]:
        """Everything the bonus depends on (networks, optimiser, statistics: ``rnd``'s state)
        and the step count; plain tensors and numbers, so ``torch.load(...,
        weights_only=True)`` reads it."""
        return {"rnd": self.rnd.state_dict(), "steps": self.steps}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.rnd.load_state_dict(state["rnd"])
        self.steps = int(state["steps"])

    # --- the VecEnv API ---------------------------------------------------------------------

    def reset(self) -> VecEnvObs:
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        # The bonus is of the NEXT observation: for an episode that ended, its terminal one.
        next_obs = next_observations(obs, dones, infos)
        self.steps += 1
        learn = self.update_every > 0 and self.steps % self.update_every == 0
        raw, term = self._bonuses(next_obs, learn)
        term = self.scale * term.astype(np.float64)
        if self.reward_mode == "replace":
            rewards = term.astype(np.float32)
        else:
            rewards = (rewards + term).astype(np.float32)
        for info, value in zip(infos, raw, strict=True):
            info["rnd_bonus"] = float(value)
        return obs, rewards, dones, infos


__all__ = ["RNDRewardWrapper"]
