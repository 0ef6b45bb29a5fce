"""One process per logdir: an exclusive ``flock`` on ``LOGDIR/.lock`` for as long as a command
writes there, so a second command on the same logdir is refused instead of overwriting episodes
and doubling every metrics row (the lock dies with its process, kill -9 included)."""

from __future__ import annotations

import fcntl
import json
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

LOCK_FILE = ".lock"


class LogdirInUse(RuntimeError):
    """Another process holds the logdir."""


def lock(file: IO[str], mode: int, waiting: str | None = None) -> None:
    """``flock(file, mode)``: with ``waiting``, say why on stderr and wait; without, refuse."""
    try:
        fcntl.flock(file, mode | fcntl.LOCK_NB)
    except BlockingIOError:
        if waiting is None:
            raise
        print(f"waiting: {waiting}", file=sys.stderr, flush=True)
        fcntl.flock(file, mode)


# What marks a lamp experiment's logdir (lamp_agents.experiment.storage writes them): its
# driver's lock, or its runs' tables.
DRIVER_LOCK, RESULTS_FILE, RUNS_DONE_FILE = ".driver.lock", "results.csv", "runs_done.csv"
# Files only one agent's run left in its logdir before every run's config.json named its agent.
OLD_RUN_FILES = (("mwm", ("checkpoint.pt", "metrics.csv")), ("feature-sac", ("model.zip",)))


def is_experiment_logdir(path: str | Path) -> bool:
    """Whether ``path`` is a ``lamp experiment`` logdir (begun: its driver's lock; or its runs'
    tables)."""
    marks = (DRIVER_LOCK, RESULTS_FILE, RUNS_DONE_FILE)
    return any((Path(path) / name).is_file() for name in marks)


def logdir_kind(logdir: str | Path) -> str | None:
    """What a folder holds: ``"experiment"``, an agent's run (``"feature-sac"``, ``"mwm"``,
    ``"ppo"``: its ``config.json`` says), or ``None`` (nothing of lamp's)."""
    logdir = Path(logdir)
    if is_experiment_logdir(logdir):
        return "experiment"
    try:
        saved = json.loads((logdir / "config.json").read_text())
    except (OSError, ValueError):
        saved = None
    if isinstance(saved, dict) and isinstance(saved.get("agent"), str):
        return saved["agent"]
    for agent, names in OLD_RUN_FILES:  # a run of an older lamp, without config.json
        if any((logdir / name).exists() for name in names):
            return agent
    return None


def _check_not_foreign(logdir: Path, kind: str | None) -> None:
    """A ValueError where ``logdir`` is a folder holding files but nothing of lamp's (``kind``
    None): refused before anything, a lock file included, is written there."""
    if not logdir.is_dir() or kind is not None:
        return
    others = sorted(path.name for path in logdir.iterdir() if path.name != LOCK_FILE)
    if others:
        shown = ", ".join(others[:3]) + (", ..." if len(others) > 3 else "")
        raise ValueError(
            f"{logdir} holds files of no lamp run or experiment ({shown}): give another --logdir"
        )


def check_run_logdir(logdir: str | Path, agent: str | None = None) -> None:
    """A ValueError if ``logdir`` is an experiment's, another agent's run's (given ``agent``) or
    a folder of files that are not lamp's: a run there would overwrite or mix with its files."""
    kind = logdir_kind(logdir)
    if kind == "experiment":
        raise ValueError(
            f"{logdir} is a lamp experiment's logdir (its runs have their own folders in it): "
            "give this run another --logdir"
        )
    _check_not_foreign(Path(logdir), kind)
    if agent is not None and kind not in (None, agent):
        raise ValueError(
            f"{logdir} holds a {kind} agent's run: give this {agent} run another --logdir"
        )


def check_experiment_logdir(logdir: str | Path) -> None:
    """A ValueError if ``logdir`` is a file, an agent's run or a folder of files that are not
    lamp's: an experiment there would mix its runs with them."""
    logdir = Path(logdir)
    if logdir.exists() and not logdir.is_dir():
        raise ValueError(f"logdir {logdir} is a file, not a folder")
    kind = logdir_kind(logdir)
    if kind not in (None, "experiment"):
        raise ValueError(
            f"{logdir} holds a {kind} agent's run, not an experiment: pass another --logdir"
        )
    _check_not_foreign(logdir, kind)


@contextmanager
def hold_logdir(logdir: str | Path) -> Iterator[Path]:
    """Create ``logdir`` and hold it exclusively, or raise :class:`LogdirInUse` (or a
    ValueError where it is an experiment's logdir, :func:`check_run_logdir`)."""
    logdir = Path(logdir)
    if logdir.exists() and not logdir.is_dir():
        raise NotADirectoryError(f"logdir {logdir} is a file, not a folder")
    check_run_logdir(logdir)
    logdir.mkdir(parents=True, exist_ok=True)
    with open(logdir / LOCK_FILE, "a") as file:
        try:
            lock(file, fcntl.LOCK_EX)
        except BlockingIOError:
            raise LogdirInUse(
                f"another lamp process is using {logdir}: wait for it or pass another --logdir"
            ) from None
        yield logdir


__all__ = [
    "DRIVER_LOCK",
    "LOCK_FILE",
    "RESULTS_FILE",
    "RUNS_DONE_FILE",
    "LogdirInUse",
    "check_experiment_logdir",
    "check_run_logdir",
    "hold_logdir",
    "is_experiment_logdir",
    "lock",
    "logdir_kind",
]
