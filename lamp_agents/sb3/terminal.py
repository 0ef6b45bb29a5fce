"""SB3's auto-reset, in one place: where ``dones[i]``, the observation a VecEnv returns is the
next episode's first and the transition's real last one is ``infos[i]["terminal_observation"]``.

Wrappers that change observations must change terminal ones alike (off-policy replay buffers
store them as next observations), and rewards of the next observation must read the terminal
one; both go through these two functions.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs

TERMINAL_KEY = "terminal_observation"


def next_observations(obs: VecEnvObs, dones: np.ndarray, infos: Sequence[dict[str, Any]]) -> Any:
    """The observation each sub-env's transition ended in: ``obs``, with finished sub-envs'
    rows replaced by their terminal observations (a copy; ``obs`` is left as it is)."""
    if not np.any(dones):
        return obs
    if isinstance(obs, dict):
        next_obs = {key: np.array(value, copy=True) for key, value in obs.items()}
        for i in np.flatnonzero(dones):
            for key, value in infos[i][TERMINAL_KEY].items():
                if key in next_obs:
                    next_obs[key][i] = value
        return next_obs
    next_obs = np.array(obs, copy=True)
    for i in np.flatnonzero(dones):
        next_obs[i] = infos[i][TERMINAL_KEY]
    return next_obs


def map_terminal_observations(
    dones: np.ndarray,
    infos: Sequence[dict[str, Any]],
    transform: Callable[[np.ndarray, list[Any]], Sequence[Any]],
) -> None:
    """Replace the finished sub-envs' terminal observations, in place, by
    ``transform(indices, terminals)`` (one call for all of them, so it can batch)."""
    indices = np.flatnonzero(dones)
    if len(indices) == 0:
        return
    new = transform(indices, [infos[i][TERMINAL_KEY] for i in indices])
    for i, observation in zip(indices, new, strict=True):
        infos[i][TERMINAL_KEY] = observation


__all__ = ["TERMINAL_KEY", "map_terminal_observations", "next_observations"]
