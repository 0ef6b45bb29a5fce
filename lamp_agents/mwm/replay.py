"""Episode replay for the world-model agent: record, relabel, store on disk, sample sequences.

Episodes use DreamerV2's layout: one entry per observation (entry 0 is the reset observation),
so images are stored once, never again as a "next observation". An episode of ``T`` transitions
is a dict of arrays of ``T + 1`` entries:

- every observation key (``image_front``, ``image_wrist``, ``state``, ...);
- ``action`` float32 ``[T + 1, A]``: the action that led to the entry (entry 0 is zeros);
- ``reward`` float32 ``[T + 1]`` (entry 0 is 0), ``is_first``, ``is_last``, ``is_terminal``
  bool ``[T + 1]`` (``is_terminal`` only where the env terminated, not truncated);
- optional extra per-step keys (``success`` from ``info["is_success"]``, ``vlm_reward``).

Per-episode constants (``lang_embedding`` by default: the instruction is fixed for an episode)
are stored once, unstacked, and broadcast when sampled; ``instruction`` is the episode's text.
Memory per step is thus about one raw observation without its language embedding.

:class:`Replay` saves each finished episode to its own uncompressed ``.npz`` (compressing
uint8 frames saves little and costs CPU per episode), written to a temporary name and then
renamed, so a killed run leaves only whole episodes behind and a new :class:`Replay` on the same
directory resumes with all of them and with the run's step counter.
"""

from __future__ import annotations

import os
import re
import zipfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lamp_agents.common.files import replacing
from lamp_rewards import LANG_KEY, RewardModel, relabel_episode

Episode = dict[str, Any]

CONSTANT_KEYS = (LANG_KEY,)
INSTRUCTION = "instruction"
FLAGS = ("is_first", "is_last", "is_terminal")
# Keys every episode has, with their dtype and number of dimensions (the entry axis included).
REQUIRED = {"action": (np.float32, 2), "reward": (np.float32, 1)} | {
    flag: (np.bool_, 1) for flag in FLAGS
}
FILE_NAME = re.compile(r"(\d+)-(\d+)\.npz")  # running index - transitions; temp files differ


def saved_episodes(directory: Path) -> list[tuple[int, int, Path]]:
    """``(index, transitions, path)`` of the episode files in ``directory``, in the order they
    were played (temporary files skipped)."""
    found = []
    for path in directory.iterdir():
        match = FILE_NAME.fullmatch(path.name)
        if match:
            found.append((int(match[1]), int(match[2]), path))
    return sorted(found)


def episode_length(episode: Mapping[str, Any]) -> int:
    """The number of transitions ``T`` of an episode (it has ``T + 1`` entries)."""
    return len(episode["reward"]) - 1


class EpisodeRecorder:
    """Builds one episode dict from a Gymnasium env's reset and step results.

    Observations are copied as they arrive (envs may reuse their buffers); ``constant_keys``
    present in the observation are kept from the reset observation only.
    """

    def __init__(self, constant_keys: Sequence[str] = CONSTANT_KEYS) -> None:
        self.constant_keys = tuple(constant_keys)
        self._steps: dict[str, list[Any]] | None = None
        self._constants: dict[str, np.ndarray] = {}
        self._instruction: str | None = None

    def reset(self, obs: Mapping[str, Any], info: Mapping[str, Any]) -> None:
        """Start an episode at the reset observation (any unfinished one is dropped)."""
        self._constants = {k: np.array(obs[k]) for k in self.constant_keys if k in obs}
        steps = {k: [np.array(v)] for k, v in obs.items() if k not in self._constants}
        steps |= {"action": [], "reward": [0.0], "is_terminal": [False]}
        if "is_success" in info:
            steps["success"] = [bool(info["is_success"])]
        self._steps = steps
        self._instruction = info.get(INSTRUCTION)

    def step(
        self,
        action: Any,
        obs: Mapping[str, Any],
        reward: float,
        terminated: bool,
        truncated: bool,
        info: Mapping[str, Any],
    ) -> Episode | None:
        """Record one transition; the finished episode when it ended (then reset again)."""
        if self._steps is None:
            raise RuntimeError("call reset() before step()")
        steps = self._steps
        for key, value in obs.items():
            if key not in self._constants:
                steps[key].append(np.array(value))
        steps["action"].append(np.array(action, dtype=np.float32))  # a copy
        steps["reward"].append(float(reward))
        steps["is_terminal"].append(bool(terminated))
        if "success" in steps:
            steps["success"].append(bool(info["is_success"]))
        return self._finish() if terminated or truncated else None

    def _finish(self) -> Episode:
        steps, self._steps = self._steps, None
        actions = steps.pop("action")
        entries = len(actions) + 1
        episode: Episode = {key: np.stack(values) for key, values in steps.items()}
        episode["action"] = np.concatenate([np.zeros_like(actions[0])[None], np.stack(actions)])
        episode["reward"] = episode["reward"].astype(np.float32)
        episode["is_first"] = np.arange(entries) == 0
        episode["is_last"] = np.arange(entries) == entries - 1
        episode |= self._constants
        if self._instruction is not None:
            episode[INSTRUCTION] = self._instruction
        return episode


