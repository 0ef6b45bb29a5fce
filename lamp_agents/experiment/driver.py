"""The driver: run every unfinished pretraining and run of a grid, in worker processes, with one
progress bar over the env steps of all of them.

Pretrainings and the runs that need none start alternately (``grid.start_order``); each
pretraining's runs are queued as soon as it ends. Workers are spawned (torch and pybullet start
clean), use one torch thread each, and exit within 0.2 s of a killed driver, so nothing of
theirs writes next to a resumed experiment.
"""

from __future__ import annotations

import os
import shutil
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from functools import partial
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from lamp_agents.common.devices import check_device, is_cuda
from lamp_agents.common.locks import logdir_kind
from lamp_agents.experiment.grid import (
    DEFAULT_REWARD_MODEL,
    ExperimentConfig,
    Pretraining,
    Run,
    default_logdir,
    make_grid,
    start_order,
)
from lamp_agents.experiment.runners import make_runner
from lamp_agents.experiment.storage import (
    claim_config,
    drop_unfinished_rows,
    finished_runs,
    hold_worker_lock,
    own_logdir,
    read_rows,
    record_run,
)
from lamp_rewards import DEFAULT_PROMPT_STYLE, MODEL_LOADERS

PRETRAINED_MARK = "DONE"  # written into a pretraining's folder once it has ended
STEPS_FILE = ".steps"  # a job's env steps so far, for the driver's progress bar
REPORT_EVERY = 64  # env steps a job batches before it reports them
BACKENDS = ("local", "ray")


@dataclass(frozen=True)
class AgentSpec:
    """Which agent, and how: everything a worker needs to build its runner."""

    name: str
    config: ExperimentConfig
    overrides: dict[str, Any] = field(default_factory=dict)
    reward_checkpoints: dict[str, str] = field(default_factory=dict)
    tune_instruction: int = 0
    device: str = "cpu"

    def runner(self) -> Any:
        return make_runner(
            self.name, self.config, overrides=self.overrides,
            reward_checkpoints=self.reward_checkpoints, tune_instruction=self.tune_instruction,
            device=self.device,
        )  # fmt: skip


def pretrain_folder(logdir: Path, job: Pretraining) -> Path:
    return logdir / "pretrain" / job.name


def run_folder(logdir: Path, run: Run) -> Path:
    return logdir / "runs" / run.name


def _steps_file(logdir: Path, what: Pretraining | Run) -> Path:
    folder = run_folder(logdir, what) if isinstance(what, Run) else pretrain_folder(logdir, what)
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
        self.sink, self.pending = sink, 0

    def __call__(self, steps: int) -> None:
        self.pending += steps
        if self.pending >= REPORT_EVERY:
            self.flush()

    def flush(self) -> None:
        if self.pending:
            self.sink(self.pending)
            self.pending = 0


def _fresh(folder: Path) -> Path:
    """An empty folder (what a killed attempt left there is removed)."""
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    return folder


def pretrain_job(
    spec: AgentSpec, job: Pretraining, logdir: Path, sink: Callable[[int], object] | None = None
) -> Pretraining:
    """One pretraining, marked done in its folder once it has ended; its env steps go to
    ``sink`` (default: the folder's step file)."""
    folder = _fresh(pretrain_folder(logdir, job))
    report = _Reporter(sink or StepFile(folder / STEPS_FILE))
    spec.runner().pretrain(job, folder, report)
    report.flush()
    (folder / PRETRAINED_MARK).write_text("")
    return job


def train_run(
    spec: AgentSpec, run: Run, logdir: Path, sink: Callable[[int], object] | None = None
) -> Run:
    """One run; its evaluations go to ``results.csv``, then it is marked done."""
    start = time.monotonic()
    folder = _fresh(run_folder(logdir, run))
    pretrained = None if run.pretraining is None else pretrain_folder(logdir, run.pretraining)
    report = _Reporter(sink or StepFile(folder / STEPS_FILE))
    spec.runner().train(run, pretrained, folder, report)
    report.flush()
    curve = read_rows(folder / "curve.csv")
    if not curve:
        raise RuntimeError(f"run {run.name} left no evaluations in {folder / 'curve.csv'}")
    who = {"arm": run.label, "task": run.task, "seed": run.seed}
    done = {"steps": curve[-1]["step"], "seconds": round(time.monotonic() - start, 1)}
    record_run(logdir, who, curve, done)
    return run


