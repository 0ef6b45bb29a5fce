"""Checks of arguments, shared by the three packages: each a ValueError that names the
argument and, for a choice, the valid ones."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np


def check_int(name: str, value: Any, low: int, high: int) -> None:
    """``value`` is an integer (not a bool, a float or a string) in ``[low, high]``."""
    integer = isinstance(value, int | np.integer) and not isinstance(value, bool)
    if not integer or not low <= value <= high:
        raise ValueError(f"{name} must be an integer from {low} to {high}, got {value!r}")


def check_choices(kind: str, given: Iterable[Any], valid: Iterable[Any]) -> None:
    """Every one of ``given`` is among ``valid``, else ``unknown KIND 'x'; valid: a, b``.
    A bool is no choice among numbers (``True == 1`` would pass otherwise)."""
    valid = list(valid)
    bools_valid = any(isinstance(choice, bool) for choice in valid)
    unknown = [
        name for name in given
        if name not in valid or (isinstance(name, bool) and not bools_valid)
    ]  # fmt: skip
    if unknown:
        names = ", ".join(map(repr, unknown))
        raise ValueError(f"unknown {kind} {names}; valid: {', '.join(map(str, valid))}")


def check_choice(kind: str, value: Any, valid: Iterable[Any]) -> None:
    """``value`` is among ``valid``, else ``unknown KIND 'x'; valid: a, b``."""
    check_choices(kind, [value], valid)


__all__ = ["check_choice", "check_choices", "check_int"]
