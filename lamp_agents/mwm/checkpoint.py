"""MWM checkpoints: every part by name (not by position, as the TensorFlow reference), checked.

A checkpoint is one ``torch.save`` dict::

    {"format": "lamp-mwm/1", "config": {...}, "parts": {"mae": ..., "world_model": ...,
     "actor_critic": ..., "explorer": ...}, "optimizers": {"mae": ..., ...}, "train_steps": n,
     **extra}   (the loops add env steps, the replay's sampler state, the instruction)

written to a temporary file and renamed, so a kill never leaves half a checkpoint. Loading
refuses, with the offending names and shapes, a file that is not such a checkpoint or whose
tensors do not fit the agent (another preset, another env).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import torch

from lamp_agents.common.files import replacing
from lamp_agents.mwm.agent import MWMAgent
from lamp_agents.mwm.config import MWMConfig, config_from_dict, config_to_dict

FORMAT = "lamp-mwm/1"


def save_checkpoint(path: str | Path, agent: MWMAgent, **extra: Any) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {
        "format": FORMAT,
        "config": config_to_dict(agent.config),
        "reward_key": agent.reward_key,
        "parts": {name: part.state_dict() for name, part in agent.parts().items()},
        "optimizers": {name: opt.state_dict() for name, opt in agent.optimizers().items()},
        "train_steps": agent.train_steps,
        **extra,
    }
    with replacing(path) as tmp:
        torch.save(state, tmp)
    return path


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """The checkpoint dict at ``path`` (tensors on the CPU), or a clear error."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no MWM checkpoint at {path}")
    try:  # weights_only: a checkpoint holds tensors and plain data, never code to run
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # noqa: BLE001 - any unpickling failure means a bad file
        raise ValueError(f"{path} is not a readable MWM checkpoint ({error})") from error
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise ValueError(f"{path} is not an MWM checkpoint (format {FORMAT!r})")
    missing = [key for key in ("config", "parts") if not isinstance(state.get(key), dict)]
    if missing:
        raise ValueError(f"{path} is an incomplete MWM checkpoint: no {' or '.join(missing)}")
    return state


def checkpoint_config(state: dict[str, Any]) -> MWMConfig:
    return config_from_dict(state["config"])


def load_into(
    agent: MWMAgent,
    state: dict[str, Any],
    parts: Iterable[str] | None = None,
    optimizers: bool = True,
) -> None:
    """Load ``parts`` (default: all the agent has) and, optionally, the optimizers' states."""
    names = list(agent.parts()) if parts is None else list(parts)
    problems: list[str] = []
    for name in names:
        if name not in state["parts"]:
            problems.append(f"part {name!r} missing from the checkpoint")
            continue
        problems += _mismatches(name, agent.parts()[name].state_dict(), state["parts"][name])
    if problems:
        shown = "\n  ".join(problems[:8]) + ("\n  ..." if len(problems) > 8 else "")
        raise ValueError(
            f"checkpoint does not fit this agent (preset {agent.config.name!r}):\n  {shown}"
        )
    for name in names:
        agent.parts()[name].load_state_dict(state["parts"][name])
    if optimizers:
        for name, opt in agent.optimizers().items():
            if name in state["optimizers"]:
                opt.load_state_dict(state["optimizers"][name])
        agent.train_steps = int(state["train_steps"])


def _mismatches(part: str, want: dict[str, torch.Tensor], got: dict[str, Any]) -> list[str]:
    problems = [f"{part}.{k}: missing" for k in sorted(set(want) - set(got))]
    problems += [f"{part}.{k}: unexpected" for k in sorted(set(got) - set(want))]
    for key in sorted(set(want) & set(got)):
        if not isinstance(want[key], torch.Tensor):
            continue  # extra state (an optimizer's), not a tensor
        if tuple(want[key].shape) != tuple(got[key].shape):
            problems.append(
                f"{part}.{key}: checkpoint {tuple(got[key].shape)}, agent {tuple(want[key].shape)}"
            )
    return problems


__all__ = ["FORMAT", "checkpoint_config", "load_into", "read_checkpoint", "save_checkpoint"]
