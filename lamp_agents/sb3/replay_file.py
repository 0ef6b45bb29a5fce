"""An off-policy SB3 agent's replay buffer as a file beside its ``model.zip``: ``replay.npz``,
NumPy arrays only, written whole or not at all (:func:`lamp_agents.common.files.replacing`)
and read with ``allow_pickle=False``, so reading it runs no code (SB3's own
``save_replay_buffer`` pickles the buffer object, which lamp never unpickles).

The file holds the filled rows of every per-transition array (observations and next
observations by key, actions, rewards, dones, timeouts, and the arrays a buffer class names in
``extra_arrays``, such as :class:`~lamp_agents.feature_sac.replay.FeatureReplayBuffer`'s
success marks), the write position, whether the ring has wrapped, and the agent step it was
saved at, so that a replay of another step than the model's (a kill between the two files) is
known and left unread.

A resumed run starts its envs afresh, so every env's episode in progress ended at the newest
stored transition: :func:`load_replay` stores that end as a time limit does (done and
truncated: it still bootstraps from its own next observation, and no n-step sum reads past it
into the new episode), then calls the buffer's ``restored()``, where it has one, for its per-env
bookkeeping.
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer

from lamp_agents.common.files import replacing

REPLAY_FILE = "replay.npz"
STATE = "state"  # (pos, full, num_timesteps)
ROW_ARRAYS = ("actions", "rewards", "dones", "timeouts")


def can_save(buffer: object) -> bool:
    """Whether ``buffer`` is one this module writes (SB3's replay buffers, without the memory
    saving layout whose next observations overlap the observations)."""
    return isinstance(buffer, ReplayBuffer | DictReplayBuffer) and not getattr(
        buffer, "optimize_memory_usage", False
    )


def _arrays(buffer: ReplayBuffer | DictReplayBuffer) -> dict[str, np.ndarray]:
    """Every per-transition array of ``buffer`` by its name in the file (whole: all rows)."""
    arrays: dict[str, np.ndarray] = {}
    for name in ("observations", "next_observations"):
        value = getattr(buffer, name)
        if isinstance(value, dict):
            arrays |= {f"{name}.{key}": array for key, array in value.items()}
        else:
            arrays[name] = value
    for name in (*ROW_ARRAYS, *getattr(buffer, "extra_arrays", ())):
        arrays[name] = getattr(buffer, name)
    return arrays


def _filled(buffer: ReplayBuffer | DictReplayBuffer) -> int:
    return buffer.buffer_size if buffer.full else buffer.pos


def save_replay(
    buffer: ReplayBuffer | DictReplayBuffer, path: str | Path, num_timesteps: int
) -> None:
    """Write ``buffer``'s filled rows to ``path``, tagged with the agent's ``num_timesteps``."""
    if not can_save(buffer):
        raise ValueError(f"{type(buffer).__name__} is not a replay buffer lamp can save")
    rows = _filled(buffer)
    state = np.array([buffer.pos, buffer.full, num_timesteps], np.int64)
    arrays = {name: array[:rows] for name, array in _arrays(buffer).items()}
    with replacing(path) as tmp, tmp.open("wb") as file:
        np.savez(file, **{STATE: state}, **arrays)


def saved_step(path: str | Path) -> int | None:
    """The agent step the replay at ``path`` was saved at; None where there is no readable
    replay file there."""
    try:
        with np.load(path, allow_pickle=False) as saved:
            return int(saved[STATE][2])
    except (OSError, ValueError, KeyError, IndexError, zipfile.BadZipFile, EOFError):
        return None


def _open(path: Path) -> Any:
    """The arrays of a ``.npz`` file, read with ``allow_pickle=False``."""
    try:
        saved = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as error:  # ValueError: not NumPy's, or a pickle
        raise ValueError(f"{path} is not a readable replay file ({error})") from None
    if not isinstance(saved, np.lib.npyio.NpzFile):
        raise ValueError(f"{path} is not a replay file (one array, not a .npz archive)")
    return saved


def load_replay(buffer: ReplayBuffer | DictReplayBuffer, path: str | Path) -> None:
    """Fill ``buffer`` (fresh, of the saved one's sizes) from ``path``, and end the episodes in
    progress there (module docs); a ValueError says what does not fit."""
    path = Path(path)
    arrays = _arrays(buffer)
    with _open(path) as saved:
        try:
            if set(saved.files) != {STATE, *arrays}:
                raise ValueError(f"arrays {sorted(saved.files)}, not {sorted({STATE, *arrays})}")
            pos, full, _ = (int(value) for value in saved[STATE])
            rows = buffer.buffer_size if full else pos
            if not 0 <= pos < buffer.buffer_size:
                raise ValueError(f"write position {pos} in a buffer of {buffer.buffer_size}")
            for name, target in arrays.items():
                value = saved[name]  # an object array (a pickle) is refused here
                if value.shape != (rows, *target.shape[1:]) or value.dtype != target.dtype:
                    raise ValueError(f"{name} is {value.shape} {value.dtype}, not "
                                     f"{(rows, *target.shape[1:])} {target.dtype}")  # fmt: skip
                target[:rows] = value
        except (ValueError, zipfile.BadZipFile, EOFError) as error:
            raise ValueError(
                f"{path} does not fit this replay buffer (it is built from the run's config "
                f"and env): {error}"
            ) from None
    buffer.pos, buffer.full = pos, bool(full)
    if _filled(buffer):
        newest = (buffer.pos - 1) % buffer.buffer_size
        buffer.dones[newest] = 1.0
        if buffer.handle_timeout_termination:
            buffer.timeouts[newest] = 1.0
    restored = getattr(buffer, "restored", None)
    if restored is not None:
        restored()


__all__ = ["REPLAY_FILE", "can_save", "load_replay", "save_replay", "saved_step"]
