"""argparse types of the ``lamp`` command line: each turns a word into a value, or says why it
cannot (an ``ArgumentTypeError``, which argparse prints with the option's name)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import NoReturn

from lamp_envs.arguments import checked, non_negative_int, positive_int
from lamp_envs.checks import check_choice
from lamp_envs.seeds import check_run_seed
from lamp_rewards import PROMPT_STYLES


def refuse(parser: argparse.ArgumentParser, message: str) -> NoReturn:
    """Exit with status 2 and ``message`` alone: a command refused once its line has parsed (a
    bad setting, a folder of another kind), which the message explains. ``parser.error`` would
    print the usage block first, as if the line were malformed."""
    parser.exit(2, f"{parser.prog}: error: {message}\n")


def run_seed(text: str) -> int:
    """argparse type: a run's seed, one of ``lamp_envs.seeds.RUN_SEEDS``."""
    try:
        return check_run_seed(non_negative_int(text))
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def prompt_style(text: str) -> int:
    """argparse type: one of the paper's prompt styles (1-6)."""
    value = non_negative_int(text)
    try:
        check_choice("prompt style", value, PROMPT_STYLES)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return value


def unit_interval(text: str) -> float:
    """argparse type: a number in [0, 1] (a weight such as LAMP's alpha)."""
    return checked(text, float, "a number", lambda value: 0 <= value <= 1, "in [0, 1]")


def folder(text: str) -> str:
    """argparse type: a folder's path, not empty (which would mean the current folder) and with
    no file where one of its folders would be (mkdir's bare ``[Errno 20]`` otherwise)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty path: give a folder")
    for parent in Path(text).parents:
        if parent.is_file():
            raise argparse.ArgumentTypeError(f"{parent} is a file, so {text} cannot be a folder")
    return text


def device_name(text: str) -> str:
    """argparse type: a torch device this machine has (``cpu``, ``cuda``, ``cuda:1``, ...)."""
    from lamp_agents.common.devices import check_device

    try:
        return check_device(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


__all__ = [
    "device_name", "folder", "non_negative_int", "positive_int", "prompt_style", "run_seed",
    "unit_interval",
]  # fmt: skip
