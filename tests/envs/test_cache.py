"""The envs' disk cache: files named by their content, written whole or not at all."""

from __future__ import annotations

from pathlib import Path

import pytest

from lamp_envs.cache import cached_text, write_atomically
from lamp_envs.robot import lowpoly_urdf


@pytest.fixture(autouse=True)
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("LAMP_ENVS_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


def test_a_failed_write_leaves_neither_the_file_nor_a_temporary(cache: Path) -> None:
    target = cache / "kind" / "file.bin"

    def half_then_fail(file) -> None:
        file.write(b"half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        write_atomically(target, half_then_fail)
    assert list(target.parent.iterdir()) == []
    write_atomically(target, lambda file: file.write(b"whole"))
    assert target.read_bytes() == b"whole" and list(target.parent.iterdir()) == [target]


def test_cached_text_is_named_by_its_content_and_written_once(cache: Path) -> None:
    first = cached_text("urdf", "<robot/>", ".urdf")
    assert first.parent == cache / "urdf" and first.suffix == ".urdf"
    assert first.read_text() == "<robot/>"
    mtime = first.stat().st_mtime_ns
    assert cached_text("urdf", "<robot/>", ".urdf") == first and first.stat().st_mtime_ns == mtime
    assert cached_text("urdf", "<robot name='b'/>", ".urdf") != first


def test_the_panda_urdf_lives_in_the_cache_not_a_new_temporary_folder(cache: Path) -> None:
    path = Path(lowpoly_urdf.__wrapped__())
    assert path.parent == cache / "urdf" and "<robot" in path.read_text()
    assert Path(lowpoly_urdf.__wrapped__()) == path  # the same file for every process