def random_episodes(env: Any, seeds: Sequence[int]) -> Iterator[dict[str, Any]]:
    """One episode of uniformly random actions per layout seed, as :class:`EpisodeRecorder`
    stores it (a replay's contents for tests and benchmarks, without an agent)."""
    recorder = EpisodeRecorder()
    for seed in seeds:
        obs, info = env.reset(seed=seed)
        recorder.reset(obs, info)
        episode = None
        while episode is None:
            action = env.action_space.sample()
            obs, reward, terminated, truncated, info = env.step(action)
            episode = recorder.step(action, obs, reward, terminated, truncated, info)
        yield episode


def _layout(episode: Mapping[str, Any], constant_keys: Sequence[str]) -> dict[str, tuple]:
    """Each array's (per-entry shape, dtype), after checking the episode is well formed."""
    if not isinstance(episode, Mapping):
        raise ValueError(f"an episode must be a dict of arrays, got {type(episode)}")
    missing = [k for k in (*REQUIRED, *constant_keys) if k not in episode]
    if missing:
        raise ValueError(f"the episode lacks {missing} (constant keys: {list(constant_keys)})")
    if not isinstance(episode.get(INSTRUCTION, ""), str):
        raise ValueError(f"episode[{INSTRUCTION!r}] must be a str")
    reward = episode["reward"]
    entries = len(reward) if isinstance(reward, np.ndarray) and reward.ndim == 1 else 0
    if entries < 2:
        raise ValueError("an episode needs a 1-d reward array of at least 2 entries (1 step)")
    layout = {}
    for key, value in episode.items():
        if key == INSTRUCTION:
            continue
        if not isinstance(value, np.ndarray):
            raise ValueError(f"episode[{key!r}] must be a numpy array, got {type(value)}")
        if key in constant_keys:
            layout[key] = (value.shape, value.dtype)
            continue
        if value.ndim == 0 or len(value) != entries:
            raise ValueError(
                f"episode[{key!r}] has shape {value.shape}, but the episode has {entries} "
                f"entries (one per observation, the reset one included)"
            )
        layout[key] = (value.shape[1:], value.dtype)
    for key, (dtype, ndim) in REQUIRED.items():
        value = episode[key]
        if value.dtype != dtype or value.ndim != ndim:
            raise ValueError(
                f"episode[{key!r}] must be {np.dtype(dtype)} with {ndim} dims, got "
                f"{value.dtype} {value.shape}"
            )
    first, last, terminal = (episode[flag] for flag in FLAGS)
    if not (first[0] and not first[1:].any()):
        raise ValueError("is_first must be true at entry 0 only")
    if not (last[-1] and not last[:-1].any()):
        raise ValueError("is_last must be true at the final entry only")
    if terminal[:-1].any():
        raise ValueError("is_terminal may be true at the final entry only")
    for key, value in episode.items():
        floating = isinstance(value, np.ndarray) and np.issubdtype(value.dtype, np.floating)
        if floating and not np.isfinite(value).all():
            where = tuple(np.argwhere(~np.isfinite(value))[0].tolist())
            raise ValueError(f"episode[{key!r}] has NaN or inf (first at index {where})")
    return layout


def _nbytes(episode: Mapping[str, Any]) -> int:
    return sum(v.nbytes for v in episode.values() if isinstance(v, np.ndarray))


