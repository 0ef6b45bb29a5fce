"""An experiment's logdir: its CSV files, its configuration and its locks.

    config.json       the experiment's budget and agent (a logdir refuses runs of another one)
    results.csv       (arm, task, seed, step, success_rate, return): every evaluation of every
                      finished run, appended when the run ends
    runs_done.csv     (arm, task, seed, steps, seconds): the finished runs
    pretrain/NAME/, runs/NAME/   each pretraining's and run's own agent logdir

A run's rows and its done mark are written after it ends, from its own ``curve.csv``; a
restart drops rows without a done mark (a kill between the two writes), and each unfinished
unit resumes in its folder from its last checkpoint (the run contract,
:mod:`lamp_agents.common.runs`, which also drops the curve rows evaluated past that checkpoint):
a run's rows are written once, when it ends, so every run ends with exactly one curve, however
often it was killed. One driver at a time holds ``.driver.lock``; a new driver waits on
``.workers.lock`` until a killed driver's workers are gone.
"""

from __future__ import annotations

import fcntl
import json
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

from lamp_agents.common.files import append_rows, read_rows, write_rows, write_text
from lamp_agents.common.locks import DRIVER_LOCK, RESULTS_FILE, RUNS_DONE_FILE, lock
from lamp_agents.common.runs import CONFIG_FILE, MAY_DIFFER

RESULT_COLUMNS = ("arm", "task", "seed", "step", "success_rate", "return")
DONE_COLUMNS = ("arm", "task", "seed", "steps", "seconds")
WORKER_LOCK, RECORD_LOCK = ".workers.lock", ".record.lock"


def row_key(row: dict[str, str]) -> tuple[str, str, int]:
    return (row["arm"], row["task"], int(row["seed"]))


def finished_runs(logdir: Path) -> set[tuple[str, str, int]]:
    """The (arm, task, seed) of every run marked done in ``runs_done.csv``."""
    return {row_key(row) for row in read_rows(logdir / RUNS_DONE_FILE)}


def drop_unfinished_rows(logdir: Path) -> int:
    """Remove the rows of runs not marked done; returns how many were dropped. The file is
    rewritten atomically, so a kill here loses nothing."""
    done = finished_runs(logdir)
    return _rewrite_results(logdir, lambda row: row_key(row) in done)


def record_run(
    logdir: Path, who: dict[str, Any], curve: Sequence[dict[str, Any]], done: dict[str, Any]
) -> bool:
    """Append a finished run's evaluation rows and its done mark, once: under one lock, a run
    already marked done is not recorded again (an attempt retried after its node was thought
    lost may finish twice) and stray rows of an earlier unmarked attempt are dropped first.
    Returns whether the run was recorded by this call."""
    with open(logdir / RECORD_LOCK, "a") as guard:
        fcntl.flock(guard, fcntl.LOCK_EX)
        key = row_key({k: str(v) for k, v in who.items()})
        if key in finished_runs(logdir):
            return False
        _rewrite_results(logdir, lambda row: row_key(row) != key)
        append_rows(logdir / RESULTS_FILE, RESULT_COLUMNS, [{**who, **row} for row in curve])
        append_rows(logdir / RUNS_DONE_FILE, DONE_COLUMNS, [{**who, **done}])
        return True


def _rewrite_results(logdir: Path, keep: Callable[[dict[str, str]], bool]) -> int:
    """Keep only the result rows ``keep`` accepts (atomically); returns how many were dropped."""
    path = logdir / RESULTS_FILE
    rows = read_rows(path)
    kept = [row for row in rows if keep(row)]
    if len(kept) < len(rows):
        write_rows(path, RESULT_COLUMNS, kept)
    return len(rows) - len(kept)


def claim_config(logdir: Path, settings: dict[str, Any]) -> None:
    """Record ``settings`` in ``config.json``, or raise a ValueError naming what differs from
    the settings its runs were made with (their curves would be mixed). The device may differ,
    as a run's may (:data:`~lamp_agents.common.runs.MAY_DIFFER`): a grid started on a CPU can
    go on on a GPU."""
    path = logdir / CONFIG_FILE
    ours = json.loads(json.dumps(settings))  # as it loads back: tuples as lists
    if path.exists():
        saved = json.loads(path.read_text())
        keys = (saved.keys() | ours.keys()) - set(MAY_DIFFER)
        changed = sorted(k for k in keys if saved.get(k) != ours.get(k))
        if changed:
            raise ValueError(
                f"{logdir} holds runs of another configuration ({', '.join(changed)} differ, see "
                f"{path}); pass another --logdir"
            )
    write_text(path, json.dumps(ours, indent=1) + "\n")


@contextmanager
def own_logdir(logdir: Path) -> Iterator[None]:
    """Hold the logdir against other drivers, after the workers of a killed driver have exited."""
    with open(logdir / DRIVER_LOCK, "a") as driver:
        lock(driver, fcntl.LOCK_EX, f"another lamp experiment is running in {logdir}")
        with open(logdir / WORKER_LOCK, "a") as workers:
            lock(workers, fcntl.LOCK_EX, f"the workers of a killed run in {logdir} are exiting")
        yield


def hold_worker_lock(logdir: Path) -> IO[str]:
    """A worker's shared hold on ``.workers.lock``, for as long as the returned file is open."""
    file = open(logdir / WORKER_LOCK, "a")  # noqa: SIM115  (the caller keeps it open)
    fcntl.flock(file, fcntl.LOCK_SH)
    return file


__all__ = [
    "DONE_COLUMNS",
    "RESULTS_FILE",
    "RESULT_COLUMNS",
    "RUNS_DONE_FILE",
    "claim_config",
    "drop_unfinished_rows",
    "finished_runs",
    "hold_worker_lock",
    "record_run",
    "own_logdir",
    "read_rows",
]
