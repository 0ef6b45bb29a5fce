"""Deadlines of the tests that wait on a subprocess or a thread.

Each wait polls for its event (a file, a row, a process's exit) and fails at once if the
process ends first; the deadline only stops a hung wait. Deadlines are given as the seconds the
wait may take on the CI machine, times ``LAMP_TEST_DEADLINE_FACTOR`` (default 5, for machines
several times slower: fewer cores, no AVX-512, emulated bf16).
"""

from __future__ import annotations

import math
import os
import time

FACTOR_VARIABLE = "LAMP_TEST_DEADLINE_FACTOR"


def factor() -> float:
    """The environment's deadline factor (a positive number; 5 if unset)."""
    text = os.environ.get(FACTOR_VARIABLE, "5")
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{FACTOR_VARIABLE} must be a positive number, got {text!r}")
    return value


def seconds(ci_seconds: float) -> float:
    """A wait's limit in seconds: ``ci_seconds`` (enough on CI) times the factor."""
    return ci_seconds * factor()


def deadline(ci_seconds: float) -> float:
    """The ``time.monotonic()`` by which a wait of ``ci_seconds`` on CI has failed."""
    return time.monotonic() + seconds(ci_seconds)