def _exit_with_driver(driver: int, lock: Any) -> None:
    """Exit as soon as the driver is gone (a killed driver's workers are reparented)."""
    while os.getppid() == driver:
        time.sleep(0.2)
    lock.close()
    os._exit(1)


def worker_setup() -> None:
    """What a worker process (local or Ray) sets before its first job."""
    import torch
    from transformers.utils import logging as transformers_logging

    torch.set_num_threads(1)  # small networks on shared cores
    transformers_logging.disable_progress_bar()  # its "Loading weights" bar garbles ours


def _init_worker(logdir: Path, driver: int) -> None:
    if os.getppid() != driver:  # orphaned before it even started
        os._exit(1)
    worker_setup()
    lock = hold_worker_lock(logdir)
    threading.Thread(target=_exit_with_driver, args=(driver, lock), daemon=True).start()


def run_experiment(
    config: ExperimentConfig,
    agent: str = "feature-sac",
    agent_overrides: dict[str, Any] | None = None,
    arms: Sequence[str] | None = None,
    tasks: Sequence[str] | None = None,
    seeds: Sequence[int] | None = None,
    prompt_styles: Sequence[int] = (DEFAULT_PROMPT_STYLE,),
    reward_models: Sequence[str] = (DEFAULT_REWARD_MODEL,),
    reward_checkpoints: dict[str, str] | None = None,
    tune_instruction: int = 0,
    logdir: str | os.PathLike | None = None,
    workers: int = 2,
    progress: bool = True,
    backend: str = "local",
    address: str | None = None,
    device: str = "cpu",
) -> list[Run]:
    """Run every unfinished run of the grid (the preset's unless given); returns those done in
    this call. ``workers=0`` runs everything in this process (debugging). ``backend="ray"``
    makes each pretraining and run a Ray task (:mod:`lamp_agents.experiment.ray_backend`): on
    the cluster at ``address``, or on a local Ray instance of ``workers`` CPUs. ``device``
    holds every run's networks; with Ray, ``cuda`` makes each unit ask for one GPU, which Ray
    assigns (so a cluster's driver needs none)."""
    config.check()
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; choose from {', '.join(BACKENDS)}")
    if address is not None and backend != "ray":
        raise ValueError(f"--address {address} is a Ray cluster's: add --backend ray")
    if backend == "ray" and is_cuda(device) and device != "cuda":
        raise ValueError(f"with --backend ray give --device cuda (Ray picks the GPU), not {device}")
    check_device(device, on_this_machine=backend == "local" or address is None)
    grid = make_grid(
        config.arms if arms is None else arms,
        config.tasks if tasks is None else tasks,
        config.seeds if seeds is None else seeds,
        prompt_styles,
        reward_models,
    )
    checkpoints = dict(reward_checkpoints or {})
    used = {r.pretraining.reward_model for r in grid if r.pretraining} | {DEFAULT_REWARD_MODEL}
    missing = [m for m in sorted(used - {DEFAULT_REWARD_MODEL}) if m not in checkpoints]
    if missing:
        raise ValueError(f"reward models {missing} need --reward-checkpoint NAME=PATH")
    unused = sorted(set(checkpoints) - used)  # a typo, or a model no run of this grid uses
    if unused:
        raise ValueError(
            f"--reward-checkpoint for {unused}, which no run uses (reward models of this grid: "
            f"{', '.join(sorted(used))}; names: {', '.join(sorted(MODEL_LOADERS))})"
        )
    spec = AgentSpec(
        agent, config, dict(agent_overrides or {}), checkpoints, tune_instruction, device
    )
    # A bad agent, config field or arm fails here, before anything is written.
    spec.runner().check_arms(sorted({run.arm for run in grid}))
    logdir = default_logdir(config.name) if logdir is None else Path(logdir)
    if logdir.exists() and not logdir.is_dir():
        raise ValueError(f"logdir {logdir} is a file, not a folder")
    kind = logdir_kind(logdir)
    if kind not in (None, "experiment"):
        raise ValueError(
            f"{logdir} holds a {kind} agent's run, not an experiment: pass another --logdir"
        )
    logdir.mkdir(parents=True, exist_ok=True)
    settings = {  # what runs sharing a logdir agree on (its grid may grow)
        **{k: v for k, v in asdict(config).items() if k not in ("tasks", "seeds", "arms")},
        "agent": agent,
        "agent_overrides": spec.overrides,
        "tune_instruction": tune_instruction,
        "device": device,
    }
    with own_logdir(logdir):
        claim_config(logdir, settings)
        drop_unfinished_rows(logdir)
        done = finished_runs(logdir)
        todo = [run for run in grid if run.key not in done]
        jobs = list(dict.fromkeys(r.pretraining for r in todo if r.pretraining is not None))
        waiting = {
            job: [r for r in todo if r.pretraining == job]
            for job in jobs
            if not is_pretrained(logdir, job)
        }
        total = len(waiting) * config.pretrain_steps + len(todo) * config.finetune_steps
        skipped = len(grid) - len(todo)
        bar = tqdm(
            total=total,
            desc=f"lamp experiment {config.name}",
            unit="step",
            postfix=f"runs done {skipped}/{len(grid)}",
            disable=not progress,
            dynamic_ncols=True,
        )
        finished: list[Run] = []

        def on_done(run: Run) -> None:
            finished.append(run)
            bar.set_postfix_str(f"runs done {skipped + len(finished)}/{len(grid)}")

        ready = [r for r in todo if r.pretraining not in waiting]
        try:
            # With every run done, neither a Ray instance nor a worker pool is started.
            if backend == "ray" and todo:
                from lamp_agents.experiment.ray_backend import run_on_ray

                run_on_ray(
                    spec, logdir, waiting, ready, bar, on_done, partial(_steps_file, logdir),
                    address=address, num_cpus=max(workers, 1),
                )  # fmt: skip
            elif workers <= 0 or not todo:
                for job in waiting:
                    pretrain_job(spec, job, logdir, bar.update)
                for run in todo:
                    on_done(train_run(spec, run, logdir, bar.update))
            else:
                _run_in_workers(spec, logdir, workers, waiting, ready, bar, on_done)
        finally:
            bar.close()
    return finished