class Replay:
    """Finished episodes in memory (up to ``capacity`` steps) and on disk (all of them).

    Args:
        directory: where episodes are saved, one file each, and loaded from on creation;
            ``None`` keeps them in memory only.
        capacity: the most transitions held in memory; the oldest episodes leave memory first
            (their files stay), and the newest episode is always kept.
        seed: seeds the sampling (its state is part of :meth:`state_dict`).
        relabel: a hook run once on each added episode before it is stored (e.g.
            :class:`VLMRelabeler`), so sampling never pays for reward models.
        constant_keys: per-episode constants, stored once and broadcast over steps when sampled.
    """

    def __init__(
        self,
        directory: str | Path | None,
        capacity: int = 1_000_000,
        seed: int = 0,
        relabel: Callable[[Episode], Episode] | None = None,
        constant_keys: Sequence[str] = CONSTANT_KEYS,
    ) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be at least 1 step, got {capacity}")
        self.directory = None if directory is None else Path(directory)
        self.capacity = int(capacity)
        self.relabel = relabel
        self.constant_keys = tuple(constant_keys)
        self._rng = np.random.default_rng(seed)
        self._episodes: list[Episode] = []
        self._lengths: list[int] = []  # transitions of each episode in memory
        self._layout: dict[str, tuple] | None = None
        self._stored_steps = self._nbytes = 0
        self._num_episodes = self._num_steps = self._next_index = 0
        if self.directory is not None:
            self.directory.mkdir(parents=True, exist_ok=True)
            self._load()

    @property
    def num_episodes(self) -> int:
        """Episodes added over the whole run (resumed runs included), evicted ones too."""
        return self._num_episodes

    @property
    def num_steps(self) -> int:
        """Transitions added over the whole run, evicted ones too: the env-step counter."""
        return self._num_steps

    @property
    def stored_episodes(self) -> int:
        """Episodes held in memory (the ones :meth:`sample` draws from)."""
        return len(self._episodes)

    @property
    def stored_steps(self) -> int:
        """Transitions held in memory."""
        return self._stored_steps

    @property
    def nbytes(self) -> int:
        """Bytes of the episode arrays held in memory."""
        return self._nbytes

    def bytes_per_step(self) -> float:
        """Memory per stored transition (0 while empty), to size ``capacity`` to the RAM."""
        return self._nbytes / self._stored_steps if self._stored_steps else 0.0

    def add(self, episode: Episode) -> Episode:
        """Relabel, check, save and keep a finished episode; returns the relabelled episode."""
        if self.relabel is not None:
            episode = self.relabel(episode)
        self._check(episode)
        if self.directory is not None:
            self._save(episode)
        self._insert(episode)
        self._num_episodes += 1
        self._num_steps += episode_length(episode)
        self._evict()
        return episode

    def sample(self, batch: int, length: int) -> dict[str, np.ndarray]:
        """``batch`` runs of ``length`` consecutive entries, each inside one episode, as arrays
        ``[batch, length, ...]``; uniform over every valid start of every stored episode."""
        if batch < 1 or length < 1:
            raise ValueError(f"batch and length must be positive, got {batch} and {length}")
        starts_per_episode = np.maximum(np.asarray(self._lengths, dtype=np.int64) + 2 - length, 0)
        ends = np.cumsum(starts_per_episode)
        if not len(ends) or ends[-1] == 0:
            longest = max(self._lengths, default=-1) + 1
            raise ValueError(
                f"no stored episode has {length} entries to sample (the longest has {longest}; "
                f"an episode of T steps has T + 1 entries)"
            )
        draws = self._rng.integers(ends[-1], size=batch)
        index = np.searchsorted(ends, draws, side="right")
        starts = draws - (ends[index] - starts_per_episode[index])
        episodes = [self._episodes[i] for i in index]
        out = {}
        for key, (shape, dtype) in self._layout.items():
            if key in self.constant_keys:
                values = np.stack([episode[key] for episode in episodes])[:, None]
                out[key] = np.broadcast_to(values, (batch, length, *shape)).copy()
                continue
            array = out[key] = np.empty((batch, length, *shape), dtype)
            for row, (episode, start) in enumerate(zip(episodes, starts, strict=True)):
                array[row] = episode[key][start : start + length]
        return out

    def state_dict(self) -> dict[str, Any]:
        """The sampler's rng state and the run's counters, for checkpoints."""
        return {
            "rng": self._rng.bit_generator.state,
            "num_episodes": self._num_episodes,
            "num_steps": self._num_steps,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore the sampler's rng; the episodes (and counters) come from the directory, which
        must hold at least the checkpoint's episodes."""
        if self._num_episodes < state["num_episodes"] or self._num_steps < state["num_steps"]:
            raise ValueError(
                f"the checkpoint counted {state['num_episodes']} episodes and "
                f"{state['num_steps']} steps, but this replay has {self._num_episodes} and "
                f"{self._num_steps}: a different or emptied directory?"
            )
        self._rng.bit_generator.state = state["rng"]

    # --- helpers ----------------------------------------------------------------------------

    def _check(self, episode: Episode) -> None:
        """A clear error for a malformed episode, or one unlike those already stored."""
        layout, stored = _layout(episode, self.constant_keys), self._layout
        if stored is not None and layout != stored:
            differ = sorted({key for key, _ in layout.items() ^ stored.items()})
            raise ValueError(
                "the episode's (shape, dtype) differ from the stored episodes' in "
                + ", ".join(f"{k!r}: {layout.get(k)} vs {stored.get(k)}" for k in differ)
            )
        self._layout = layout

    def _insert(self, episode: Episode) -> None:
        self._episodes.append(episode)
        self._lengths.append(episode_length(episode))
        self._stored_steps += self._lengths[-1]
        self._nbytes += _nbytes(episode)

    def _evict(self) -> None:
        while self._stored_steps > self.capacity and len(self._episodes) > 1:
            self._stored_steps -= self._lengths.pop(0)
            self._nbytes -= _nbytes(self._episodes.pop(0))

    def _save(self, episode: Episode) -> None:
        """Write to a temporary name, then rename: a file with an episode's name is whole."""
        path = self.directory / f"{self._next_index:09d}-{episode_length(episode)}.npz"
        with replacing(path) as temp, open(temp, "wb") as file:
            np.savez(file, **episode)
            file.flush()
            os.fsync(file.fileno())
        self._next_index += 1

    def _load(self) -> None:
        """Count every saved episode; read the newest that fit ``capacity`` into memory."""
        files = saved_episodes(self.directory)
        self._num_episodes = len(files)
        self._num_steps = sum(length for _, length, _ in files)
        self._next_index = files[-1][0] + 1 if files else 0
        keep, steps = len(files), 0
        while keep and (keep == len(files) or steps + files[keep - 1][1] <= self.capacity):
            keep -= 1
            steps += files[keep][1]
        for _, length, path in files[keep:]:
            try:
                with np.load(path, allow_pickle=False) as data:
                    episode = {key: data[key] for key in data.files}
            except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:
                # numpy reads random bytes as a pickle and would suggest allow_pickle=True
                what = "not an .npz archive" if type(error) is ValueError else error
                raise ValueError(
                    f"replay episode {path} is unreadable ({what}); the "
                    f"run in {self.directory.parent} cannot resume with it: restore the file from "
                    "a backup, or start over in another logdir"
                ) from error
            if INSTRUCTION in episode:
                episode[INSTRUCTION] = str(episode[INSTRUCTION])
            if episode_length(episode) != length:
                raise ValueError(f"{path} holds {episode_length(episode)} steps, not {length}")
            self._check(episode)
            self._insert(episode)


class VLMRelabeler:
    """A :class:`Replay` relabel hook: the VLM reward of every entry of a finished episode in
    one batched pass, as ``episode[key]`` (the env's ``reward`` is kept).

    ``episode[key][t]`` scores frame ``t`` given frames ``0..t`` (entry 0 scores the reset frame).
    """

    def __init__(
        self, model: RewardModel, frame_key: str = "image_front", key: str = "vlm_reward"
    ) -> None:
        self.model = model
        self.frame_key = frame_key
        self.key = key

    def __call__(self, episode: Episode) -> Episode:
        rewards = relabel_episode(self.model, episode[self.frame_key], episode[INSTRUCTION])
        return {**episode, self.key: rewards}
