"""Import a module with the process's stdout and stderr file descriptors pointed at /dev/null,
for C extensions that print on import (pybullet writes its build time to stderr)."""

from __future__ import annotations

import ctypes
import importlib
import os
import sys
from types import ModuleType


def quiet_import(name: str) -> ModuleType:
    """``importlib.import_module(name)`` with file descriptors 1 and 2 silenced meanwhile;
    exceptions propagate as usual."""
    if name in sys.modules:
        return sys.modules[name]
    for stream in (sys.stdout, sys.stderr):
        if stream is not None:
            stream.flush()
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        return importlib.import_module(name)
    finally:
        ctypes.CDLL(None).fflush(None)  # C stdio buffers go to /dev/null, not the restored fds
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, null):
            os.close(fd)
