"""One process per logdir: an exclusive ``flock`` on ``LOGDIR/.lock`` for as long as a command
writes there, so a second command on the same logdir is refused instead of overwriting episodes
and doubling every metrics row (the lock dies with its process, kill -9 included)."""

from __future__ import annotations

import fcntl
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


@contextmanager
def hold_logdir(logdir: str | Path) -> Iterator[Path]:
    """Create ``logdir`` and hold it exclusively, or raise :class:`LogdirInUse`."""
    logdir = Path(logdir)
    if logdir.exists() and not logdir.is_dir():
        raise NotADirectoryError(f"logdir {logdir} is a file, not a folder")
    logdir.mkdir(parents=True, exist_ok=True)
    with open(logdir / LOCK_FILE, "a") as file:
        try:
            lock(file, fcntl.LOCK_EX)
        except BlockingIOError:
            raise LogdirInUse(
                f"another lamp process is using {logdir}: wait for it or pass another --logdir"
            ) from None
        yield logdir


__all__ = ["LOCK_FILE", "LogdirInUse", "hold_logdir", "lock"]
