"""An optional mode outside the LAMP protocol: the task's scripted expert's episodes in the
replay, sampled beside the agent's own.

With ``demo_episodes > 0`` a run from scratch first rolls out the suite's scripted expert
(:func:`lamp_envs.make_expert`, which reads simulator state to act; the agent never does) for
that many episodes on training layouts of its own seed (:func:`lamp_envs.seeds.demonstration_seed`),
through the same observation pipeline as the agent's episodes (features, proprio, the
instruction's embedding, the task's shaped reward), into a store of their own. Then
``demo_fraction`` of every batch comes from that store (RLPD, Ball et al. 2023, samples half of
every batch from its offline data). The mode is for users who want the strongest agent
whatever the protocol; no experiment arm uses it, and it does not count as LAMP.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from stable_baselines3 import SAC
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

import lamp_envs
from lamp_agents.feature_sac.replay import FeatureReplayBuffer
from lamp_agents.sb3.language import base_vec_env
from lamp_agents.sb3.terminal import next_observations


@dataclass(frozen=True)
class Demonstrations:
    """What a run's demonstration store holds."""

    episodes: int
    successes: int
    transitions: int
    seconds: float  # the rollout's wall time (a run's curve.csv counts from after it)

    def line(self) -> str:
        """What a run prints of them."""
        return (
            f"{self.episodes} scripted-expert episodes in the replay ({self.successes} "
            f"successful, {self.transitions} transitions, {self.seconds:.0f} s)"
        )


def expert_env(venv: VecEnv) -> Any:
    """The one gymnasium env under a one-env stack of VecEnv wrappers over a ``DummyVecEnv``."""
    base = base_vec_env(venv)
    if not isinstance(base, DummyVecEnv) or venv.num_envs != 1:
        raise ValueError(f"the expert's venv is one env in a DummyVecEnv, not {venv!r}")
    return base.envs[0]


def record_expert(
    venv: VecEnv,
    episodes: int,
    horizon: int,
    *,
    n_steps: int = 1,
    gamma: float = 0.99,
    device: Any = "cpu",
) -> tuple[FeatureReplayBuffer, Demonstrations]:
    """``episodes`` whole expert episodes of a one-env ``venv`` (at most ``horizon`` agent
    steps each) in a store with room for them, laid out as SB3 stores the agent's own (the
    last observation of an ended episode from ``terminal_observation``, truncations marked as
    timeouts)."""
    if episodes <= 0:
        raise ValueError(f"episodes must be positive, got {episodes}")
    expert = lamp_envs.make_expert(expert_env(venv))
    store = FeatureReplayBuffer(
        episodes * horizon, venv.observation_space, venv.action_space, device,
        n_steps=n_steps, gamma=gamma,
    )  # fmt: skip
    start = time.perf_counter()
    obs = venv.reset()
    finished = successes = 0
    while finished < episodes:
        if store.full:
            raise RuntimeError(f"an expert episode ran past {horizon} agent steps")
        action = np.asarray([expert()], np.float32)
        next_obs, rewards, dones, infos = venv.step(action)
        if dones[0]:
            finished += 1
            successes += bool(infos[0].get("is_success", False))
        store.add(obs, next_observations(next_obs, dones, infos), action, rewards, dones, infos)
        obs = next_obs
    seconds = time.perf_counter() - start
    return store, Demonstrations(finished, successes, store.size(), round(seconds, 1))


def add_demonstrations(agent: SAC, venv: VecEnv, episodes: int, horizon: int) -> Demonstrations:
    """``episodes`` expert episodes of a one-env ``venv`` into ``agent``'s replay as its
    demonstration store, on the replay's device (``venv`` is closed after)."""
    buffer = agent.replay_buffer
    if not isinstance(buffer, FeatureReplayBuffer):
        raise TypeError(f"demonstrations need a FeatureReplayBuffer, not {type(buffer)}")
    try:
        store, made = record_expert(
            venv, episodes, horizon, n_steps=buffer.n_steps, gamma=buffer.gamma,
            device=buffer.device,
        )  # fmt: skip
    finally:
        venv.close()
    buffer.use_demonstrations(store)
    return made


__all__ = ["Demonstrations", "add_demonstrations", "expert_env", "record_expert"]
