"""Writing a run's files so that a failed write loses nothing: each file is written to a
temporary sibling and renamed over the old one only when whole. The CSV files (curves, logs,
an experiment's results) are all written here: appended a row at a time under a lock
(:func:`append_rows`), or rewritten whole through :func:`replacing` (:func:`write_rows`); so
are the JSON and Markdown files a run or a report writes whole (:func:`write_text`).

A full disk surfaces from NumPy, torch's zip writer or SB3 as an ``OSError`` or a bare
``RuntimeError("... file write failed")``; :func:`replacing` turns either into one
``OSError`` that names the file, the free space left on its disk, and that the previous
version is intact.
"""

from __future__ import annotations

import csv
import errno
import fcntl
import os
import shutil
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

MiB = 2**20


@contextmanager
def replacing(path: str | Path, per_process: bool = False) -> Iterator[Path]:
    """``with replacing(path) as tmp:`` write ``tmp``; on leaving, ``tmp`` replaces ``path``.
    ``per_process``: a temporary name of this process's own, where two processes may write the
    same file at once (the last whole one wins)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp" if per_process else path.name + ".tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    except (OSError, RuntimeError) as error:
        tmp.unlink(missing_ok=True)
        free = _free_bytes(path.parent)
        kept = "the previous version is unchanged" if path.exists() else "nothing was replaced"
        raise OSError(
            errno.ENOSPC if free < 64 * MiB else getattr(error, "errno", None) or errno.EIO,
            f"could not write {path} ({error}); its disk has {free / MiB:.0f} MiB free "
            f"(a full disk fails this way: free some space and run the command again, it "
            f"resumes); {kept}",
        ) from error


def write_text(path: str | Path, text: str) -> None:
    """Replace ``path`` by a file holding ``text``, atomically (:func:`replacing`)."""
    with replacing(path) as tmp:
        tmp.write_text(text)


def append_rows(path: Path, columns: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> None:
    """Append rows (header first if the file is new) under an exclusive lock, flushed at once;
    keys outside ``columns`` are ignored."""
    with open(path, "a", newline="") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            writer = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
            if f.tell() == 0:
                writer.writeheader()
            writer.writerows(rows)
            f.flush()
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def read_rows(path: Path) -> list[dict[str, str]]:
    """A CSV file's rows as dicts ([] if the file does not exist)."""
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def write_rows(path: Path, columns: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> None:
    """Replace ``path`` by a CSV file of ``rows`` (header first), atomically (:func:`replacing`)."""
    with replacing(path) as tmp, tmp.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)


def _free_bytes(folder: Path) -> int:
    """Free space on the disk ``folder`` is (or would be) on."""
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    return shutil.disk_usage(folder).free


__all__ = ["append_rows", "read_rows", "replacing", "write_rows", "write_text"]
