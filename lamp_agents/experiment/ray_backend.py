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
times (Ray's own retry of system failures), resuming its unit from the last checkpoint in its
folder; a run that still fails, or raises, is reported with its reason after every other run
has finished.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

from lamp_agents.common.devices import is_cuda
from lamp_agents.experiment.backends import Backend
from lamp_agents.experiment.grid import Pretraining, Run
from lamp_agents.experiment.units import AgentSpec, Unit, pretrain_job, train_run, worker_setup

MAX_RETRIES = 2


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


class RayBackend(Backend):
    """Units as Ray tasks: ``address`` joins a running cluster, else a local Ray instance with
    ``num_cpus`` CPUs is started (and stopped at the end). A run's task is submitted with its
    pretraining's, which it waits for; a unit that still fails after ``max_retries`` retries of
    a lost worker or node, or raises, is reported once every other unit has ended."""

    chains = True

    def __init__(
        self,
        spec: AgentSpec,
        logdir: Path,
        address: str | None = None,
        num_cpus: int | None = None,
        max_retries: int = MAX_RETRIES,
    ) -> None:
        self.spec, self.logdir, self.address = spec, logdir, address
        self.num_cpus, self.max_retries = num_cpus, max_retries
        self.ray: Any = None
        self.started_here = False

    def __enter__(self) -> RayBackend:
        ray = self.ray = _import_ray()
        self.started_here = not ray.is_initialized()
        if self.started_here and self.address:
            ray.init(address=self.address)
        elif self.started_here:
            # Ray runs its workers at niceness 15; a local instance's run at 0, as the local
            # backend's workers do.
            ray.init(
                num_cpus=self.num_cpus, include_dashboard=False,
                _system_config={"worker_niceness": 0},
            )  # fmt: skip
        try:
            resources = unit_resources(self.spec.device, ray.cluster_resources())
        except BaseException:
            self.__exit__()
            raise
        remote = ray.remote(**resources, max_retries=self.max_retries)
        self.pretrain, self.train = remote(_pretrain_task), remote(_train_task)
        return self

    def __exit__(self, *exc_info: object) -> None:
        if self.started_here:
            self.ray.shutdown()

    def submit(self, unit: Unit, after: Any = None) -> Any:
        if isinstance(unit, Run):
            return self.train.remote(self.spec, unit, str(self.logdir), after)
        return self.pretrain.remote(self.spec, unit, str(self.logdir))

    def wait(self, handles: list[Any], timeout: float) -> Iterable[Any]:
        finished, _ = self.ray.wait(handles, num_returns=1, timeout=timeout)
        return finished

    def outcome(self, handle: Any) -> str | None:
        try:
            self.ray.get(handle)
        except self.ray.exceptions.RayError as error:
            return f"{type(error).__name__}: {error}"
        return None

    def failed(self, failures: list[str]) -> Exception:
        return RuntimeError(
            f"{len(failures)} unit(s) failed (after up to {self.max_retries} retries of a lost "
            "worker or node); the others are recorded:\n" + "\n".join(failures)
        )


__all__ = ["MAX_RETRIES", "RayBackend", "unit_resources"]
