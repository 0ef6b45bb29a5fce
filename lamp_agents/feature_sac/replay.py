"""Feature-SAC's replay buffer: SB3's ``DictReplayBuffer`` with n-step returns, a share of
every batch drawn from the agent's own successful episodes, and centred rewards.

- **n-step returns** (``n_steps > 1``, DrQ-v2 and URLB use 3): a sampled transition's reward is
  ``sum_{k<m} gamma^k r_{t+k}`` and its bootstrap discount ``gamma^m``, ``m = n_steps`` or fewer
  where the episode ends (terminates or is truncated) first; the next observation is the one
  after the last summed step. SB3's ``NStepReplayBuffer`` does this for flat observations
  only; the math here is the same.
- **Success oversampling** (``success_fraction > 0``, after CQN's relabelling of successful
  online episodes): once an episode ends with ``info["is_success"]`` true, all its transitions
  are marked, and that fraction of each batch is drawn from marked transitions (uniformly from
  the whole buffer while none are marked). No demonstration enters: these are the agent's own.
- **Reward centering** (``reward_centering``, after Naik et al. 2024): every reward a batch
  sums is ``r - r_mean``, ``r_mean`` the mean of the rewards the buffer holds. Where episodes
  only truncate (every lamp task's), bootstrapping through the time limit, this shifts every
  Q-value by ``r_mean / (1 - gamma)`` and leaves the best policy as it was; the critics then
  fit the differences between actions rather than a large offset common to all of them.
- **Demonstrations** (only where :meth:`FeatureReplayBuffer.use_demonstrations` gave it a store
  of the scripted expert's episodes, :mod:`lamp_agents.feature_sac.demonstrations`; never in
  the LAMP protocol): ``demo_fraction`` of each batch is drawn from that store, the rest as
  above, as RLPD samples its offline and online buffers. The store is not part of the saved
  replay: a resumed run rebuilds it.

A run saves the buffer at every evaluation and a resumed run gets it back
(:mod:`lamp_agents.sb3.replay_file`): the marks with it (``extra_arrays``), and each env's
episode starting afresh at the write position (:meth:`FeatureReplayBuffer.restored`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.buffers import DictReplayBuffer
from stable_baselines3.common.type_aliases import DictReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize


class FeatureReplayBuffer(DictReplayBuffer):
    """A ``DictReplayBuffer`` with ``n_steps``-step returns, ``success_fraction`` and
    ``reward_centering``."""

    extra_arrays = ("successful",)  # per-transition state a saved replay keeps beside SB3's

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Dict,
        action_space: spaces.Space,
        device: Any = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        n_steps: int = 1,
        gamma: float = 0.99,
        success_fraction: float = 0.0,
        demo_fraction: float = 0.0,
        reward_centering: bool = False,
    ) -> None:
        if not isinstance(n_steps, int) or n_steps < 1:
            raise ValueError(f"n_steps must be a positive integer, got {n_steps!r}")
        if not 0.0 <= success_fraction <= 1.0:
            raise ValueError(f"success_fraction must be in [0, 1], got {success_fraction}")
        if not 0.0 <= demo_fraction < 1.0:
            raise ValueError(f"demo_fraction must be in [0, 1), got {demo_fraction}")
        super().__init__(
            buffer_size, observation_space, action_space, device, n_envs,
            optimize_memory_usage, handle_timeout_termination,
        )  # fmt: skip
        self.n_steps, self.gamma, self.success_fraction = n_steps, gamma, success_fraction
        self.successful = np.zeros((self.buffer_size, self.n_envs), bool)
        self.episode_start = np.zeros(self.n_envs, np.int64)  # buffer position of each episode
        self.demo_fraction, self.reward_centering = demo_fraction, reward_centering
        self.demonstrations: FeatureReplayBuffer | None = None

    def use_demonstrations(self, store: FeatureReplayBuffer) -> None:
        """Draw ``demo_fraction`` of every batch from ``store`` (filled, never written again)."""
        if not self.demo_fraction:
            raise ValueError("demonstrations need demo_fraction > 0")
        if store.size() == 0:
            raise ValueError("the demonstration store is empty")
        self.demonstrations = store

    def add(  # type: ignore[override]
        self,
        obs: dict[str, np.ndarray],
        next_obs: dict[str, np.ndarray],
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        pos = self.pos
        self.successful[pos] = False  # the transition written over was of another episode
        super().add(obs, next_obs, action, reward, done, infos)
        for env in np.flatnonzero(done):
            if infos[env].get("is_success", False):
                length = (pos - self.episode_start[env]) % self.buffer_size + 1
                rows = (self.episode_start[env] + np.arange(length)) % self.buffer_size
                self.successful[rows, env] = True
            self.episode_start[env] = self.pos

    def restored(self) -> None:
        """After a saved replay is loaded: the envs start new episodes at the write position
        (their episodes in progress ended with the run that saved it)."""
        self.episode_start[:] = self.pos

    def sample(  # type: ignore[override]
        self, batch_size: int, env: VecNormalize | None = None
    ) -> DictReplayBufferSamples:
        """``batch_size`` transitions; rows and sub-envs are drawn from ``np.random``, the
        generator SB3 seeds and its buffers draw from, in the same order as theirs; the last
        ``demo_fraction`` of them from the demonstrations, where there are any."""
        if self.demonstrations is None:
            return self._sample_own(batch_size, env)
        from_demos = round(self.demo_fraction * batch_size)
        own = self._sample_own(batch_size - from_demos, env, whole=batch_size)
        demos = self.demonstrations.sample(from_demos, env)
        return DictReplayBufferSamples(*(_joined(a, b) for a, b in zip(own, demos, strict=True)))

    def _sample_own(
        self, batch_size: int, env: VecNormalize | None = None, whole: int | None = None
    ) -> DictReplayBufferSamples:
        """``batch_size`` of the agent's own transitions, ``success_fraction`` of the ``whole``
        batch they are part of (default: themselves) from its successful episodes."""
        upper = self.buffer_size if self.full else self.pos
        rows = np.random.randint(0, upper, size=batch_size)  # noqa: NPY002
        envs = np.random.randint(0, self.n_envs, size=batch_size)  # noqa: NPY002
        if not self.success_fraction:
            return self._samples(rows, envs, env)
        marked_rows, marked_envs = np.nonzero(self.successful[:upper])
        share = round(self.success_fraction * (whole or batch_size))
        n_marked = min(share, batch_size) if len(marked_rows) else 0
        if n_marked:
            pick = np.random.randint(0, len(marked_rows), size=n_marked)  # noqa: NPY002
            rows[:n_marked], envs[:n_marked] = marked_rows[pick], marked_envs[pick]
        return self._samples(rows, envs, env)

    def _samples(
        self, rows: np.ndarray, envs: np.ndarray, env: VecNormalize | None
    ) -> DictReplayBufferSamples:
        # The newest transition counts as an episode end, so no n-step sum reads past it into
        # the oldest data (the ring's next row).
        newest = (self.pos - 1) % self.buffer_size
        offsets = np.arange(self.n_steps)
        window = (rows[:, None] + offsets) % self.buffer_size  # (batch, n_steps)
        column = envs[:, None]
        ended = (self.dones[window, column] + self.timeouts[window, column] > 0) | (
            window == newest
        )
        last = np.where(ended.any(axis=1), ended.argmax(axis=1), self.n_steps - 1)
        summed = offsets[None, :] <= last[:, None]
        rewards = self._normalize_reward(self.rewards[window, column], env)
        if self.reward_centering:
            upper = self.buffer_size if self.full else self.pos
            rewards = rewards - self._normalize_reward(self.rewards[:upper], env).mean()
        returns = (rewards * self.gamma**offsets * summed).sum(axis=1, keepdims=True)
        final = (rows + last) % self.buffer_size
        terminal = self.dones[final, envs] * (1 - self.timeouts[final, envs])
        observations = self._normalize_obs(
            {key: value[rows, envs] for key, value in self.observations.items()}, env
        )
        next_observations = self._normalize_obs(
            {key: value[final, envs] for key, value in self.next_observations.items()}, env
        )
        return DictReplayBufferSamples(
            observations={k: self.to_torch(v) for k, v in observations.items()},  # type: ignore[union-attr]
            actions=self.to_torch(self.actions[rows, envs]),
            next_observations={k: self.to_torch(v) for k, v in next_observations.items()},  # type: ignore[union-attr]
            dones=self.to_torch(terminal.reshape(-1, 1)),
            rewards=self.to_torch(returns.astype(np.float32)),
            discounts=self.to_torch((self.gamma ** (last + 1)).reshape(-1, 1).astype(np.float32)),
        )


def _joined(own: Any, demos: Any) -> Any:
    """One field of two batches, one after the other (observation dicts key by key)."""
    if isinstance(own, dict):
        return {key: torch.cat([own[key], demos[key]]) for key in own}
    return torch.cat([own, demos])


__all__ = ["FeatureReplayBuffer"]
