"""Plan2Explore-like novelty on frozen features, as an SB3 VecEnv wrapper.

An ensemble of forward models (:class:`lamp_agents.explore.plan2explore.Plan2Explore`, the
package's one ensemble) predicts the next step's features from ``(features, state, action)``;
where the members disagree the transition is novel:

    r_novelty(o_t, a_t) = mean_d std_m mu_m(f_t, s_t, a_t)_d / std(r_novelty)

The ensemble is trained inside the wrapper, on transitions it keeps in its own small FIFO buffer
(one step every ``update_every`` env steps), and its reward is divided by the running std of the
raw disagreement so the mix with the language reward keeps a fixed scale while the ensemble
learns. The agent's reward becomes ``r_env + scale * r_novelty`` (``"add"``) or
``scale * r_novelty`` (``"replace"``); ``info["novelty"]`` is the raw disagreement.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from lamp_agents.explore.plan2explore import Plan2Explore
from lamp_agents.feature_sac.features import FEATURES_KEY
from lamp_agents.sb3.terminal import next_observations
from lamp_rewards import RunningMeanStd, check_reward_mode


class FeatureDisagreementVecEnv(VecEnvWrapper):
    """Adds the ensemble-disagreement novelty of each transition to the reward."""

    def __init__(
        self,
        venv: VecEnv,
        members: int = 5,
        hidden: Sequence[int] = (256, 256),
        buffer_size: int = 50_000,
        batch_size: int = 128,
        update_every: int = 2,
        reward_mode: str = "add",
        scale: float = 1.0,
        seed: int = 0,
    ) -> None:
        super().__init__(venv)
        check_reward_mode(reward_mode)
        if members < 2:
            raise ValueError(f"disagreement needs at least 2 ensemble members, got {members}")
        self.feat_dim = int(venv.observation_space[FEATURES_KEY].shape[0])
        self.state_dim = int(venv.observation_space["state"].shape[0])
        self.action_dim = int(np.prod(venv.action_space.shape))
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.ensemble = Plan2Explore(
                self.feat_dim + self.state_dim, self.feat_dim, self.action_dim, members, hidden
            )
        self.rng = np.random.default_rng(seed)
        self.reward_mode, self.scale = reward_mode, float(scale)
        self.batch_size, self.update_every = int(batch_size), int(update_every)
        inputs = self.feat_dim + self.state_dim + self.action_dim
        self.inputs = np.zeros((buffer_size, inputs), np.float32)
        self.targets = np.zeros((buffer_size, self.feat_dim), np.float32)
        self.stored = self.cursor = self.steps = 0
        self.novelty_rms = RunningMeanStd(prior_count=1e-4)  # as SB3's
        self._obs: dict[str, np.ndarray] | None = None
        self._actions: np.ndarray | None = None

    def _input(self, obs: dict[str, np.ndarray], actions: np.ndarray) -> np.ndarray:
        return np.concatenate(
            [obs[FEATURES_KEY], obs["state"], actions.reshape(len(actions), -1)], axis=1
        ).astype(np.float32)

    def novelty(self, inputs: np.ndarray) -> np.ndarray:
        """Raw disagreement ``[N]`` of rows ``(features, state, action)``."""
        x = torch.as_tensor(inputs)
        feat, action = x[:, : -self.action_dim], x[:, -self.action_dim :]
        with torch.no_grad():
            return self.ensemble.intrinsic_reward(feat, action).numpy()

    def _store(self, inputs: np.ndarray, targets: np.ndarray) -> None:
        for row, target in zip(inputs, targets, strict=True):
            self.inputs[self.cursor], self.targets[self.cursor] = row, target
            self.cursor = (self.cursor + 1) % len(self.inputs)
            self.stored = min(self.stored + 1, len(self.inputs))

    def update(self) -> dict[str, float]:
        """One ensemble step on a random batch of stored transitions."""
        index = self.rng.integers(0, self.stored, size=min(self.batch_size, self.stored))
        x, target = torch.as_tensor(self.inputs[index]), torch.as_tensor(self.targets[index])
        feat, action = x[:, : -self.action_dim], x[:, -self.action_dim :]
        return self.ensemble.update(feat, action, target)

    def state_dict(self) -> dict[str, Any]:
        """The ensemble (with its optimizer), the novelty statistics and the stored
        transitions, as tensors and numbers (``torch.load(..., weights_only=True)`` reads
        it): what a resumed pretraining needs to score novelty as before."""
        return {
            "ensemble": self.ensemble.state_dict(),
            "novelty_rms": self.novelty_rms.state_dict(),
            "inputs": torch.from_numpy(self.inputs[: self.stored].copy()),
            "targets": torch.from_numpy(self.targets[: self.stored].copy()),
            "cursor": self.cursor, "steps": self.steps,
        }  # fmt: skip

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.ensemble.load_state_dict(state["ensemble"])
        self.novelty_rms.load_state_dict(state["novelty_rms"])
        stored = len(state["inputs"])
        if stored > len(self.inputs):
            raise ValueError(f"{stored} stored transitions exceed the buffer's {len(self.inputs)}")
        self.inputs[:stored], self.targets[:stored] = state["inputs"], state["targets"]
        self.stored, self.cursor, self.steps = stored, int(state["cursor"]), int(state["steps"])

    # --- the VecEnv API ---------------------------------------------------------------------

    def reset(self) -> dict[str, np.ndarray]:
        self._obs = self.venv.reset()
        return self._obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, np.float32)
        self.venv.step_async(actions)

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        if self._obs is None or self._actions is None:
            raise RuntimeError("step() before reset()")
        inputs = self._input(self._obs, self._actions)
        raw = self.novelty(inputs)
        self._store(inputs, next_observations(obs, dones, infos)[FEATURES_KEY])
        self.steps += 1
        if self.update_every > 0 and self.steps % self.update_every == 0:
            self.update()
        self.novelty_rms.update(raw.astype(np.float64))
        term = self.scale * raw / (self.novelty_rms.std + 1e-8)
        rewards = term if self.reward_mode == "replace" else rewards + term
        for info, value in zip(infos, raw, strict=True):
            info["novelty"] = float(value)
        self._obs = obs
        return obs, rewards.astype(np.float32), dones, infos


__all__ = ["FeatureDisagreementVecEnv"]
