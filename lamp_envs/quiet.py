"""Silencing C code that prints: the process's stdout and stderr file descriptors pointed at
/dev/null while it runs (pybullet writes its build time to stderr on import, V-HACD its
progress to stdout)."""

from __future__ import annotations

import contextlib
import ctypes
import importlib
import os
import sys
from collections.abc import Iterator
from types import ModuleType


@contextlib.contextmanager
def quiet_fds(fds: tuple[int, ...] = (1, 2)) -> Iterator[None]:
    """File descriptors ``fds`` (stdout and stderr) pointed at /dev/null meanwhile, C stdio
    buffers included; for C code that prints (pybullet on import, V-HACD as it decomposes)."""
    for stream in (sys.stdout, sys.stderr):
        if stream is not None:
            stream.flush()
    saved = [os.dup(fd) for fd in fds]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in fds:
            os.dup2(null, fd)
        yield
    finally:
        ctypes.CDLL(None).fflush(None)  # C stdio buffers go to /dev/null, not the restored fds
        for fd, copy in zip(fds, saved, strict=True):
            os.dup2(copy, fd)
        for fd in (*saved, null):
            os.close(fd)


def quiet_import(name: str) -> ModuleType:
    """``importlib.import_module(name)`` with file descriptors 1 and 2 silenced meanwhile;
    exceptions propagate as usual."""
    if name in sys.modules:
        return sys.modules[name]
    with quiet_fds():
        return importlib.import_module(name)
