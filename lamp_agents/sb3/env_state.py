"""What a training env learns, saved beside the agent's checkpoint: the novelty models that
pretraining's VecEnv wrappers train as the agent acts (feature-SAC's disagreement ensemble, RND).

Their networks, optimizers, statistics and buffers live in the env, not in the agent, so
``model.zip`` does not hold them; without them a resumed pretraining would score its new
transitions with an untrained model (everything novel again) beside a replay scored by a trained
one. Every wrapper in the chain with ``state_dict`` / ``load_state_dict`` is saved, in chain
order, in one ``env_state.pt`` with the agent's step count; a resume takes it back only at that
same step (as the replay: a kill between two writes leaves the model's step and this one's
apart).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import torch
from stable_baselines3.common.vec_env import VecEnv

from lamp_agents.common.files import replacing

ENV_STATE_FILE = "env_state.pt"
log = logging.getLogger("lamp.runs")


def stateful_wrappers(venv: VecEnv | None) -> list[Any]:
    """The wrappers of ``venv``'s chain (outermost first) that learn as the env runs."""
    found = []
    while venv is not None:  # the class's own methods: SB3's wrappers forward attribute lookups
        if callable(getattr(type(venv), "state_dict", None)):
            found.append(venv)
        venv = getattr(venv, "venv", None)
    return found


def save_env_state(venv: VecEnv | None, path: Path, step: int) -> None:
    """Write the learned state of ``venv``'s wrappers at agent step ``step`` (nothing where no
    wrapper learns)."""
    wrappers = stateful_wrappers(venv)
    if not wrappers:
        return
    state = {"step": int(step), "wrappers": [w.state_dict() for w in wrappers],
             "names": [type(w).__name__ for w in wrappers]}  # fmt: skip
    with replacing(path) as tmp:
        torch.save(state, tmp)


def load_env_state(venv: VecEnv | None, path: Path, step: int) -> bool:
    """Load what :func:`save_env_state` wrote at agent step ``step`` into ``venv``'s wrappers;
    False (with a warning) where it is missing or of another step, and they start afresh."""
    wrappers = stateful_wrappers(venv)
    if not wrappers:
        return False
    state = torch.load(path, weights_only=True) if path.is_file() else None
    names = [type(w).__name__ for w in wrappers]
    if state is None or state["step"] != step or state["names"] != names:
        log.warning(
            "%s holds no state of %s at step %d: they restart untrained", path, names, step
        )
        return False
    for wrapper, saved in zip(wrappers, state["wrappers"], strict=True):
        wrapper.load_state_dict(saved)
    return True


__all__ = ["ENV_STATE_FILE", "load_env_state", "save_env_state", "stateful_wrappers"]
