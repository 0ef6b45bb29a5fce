"""argparse types for counts, shared by every command line of the three packages (the envs'
demo, the reward model's training scripts, ``lamp``): each turns a word into a value, or says
why it cannot (an ``ArgumentTypeError``, which argparse prints with the option's name)."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from typing import Any


def checked(
    text: str, kind: Callable[[str], Any], noun: str, ok: Callable[[Any], bool], rule: str
) -> Any:
    """``kind(text)`` if it parses (else "is not ``noun``") and passes ``ok`` (else "must be
    ``rule``"), as an argparse type's value or ``ArgumentTypeError``."""
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not {noun}") from None
    if not ok(value):
        raise argparse.ArgumentTypeError(f"must be {rule}, got {value:g}")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer > 0 (a step budget, an episode length, an interval)."""
    return checked(text, int, "an integer", lambda value: value > 0, "positive")


def non_negative_int(text: str) -> int:
    """argparse type: an integer >= 0 (a count that may be zero)."""
    return checked(text, int, "an integer", lambda value: value >= 0, ">= 0")


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0 (a learning rate, a scale)."""
    finite = lambda value: 0 < value < math.inf  # noqa: E731
    return checked(text, float, "a number", finite, "positive and finite")


__all__ = ["checked", "non_negative_int", "positive_float", "positive_int"]
