"""Frozen visual features as an SB3 VecEnv wrapper: each camera frame is encoded once, when it is
observed, and the agent (and its replay buffer) only ever sees the features.

This is MWM's split of representation and control made cheap enough for a laptop: the encoder
is pretrained and frozen, so an update never touches pixels, and a SAC update on a batch of 256
feature vectors costs milliseconds where a pixel update costs about a second on two cores.

The encoder is any :class:`lamp_rewards.RewardModel`'s frame tower (``encode_frames``, public
API): by default the built-in reward model's, which was trained on this suite's own renders.
Every view (``image_front``, ``image_wrist``) is encoded by the same tower and the features are
concatenated in ``features``; non-image keys (``state``, ``lang_embedding``) pass through.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from lamp_agents.sb3.terminal import map_terminal_observations
from lamp_rewards import RewardModel

FEATURES_KEY = "features"
IMAGE_KEYS = ("image_front", "image_wrist")


class FrozenFeatureVecEnv(VecEnvWrapper):
    """Replaces the image keys of Dict observations by one ``features`` vector per sub-env.

    Terminal observations (``infos[i]["terminal_observation"]``) are encoded too, so an
    off-policy buffer stores the features of the real next observation.
    """

    def __init__(
        self, venv: VecEnv, encoder: RewardModel, image_keys: Sequence[str] = IMAGE_KEYS
    ) -> None:
        space = venv.observation_space
        if not isinstance(space, spaces.Dict):
            raise TypeError(f"FrozenFeatureVecEnv needs Dict observations, got {space}")
        missing = [key for key in image_keys if key not in space.spaces]
        if missing:
            raise KeyError(f"observations have no {missing}; they have {list(space.spaces)}")
        for key in image_keys:
            shape = space.spaces[key].shape
            if len(shape) != 3 or shape[-1] != 3:
                raise ValueError(f"{key!r} must be H x W x 3 frames, got shape {shape}")
        self.encoder, self.image_keys = encoder, tuple(image_keys)
        probe = np.zeros((1, *space.spaces[self.image_keys[0]].shape), np.uint8)
        self.view_dim = int(encoder.encode_frames(probe).shape[-1])
        features = spaces.Box(-np.inf, np.inf, (self.view_dim * len(self.image_keys),), np.float32)
        kept = {k: v for k, v in space.spaces.items() if k not in self.image_keys}
        super().__init__(venv, observation_space=spaces.Dict({FEATURES_KEY: features, **kept}))

    def encode(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """A batch of raw Dict observations -> the wrapper's observations (one encoder call)."""
        n = len(obs[self.image_keys[0]])
        frames = np.concatenate([np.asarray(obs[key], np.uint8) for key in self.image_keys])
        views = self.encoder.encode_frames(frames).float().cpu().numpy().astype(np.float32)
        features = views.reshape(len(self.image_keys), n, self.view_dim).transpose(1, 0, 2)
        out = {k: v for k, v in obs.items() if k not in self.image_keys}
        return {FEATURES_KEY: features.reshape(n, -1), **out}

    def reset(self) -> VecEnvObs:
        return self.encode(self.venv.reset())

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        map_terminal_observations(dones, infos, self._encode_terminals)
        return self.encode(obs), rewards, dones, infos

    def _encode_terminals(self, _: np.ndarray, terminals: list[dict]) -> list[dict]:
        encoded = self.encode({k: np.stack([t[k] for t in terminals]) for k in terminals[0]})
        return [{k: v[j] for k, v in encoded.items()} for j in range(len(terminals))]


__all__ = ["FEATURES_KEY", "IMAGE_KEYS", "FrozenFeatureVecEnv"]
