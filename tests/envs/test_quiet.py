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


def test_quiet_import_silences_only_the_import():
    code = (
        "import os, sys\n"
        "from lamp_envs.quiet import quiet_import\n"
        "os.write(2, b'before\\n')\n"
        "quiet_import('pybullet')\n"
        "os.write(2, b'after\\n')\n"
        "print('out')\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0
    assert result.stderr == "before\nafter\n"
    assert result.stdout == "out\n"


def test_quiet_import_returns_the_module():
    assert quiet_import("json") is sys.modules["json"]


def test_quiet_fds_silences_c_stdout_only_meanwhile():
    """C-level printf output buffered inside the block is dropped, stderr is kept (V-HACD)."""
    code = (
        "import ctypes, os\n"
        "from lamp_envs.quiet import quiet_fds\n"
        "libc = ctypes.CDLL(None)\n"
        "with quiet_fds((1,)):\n"
        "    libc.printf(b'c inside\\n')\n"
        "    os.write(2, b'err inside\\n')\n"
        "print('after', flush=True)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0
    assert result.stdout == "after\n" and result.stderr == "err inside\n"
