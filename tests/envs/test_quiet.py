"""pybullet's build banner, printed by its C code on import, does not reach the terminal."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from lamp_envs.quiet import quiet_import


def test_lamp_help_starts_with_its_usage_line():
    lamp = Path(sys.executable).parent / "lamp"
    result = subprocess.run([lamp, "--help"], capture_output=True, text=True, check=True)
    assert result.stdout.splitlines()[0].startswith("usage: lamp")
    assert "pybullet build time" not in result.stdout + result.stderr


def python_output(*lines: str) -> tuple[str, str]:
    """(stdout, stderr) of a fresh Python running ``lines``, which must succeed."""
    result = subprocess.run(
        [sys.executable, "-c", "\n".join(lines)], capture_output=True, text=True
    )
    assert result.returncode == 0, result.stderr
    return result.stdout, result.stderr


def test_quiet_import_silences_only_the_import():
    out, err = python_output(
        "import os, sys",
        "from lamp_envs.quiet import quiet_import",
        "os.write(2, b'before\\n')",
        "quiet_import('pybullet')",
        "os.write(2, b'after\\n')",
        "print('out')",
    )
    assert err == "before\nafter\n" and out == "out\n"


def test_quiet_import_returns_the_module():
    assert quiet_import("json") is sys.modules["json"]


def test_quiet_fds_silences_c_stdout_only_meanwhile():
    """C-level printf output buffered inside the block is dropped, stderr is kept (V-HACD)."""
    out, err = python_output(
        "import ctypes, os",
        "from lamp_envs.quiet import quiet_fds",
        "with quiet_fds((1,)):",
        "    ctypes.CDLL(None).printf(b'c inside\\n')",
        "    os.write(2, b'err inside\\n')",
        "print('after', flush=True)",
    )
    assert out == "after\n" and err == "err inside\n"
