"""The unit of work of an experiment: one pretraining or one run, as a worker executes it (a
local worker process or a Ray task), and the files it leaves in the experiment's logdir.

Every backend (:mod:`lamp_agents.experiment.backends`) runs these same two functions,
:func:`pretrain_job` and :func:`train_run`; they report their env steps to a sink (the driver's
progress bar in-process, else a :class:`StepFile` the driver reads).

A unit's folder is a run logdir of the run contract (:mod:`lamp_agents.common.runs`), so a unit
killed with its experiment resumes from its last checkpoint when the experiment is re-run, and
one that had ended there is not trained again. A folder the contract cannot resume (a run of an
older lamp, or of other agent settings) is emptied and its unit started over, saying so.
"""

from __future__ import annotations

import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lamp_agents.common.runs import CURVE_FILE, OtherRun, read_curve
from lamp_agents.experiment.grid import ExperimentConfig, Pretraining, Run
from lamp_agents.experiment.runners import AgentRunner
from lamp_agents.experiment.storage import record_run

PRETRAINED_MARK = "DONE"  # written into a pretraining's folder once it has ended
STEPS_FILE = ".steps"  # a job's env steps so far, for the driver's progress bar
REPORT_EVERY = 64  # env steps a job batches before it reports them

Unit = Pretraining | Run


@dataclass(frozen=True)
class AgentSpec:
    """Which agent, and how: everything a worker needs to build its runner."""

    name: str
    config: ExperimentConfig
    overrides: dict[str, Any] = field(default_factory=dict)
    reward_checkpoints: dict[str, str] = field(default_factory=dict)
    tune_instruction: int = 0
    device: str = "cpu"

    def runner(self) -> AgentRunner:
        return AgentRunner(
            self.name, self.config, overrides=self.overrides,
            reward_checkpoints=self.reward_checkpoints, tune_instruction=self.tune_instruction,
            device=self.device,
        )  # fmt: skip


def pretrain_folder(logdir: Path, job: Pretraining) -> Path:
    return logdir / "pretrain" / job.name


def run_folder(logdir: Path, run: Run) -> Path:
    return logdir / "runs" / run.name


def steps_file(logdir: Path, unit: Unit) -> Path:
    """The file a unit running in a worker counts its env steps into."""
    folder = run_folder(logdir, unit) if isinstance(unit, Run) else pretrain_folder(logdir, unit)
    return folder / STEPS_FILE


def is_pretrained(logdir: Path, job: Pretraining) -> bool:
    return (pretrain_folder(logdir, job) / PRETRAINED_MARK).exists()


class StepFile:
    """Counts a job's env steps into a file its driver reads (no IPC to outlive anyone)."""

    def __init__(self, path: Path) -> None:
        self.path, self.total = path, 0

    def __call__(self, steps: int) -> None:
        self.total += steps
        self.path.write_text(str(self.total))

    @staticmethod
    def read(path: Path) -> int:
        try:
            return int(path.read_text())
        except (OSError, ValueError):  # not written yet, or caught mid-write
            return 0


class _Reporter:
    """Batches env-step reports for ``sink`` (a bar's ``update``, or a :class:`StepFile`)."""

    def __init__(self, sink: Callable[[int], object]) -> None:
        self.sink, self.pending, self.total = sink, 0, 0

    def __call__(self, steps: int) -> None:
        self.pending += steps
        self.total += steps
        if self.pending >= REPORT_EVERY:
            self.flush()

    def flush(self) -> None:
        if self.pending:
            self.sink(self.pending)
            self.pending = 0

    def ended(self, steps: int) -> None:
        """The unit has ended at its budget of ``steps``: the steps an earlier attempt made
        (a resumed unit reports only its own) are counted now, so the bar ends at its total."""
        self(max(steps - self.total, 0))
        self.flush()


def _attempt(folder: Path, unit: Callable[[], None]) -> None:
    """Run ``unit`` in ``folder``, resuming what a killed attempt left there; where the run
    contract cannot resume it (:class:`~lamp_agents.common.runs.OtherRun`), empty the folder
    and start the unit over."""
    folder.mkdir(parents=True, exist_ok=True)
    try:
        unit()
    except OtherRun as error:
        print(f"{error}: its unit starts over", file=sys.stderr, flush=True)
        shutil.rmtree(folder)
        folder.mkdir(parents=True)
        unit()


def pretrain_job(
    spec: AgentSpec, job: Pretraining, logdir: Path, sink: Callable[[int], object] | None = None
) -> Pretraining:
    """One pretraining, marked done in its folder once it has ended; its env steps go to
    ``sink`` (default: the folder's step file)."""
    folder = pretrain_folder(logdir, job)
    report = _Reporter(sink or StepFile(folder / STEPS_FILE))
    _attempt(folder, lambda: spec.runner().pretrain(job, folder, report))
    report.ended(spec.config.pretrain_steps)
    (folder / PRETRAINED_MARK).write_text("")
    return job


def train_run(
    spec: AgentSpec, run: Run, logdir: Path, sink: Callable[[int], object] | None = None
) -> Run:
    """One run, resumed where a killed attempt left it; its evaluations go to
    ``results.csv``, then it is marked done (:func:`~lamp_agents.experiment.storage.record_run`,
    once however often it is attempted)."""
    start = time.monotonic()
    folder = run_folder(logdir, run)
    pretrained = None if run.pretraining is None else pretrain_folder(logdir, run.pretraining)
    report = _Reporter(sink or StepFile(folder / STEPS_FILE))
    _attempt(folder, lambda: spec.runner().train(run, pretrained, folder, report))
    report.ended(spec.config.finetune_steps)
    curve = read_curve(folder)
    if not curve:
        raise RuntimeError(f"run {run.name} left no evaluations in {folder / CURVE_FILE}")
    who = {"arm": run.label, "task": run.task, "seed": run.seed}
    # a resumed run's curve counts the seconds of its earlier attempts too
    seconds = max(time.monotonic() - start, float(curve[-1]["seconds"]))
    done = {"steps": curve[-1]["step"], "seconds": round(seconds, 1)}
    record_run(logdir, who, curve, done)
    return run


def run_unit(spec: AgentSpec, unit: Unit, logdir: Path) -> Unit:
    """:func:`train_run` for a run, :func:`pretrain_job` for a pretraining (what a worker is
    handed)."""
    job = train_run if isinstance(unit, Run) else pretrain_job
    return job(spec, unit, logdir)


def worker_setup() -> None:
    """What a worker process (local or Ray) sets before its first job."""
    import torch
    from transformers.utils import logging as transformers_logging

    torch.set_num_threads(1)  # small networks on shared cores
    transformers_logging.disable_progress_bar()  # its "Loading weights" bar garbles ours


__all__ = [
    "PRETRAINED_MARK",
    "STEPS_FILE",
    "AgentSpec",
    "StepFile",
    "Unit",
    "is_pretrained",
    "pretrain_folder",
    "pretrain_job",
    "run_folder",
    "run_unit",
    "steps_file",
    "train_run",
    "worker_setup",
]
