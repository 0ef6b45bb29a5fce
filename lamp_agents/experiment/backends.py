"""Where an experiment's units run: one loop, :func:`run_units`, over a :class:`Backend` that
submits a unit and waits for some to end.

The backends differ only in those two steps: :class:`LocalBackend` submits to a pool of spawned
worker processes on this machine; :class:`~lamp_agents.experiment.ray_backend.RayBackend`
submits Ray tasks, to a local Ray instance or a cluster. A backend that ``chains`` takes a run
before its pretraining has ended, with the pretraining's handle as a dependency (Ray starts the
run once it is done); for the others the loop submits a pretraining's runs once it has ended.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from lamp_agents.experiment.grid import Pretraining, Run, start_order
from lamp_agents.experiment.storage import hold_worker_lock
from lamp_agents.experiment.units import AgentSpec, StepFile, Unit, run_unit, worker_setup

BACKENDS = ("local", "ray")
POLL_SECONDS = 0.5  # how often the progress bar is refreshed from the units' step files


class Backend:
    """Runs units somewhere: ``submit`` one, ``wait`` for some to end, read each ``outcome``.

    Used as a context manager: entering starts its workers, leaving stops them.
    """

    chains = False  # whether submit takes a run whose pretraining has not ended (``after``)

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, *exc_info: object) -> None:
        return None

    def submit(self, unit: Unit, after: Any = None) -> Any:
        """Start ``unit``; returns its handle. ``after``: its pretraining's handle (chaining
        backends only)."""
        raise NotImplementedError

    def wait(self, handles: list[Any], timeout: float) -> Iterable[Any]:
        """The handles among ``handles`` whose units have ended, within ``timeout`` seconds."""
        raise NotImplementedError

    def outcome(self, handle: Any) -> str | None:
        """None where an ended unit succeeded; its failure, to report once every other unit has
        ended; or the unit's error, raised here."""
        raise NotImplementedError

    def failed(self, failures: list[str]) -> Exception:
        """The error that reports the failures :meth:`outcome` returned."""
        return RuntimeError(f"{len(failures)} unit(s) failed:\n" + "\n".join(failures))


def run_units(
    backend: Backend,
    waiting: dict[Pretraining, list[Run]],
    ready: list[Run],
    bar: tqdm,
    on_done: Callable[[Unit], None],
    step_file: Callable[[Unit], Path],
) -> None:
    """Pretrain ``waiting``'s keys and train every run (``ready`` at once, the others after
    their pretraining) on ``backend``; the units' step files move ``bar``, ``on_done`` gets
    each pretraining and run that ends well."""
    pending: dict[Any, Unit] = {}
    counted: list[Path] = []  # the step files of the units started in this call

    def submit(unit: Unit, after: Any = None) -> Any:
        handle = backend.submit(unit, after)
        pending[handle] = unit
        counted.append(step_file(unit))
        return handle

    def refresh() -> None:
        bar.update(sum(StepFile.read(path) for path in counted) - bar.n)

    for unit in start_order(waiting, ready):
        handle = submit(unit)
        if isinstance(unit, Pretraining) and backend.chains:
            for run in waiting[unit]:
                submit(run, after=handle)
    failures: list[str] = []
    while pending:
        ended = backend.wait(list(pending), POLL_SECONDS)
        refresh()
        for handle in ended:
            unit = pending.pop(handle)
            failure = backend.outcome(handle)
            if failure is not None:
                failures.append(f"{unit.name}: {failure}")
                continue
            on_done(unit)
            if isinstance(unit, Pretraining) and not backend.chains:
                for run in waiting[unit]:
                    submit(run)
    refresh()
    if failures:
        raise backend.failed(failures)


def _exit_with_driver(driver: int, lock: Any) -> None:
    """Exit as soon as the driver is gone (a killed driver's workers are reparented)."""
    while os.getppid() == driver:
        time.sleep(0.2)
    lock.close()
    os._exit(1)


def _init_worker(logdir: Path, driver: int) -> None:
    if os.getppid() != driver:  # orphaned before it even started
        os._exit(1)
    worker_setup()
    lock = hold_worker_lock(logdir)
    threading.Thread(target=_exit_with_driver, args=(driver, lock), daemon=True).start()


class LocalBackend(Backend):
    """``workers`` spawned worker processes on this machine (torch and pybullet start clean),
    one torch thread each, that exit within 0.2 s of a killed driver; a unit's error is raised
    in the driver."""

    def __init__(self, spec: AgentSpec, logdir: Path, workers: int) -> None:
        self.spec, self.logdir, self.workers = spec, logdir, workers
        self.pool: ProcessPoolExecutor | None = None

    def __enter__(self) -> LocalBackend:
        self.pool = ProcessPoolExecutor(
            self.workers, mp_context=get_context("spawn"), initializer=_init_worker,
            initargs=(self.logdir, os.getpid()),
        )  # fmt: skip
        return self

    def __exit__(self, *exc_info: object) -> None:
        assert self.pool is not None
        self.pool.shutdown(wait=True)

    def submit(self, unit: Unit, after: Any = None) -> Future:
        assert self.pool is not None, "use the backend as a context manager"
        return self.pool.submit(run_unit, self.spec, unit, self.logdir)

    def wait(self, handles: list[Any], timeout: float) -> Iterable[Any]:
        completed, _ = wait(handles, timeout=timeout, return_when=FIRST_COMPLETED)
        return completed

    def outcome(self, handle: Any) -> str | None:
        handle.result()  # re-raises a worker's error here
        return None


__all__ = ["BACKENDS", "POLL_SECONDS", "Backend", "LocalBackend", "run_units"]
