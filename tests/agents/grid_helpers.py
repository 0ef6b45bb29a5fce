"""The tiny experiment grid the experiment and Ray tests share: its command, its checks, and
one launch that is SIGKILLed once a run is done (and, if asked, another unit is part way, past
its first checkpoint) and then rerun to the end."""

import contextlib
import csv
import io
import signal
import subprocess
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from lamp_agents.cli import main
from lamp_agents.common.runs import CURVE_FILE, DONE_FILE
from tests.deadlines import deadline, seconds

TASK = "LampReachTarget-v0"
FEW_REPS = ["--bootstrap-reps", "100"]  # coarse intervals, in a second instead of ten
RUNS = {("scratch", TASK, "0"), ("lamp", TASK, "0")}
ARGS = ["experiment", "--preset", "tiny", "--tasks", TASK, "--arms", "scratch", "lamp"]
ARGS += ["--seeds", "0", "--workers", "1", "--no-progress", *FEW_REPS]


def rows(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def run_cli(logdir: Path) -> None:
    """The grid's command in this process (no worker pool: spawning one costs seconds)."""
    assert main([*ARGS, "--workers", "0", "--logdir", str(logdir)]) == 0


def run_key(row: dict[str, str]) -> tuple[str, str, str]:
    return (row["arm"], row["task"], row["seed"])


def assert_one_curve_per_run(logdir: Path) -> None:
    results = rows(logdir / "results.csv")
    keys = Counter((r["arm"], r["task"], r["seed"], r["step"]) for r in results)
    assert max(keys.values()) == 1, "duplicated steps"
    assert {k[:3] for k in keys} == RUNS
    done = Counter(map(run_key, rows(logdir / "runs_done.csv")))
    assert done == Counter(RUNS), "every run marked done exactly once"


def children(pid: int) -> set[int]:
    """Live child processes of ``pid`` (Linux /proc)."""
    found = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue  # exited meanwhile
        if int(fields[1]) == pid:
            found.add(int(stat.parent.name))
    return found


def alive(pid: int) -> bool:
    """Running, not exited (an unreaped zombie counts as exited)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def part_way(logdir: Path) -> dict[Path, list[dict[str, str]]]:
    """The curves of the units that have a checkpoint but have not ended, by folder."""
    return {
        folder: rows(folder / CURVE_FILE)
        for folder in logdir.glob("*/*")
        if (folder / "model.zip").is_file() and not (folder / DONE_FILE).exists()
        and rows(folder / CURVE_FILE)
    }  # fmt: skip


def launch_until_a_run_is_done(
    command: list[str], logdir: Path, timeout: float, mid_unit: bool = False
):
    """Start ``command`` and return its still running process once a run is marked done (and,
    with ``mid_unit``, another unit is part way)."""
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    limit = deadline(timeout)
    while not rows(logdir / "runs_done.csv") or (mid_unit and not part_way(logdir)):
        assert process.poll() is None, "the experiment ended before the moment to kill it"
        assert time.monotonic() < limit, "no run finished in time"
        time.sleep(0.02)
    return process


@dataclass
class Killed:
    """What the killed first launch left behind, and the rerun's output."""

    logdir: Path
    done: list[dict[str, str]]  # runs_done.csv at the kill
    results: list[dict[str, str]]  # results.csv at the kill
    models: dict[Path, int]  # a finished run's finetuned model -> mtime at the kill
    orphans_left: set[int]  # the killed driver's workers still running 5 s after the kill
    rerun_stdout: str
    part_way: dict[Path, list[dict[str, str]]]  # the curves of the units killed part way


def kill_then_rerun(
    logdir: Path, *extra: str, first_run_within: float = 180, rerun_here: bool = False,
    mid_unit: bool = False,
) -> Killed:  # fmt: skip
    """Launch the tiny grid (``ARGS`` + ``extra``), SIGKILL it once a run is done (and, with
    ``mid_unit``, another unit is past its first checkpoint), rerun the same command to the
    end: in a process of its own, or (``rerun_here``, no ``extra``) in this one without a
    worker pool, which resumes the same way without the pool's start-up."""
    command = [sys.executable, "-m", "lamp_agents.cli", *ARGS, *extra, "--logdir", str(logdir)]
    first = launch_until_a_run_is_done(command, logdir, first_run_within, mid_unit)
    workers = children(first.pid)
    first.send_signal(signal.SIGKILL)
    first.wait()
    done, results = rows(logdir / "runs_done.csv"), rows(logdir / "results.csv")
    models = {path: path.stat().st_mtime_ns for path in (logdir / "runs").glob("*/model.zip")
              if (path.parent / DONE_FILE).exists()}  # fmt: skip
    limit = deadline(5)
    while any(map(alive, workers)) and time.monotonic() < limit:
        time.sleep(0.1)
    orphans = set(filter(alive, workers))
    killed_part_way = part_way(logdir)  # as the rerun finds them, the workers gone
    if rerun_here:
        assert not extra
        with contextlib.redirect_stdout(io.StringIO()) as out:
            run_cli(logdir)
        return Killed(logdir, done, results, models, orphans, out.getvalue(), killed_part_way)
    rerun = subprocess.run(command, capture_output=True, text=True, timeout=seconds(300))
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    return Killed(logdir, done, results, models, orphans, rerun.stdout, killed_part_way)
