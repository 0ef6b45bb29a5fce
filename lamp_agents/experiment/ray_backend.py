"""``lamp experiment --backend ray``: the grid's pretrainings and runs as Ray tasks.

Ray core tasks rather than Ray Tune: the grid is not a search but a fixed set of units with
dependencies (every finetuning needs its pretraining), which core tasks express directly: a
run's task takes its pretraining's ``ObjectRef`` as an argument, so Ray starts it once that
pretraining has returned, on whichever node has a free CPU (each task asks for one, and for one
GPU when the experiment's device is ``cuda``: Ray then sets the task's visible GPU).

Each task writes into the experiment's logdir, as the local workers do (on a cluster the logdir
must be on storage every node mounts at the same path); a run's rows land through
:func:`~lamp_agents.experiment.storage.record_run`, which records a run once however many of its
attempts finish. A task whose worker process or node dies is retried up to ``max_retries``
times (Ray's own retry of system failures); a run that still fails, or raises, is reported with
its reason after every other run has finished.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from lamp_agents.common.devices import is_cuda
from lamp_agents.experiment.driver import StepFile, pretrain_job, train_run, worker_setup
from lamp_agents.experiment.grid import Pretraining, Run, start_order

MAX_RETRIES = 2
POLL_SECONDS = 0.5


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise ValueError(
            'the ray backend needs Ray: pip install -e ".[ray]" (or pip install "ray>=2.9")'
        ) from None
    return ray


def _pretrain_task(spec: Any, job: Pretraining, logdir: str) -> Pretraining:
    worker_setup()
    return pretrain_job(spec, job, Path(logdir))


def _train_task(spec: Any, run: Run, logdir: str, pretrained: Pretraining | None) -> Run:
    """``pretrained`` is the pretraining task's result: Ray passes it once that task is done."""
    worker_setup()
    return train_run(spec, run, Path(logdir))


def unit_resources(device: str, cluster: dict[str, float]) -> dict[str, float]:
    """What each unit asks Ray for: one CPU, and one GPU on a CUDA device; a ValueError when the
    cluster has no GPU for it (Ray would wait for one forever)."""
    if not is_cuda(device):
        return {"num_cpus": 1}
    if cluster.get("GPU", 0) < 1:
        raise ValueError(
            "--device cuda but the Ray cluster has no GPU (start its nodes on GPU machines, or "
            "give ray start --num-gpus N)"
        )
    return {"num_cpus": 1, "num_gpus": 1}


def run_on_ray(
    spec: Any,
    logdir: Path,
    waiting: dict[Pretraining, list[Run]],
    ready: list[Run],
    bar: tqdm,
    on_done: Callable[[Run], None],
    step_files: Callable[[Pretraining | Run], Path],
    address: str | None = None,
    num_cpus: int | None = None,
    max_retries: int = MAX_RETRIES,
) -> None:
    """Pretrain ``waiting``'s keys and train every run (``ready`` at once, the others after
    their pretraining) as Ray tasks; ``address`` joins a running cluster, else a local Ray
    instance with ``num_cpus`` CPUs is started (and stopped at the end)."""
    ray = _import_ray()
    started_here = not ray.is_initialized()
    if started_here and address:
        ray.init(address=address)
    elif started_here:
        # Ray runs its workers at niceness 15: on a machine doing anything else, a local
        # instance's runs are starved; the runs are this process's point.
        ray.init(num_cpus=num_cpus, include_dashboard=False, _system_config={"worker_niceness": 0})
    try:
        resources = unit_resources(spec.device, ray.cluster_resources())
        pretrain = ray.remote(**resources, max_retries=max_retries)(_pretrain_task)
        train = ray.remote(**resources, max_retries=max_retries)(_train_task)
        pending: dict[Any, Pretraining | Run] = {}
        for what in start_order(waiting, ready):
            if isinstance(what, Run):
                pending[train.remote(spec, what, str(logdir), None)] = what
                continue
            done = pretrain.remote(spec, what, str(logdir))
            pending[done] = what
            for run in waiting[what]:
                pending[train.remote(spec, run, str(logdir), done)] = run
        counted = [step_files(what) for what in pending.values()]
        failures: list[str] = []
        while pending:
            finished, _ = ray.wait(list(pending), num_returns=1, timeout=POLL_SECONDS)
            bar.update(sum(StepFile.read(path) for path in counted) - bar.n)
            for ref in finished:
                what = pending.pop(ref)
                try:
                    ray.get(ref)
                except ray.exceptions.RayError as error:
                    failures.append(f"{what.name}: {type(error).__name__}: {error}")
                    continue
                if isinstance(what, Run):
                    on_done(what)
        if failures:
            raise RuntimeError(
                f"{len(failures)} unit(s) failed (after up to {max_retries} retries of a lost "
                "worker or node); the others are recorded:\n" + "\n".join(failures)
            )
    finally:
        if started_here:
            ray.shutdown()


__all__ = ["MAX_RETRIES", "run_on_ray", "unit_resources"]
