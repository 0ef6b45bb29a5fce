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

from dataclasses import dataclass
from typing import Any

import numpy as np
from stable_baselines3 import SAC
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

import lamp_envs
from lamp_agents.feature_sac.replay import FeatureReplayBuffer


@dataclass(frozen=True)
class Demonstrations:
    """What a run's demonstration store holds."""

    episodes: int
    successes: int
    transitions: int

    def line(self) -> str:
        return (
            f"{self.episodes} scripted-expert episodes in the replay ({self.successes} "
            f"successful, {self.transitions} transitions)"
        )


def _gym_envs(venv: VecEnv) -> list[Any]:
    """The gymnasium envs under a stack of VecEnv wrappers over a ``DummyVecEnv``."""
    while not isinstance(venv, DummyVecEnv):
        if not hasattr(venv, "venv"):
            raise TypeError(f"demonstrations need a DummyVecEnv underneath, not {type(venv)}")
        venv = venv.venv
    return list(venv.envs)


def record_expert(
    venv: VecEnv, episodes: int, horizon: int, n_steps: int, gamma: float
) -> tuple[FeatureReplayBuffer, Demonstrations]:
    """``episodes`` whole expert episodes of a one-env ``venv`` (at most ``horizon`` agent
    steps each) in a store with room for them, laid out as SB3 stores the agent's own (the last
    observation of an ended episode from ``terminal_observation``, truncations marked as
    timeouts)."""
    if episodes <= 0:
        raise ValueError(f"episodes must be positive, got {episodes}")
    if venv.num_envs != 1:
        raise ValueError(f"the expert's venv has one env, not {venv.num_envs}")
    experts = [lamp_envs.make_expert(env) for env in _gym_envs(venv)]
    store = FeatureReplayBuffer(
        episodes * horizon, venv.observation_space, venv.action_space, "cpu",
        n_steps=n_steps, gamma=gamma,
    )  # fmt: skip
    obs = venv.reset()
    finished = successes = 0
    while finished < episodes:
        actions = np.stack([expert() for expert in experts]).astype(np.float32)
        next_obs, rewards, dones, infos = venv.step(actions)
        stored_next = {key: value.copy() for key, value in next_obs.items()}
        for env in np.flatnonzero(dones):
            for key, value in infos[env]["terminal_observation"].items():
                stored_next[key][env] = value
            finished += 1
            successes += bool(infos[env].get("is_success", False))
        store.add(obs, stored_next, actions, rewards, dones, infos)
        obs = next_obs
    return store, Demonstrations(finished, successes, store.size())


def add_demonstrations(agent: SAC, venv: VecEnv, episodes: int, horizon: int) -> Demonstrations:
    """``episodes`` expert episodes of a one-env ``venv`` into ``agent``'s replay as its
    demonstration store (``venv`` is closed after)."""
    buffer = agent.replay_buffer
    if not isinstance(buffer, FeatureReplayBuffer):
        raise TypeError(f"demonstrations need a FeatureReplayBuffer, not {type(buffer)}")
    try:
        store, made = record_expert(venv, episodes, horizon, buffer.n_steps, buffer.gamma)
    finally:
        venv.close()
    buffer.use_demonstrations(store)
    return made


__all__ = ["Demonstrations", "add_demonstrations", "record_expert"]
