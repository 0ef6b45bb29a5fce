import errno
from pathlib import Path

import pytest
import torch

from lamp_agents.common.files import replacing


def test_a_write_that_fails_keeps_the_old_file_and_says_disk(tmp_path, monkeypatch):
    path = tmp_path / "checkpoint.pt"
    torch.save({"step": 1}, path)

    def full_disk(obj, file):  # what torch's zip writer raises on a full disk
        Path(file).write_bytes(b"partial")
        raise RuntimeError("[enforce fail at inline_container.cc:858] file write failed")

    monkeypatch.setattr(torch, "save", full_disk)
    with pytest.raises(OSError, match="disk has .* MiB free") as error, replacing(path) as tmp:
        torch.save({"step": 2}, tmp)
    assert "the previous version is unchanged" in str(error.value)
    assert isinstance(error.value.__cause__, RuntimeError)
    assert torch.load(path, weights_only=True) == {"step": 1}
    assert not (tmp_path / "checkpoint.pt.tmp").exists()


def test_a_whole_write_replaces_the_file(tmp_path):
    path = tmp_path / "x.bin"
    with replacing(path) as tmp:
        tmp.write_bytes(b"new")
    assert path.read_bytes() == b"new" and list(tmp_path.iterdir()) == [path]
    with pytest.raises(OSError) as error, replacing(tmp_path / "none" / "y.bin") as tmp:
        tmp.write_bytes(b"y")  # the folder does not exist
    assert error.value.errno in (errno.ENOENT, errno.ENOSPC)
    assert "none/y.bin" in str(error.value) and "nothing was replaced" in str(error.value)
