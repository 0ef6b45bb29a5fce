"""Checks of the envs' constructor arguments, each a ValueError that names the argument."""

from __future__ import annotations

from typing import Any

import numpy as np


def check_int(name: str, value: Any, low: int, high: int) -> None:
    """``value`` is an integer (not a bool, a float or a string) in ``[low, high]``."""
    integer = isinstance(value, int | np.integer) and not isinstance(value, bool)
    if not integer or not low <= value <= high:
        raise ValueError(f"{name} must be an integer from {low} to {high}, got {value!r}")


__all__ = ["check_int"]
