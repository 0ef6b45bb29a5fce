"""Every ``lamp`` command the README and the docs pages show still parses, and names presets
and fields its agent has; every Python snippet there still compiles."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from lamp_agents.cli import build_parser
from lamp_agents.common import commands

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")),
         *sorted((ROOT / "docs" / "agents").glob("*.md"))]  # fmt: skip
BLOCK = re.compile(r"```(bash|python)\n(.*?)```", re.S)


def _blocks(kind: str) -> list[tuple[str, str]]:
    return [(page.relative_to(ROOT).as_posix(), text) for page in PAGES
            for found, text in BLOCK.findall(page.read_text()) if found == kind]  # fmt: skip


def _commands() -> list[tuple[str, str]]:
    found = []
    for page, text in _blocks("bash"):
        for line in text.replace("\\\n", " ").splitlines():
            line = line.split(" #")[0].strip()
            if line.startswith("lamp "):
                found.append((page, line))
    return found


COMMANDS = _commands()


def test_the_pages_show_commands_of_every_agent_command() -> None:
    shown = {shlex.split(line)[1] for _, line in COMMANDS}
    assert {"train", "pretrain", "finetune", "experiment", "plot", "diagnose"} <= shown
    agents = {word for _, line in COMMANDS for word in re.findall(r"--agent (\S+)", line)}
    assert {"mwm", "ppo"} <= agents


@pytest.mark.parametrize(("page", "line"), COMMANDS, ids=[line for _, line in COMMANDS])
def test_a_documented_command_parses(page, line) -> None:
    args = build_parser().parse_args(shlex.split(line)[1:])
    if args.command in ("train", "pretrain"):
        args.agent = args.agent or "feature-sac"
        commands.config(args)  # its preset and --set fields are the agent's


@pytest.mark.parametrize(("page", "text"), _blocks("python"))
def test_a_documented_python_snippet_compiles(page, text) -> None:
    compile(text, page, "exec")