def _run_in_workers(
    spec: AgentSpec,
    logdir: Path,
    workers: int,
    waiting: dict[Pretraining, list[Run]],
    ready: list[Run],
    bar: tqdm,
    on_done: Callable[[Run], None],
) -> None:
    """Pretrain ``waiting``'s keys and train ``ready`` at once, each pretraining's runs after
    it, in spawned worker processes whose reported env steps move ``bar``."""
    context = get_context("spawn")
    with ProcessPoolExecutor(
        workers, mp_context=context, initializer=_init_worker, initargs=(logdir, os.getpid())
    ) as pool:
        pending: dict[Future, Pretraining | Run] = {}
        counted: list[Path] = []  # the step files of the jobs started in this call

        def submit(what: Pretraining | Run) -> None:
            job = train_run if isinstance(what, Run) else pretrain_job
            pending[pool.submit(job, spec, what, logdir)] = what
            counted.append(_steps_file(logdir, what))

        for what in start_order(waiting, ready):
            submit(what)
        while pending:
            completed, _ = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
            bar.update(sum(StepFile.read(path) for path in counted) - bar.n)
            for future in completed:
                what = pending.pop(future)
                future.result()  # re-raise a worker's error here
                if isinstance(what, Run):
                    on_done(what)
                else:
                    for run in waiting[what]:
                        submit(run)
        bar.update(sum(StepFile.read(path) for path in counted) - bar.n)


__all__ = [
    "BACKENDS",
    "AgentSpec",
    "pretrain_folder",
    "pretrain_job",
    "run_experiment",
    "run_folder",
    "train_run",
    "worker_setup",
]
