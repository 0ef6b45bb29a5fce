"""The driver: run every unfinished pretraining and run of a grid on a backend (local worker
processes or Ray, :mod:`lamp_agents.experiment.backends`), with one progress bar over the env
steps of all of them.

Pretrainings and the runs that need none start alternately (``grid.start_order``); each
pretraining's runs are queued as soon as it ends. Local workers are spawned (torch and pybullet
start clean), use one torch thread each, and exit within 0.2 s of a killed driver, so nothing
of theirs writes next to a resumed experiment.
"""
from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import asdict
from functools import partial
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from lamp_agents.common.devices import check_device, is_cuda
from lamp_agents.common.locks import check_experiment_logdir
from lamp_agents.experiment.backends import BACKENDS, Backend, LocalBackend, run_units
from lamp_agents.experiment.grid import (
    DEFAULT_REWARD_MODEL,
    ExperimentConfig,
    Pretraining,
    Run,
    default_logdir,
    make_grid,
)
from lamp_agents.experiment.storage import (
    claim_config,
    drop_unfinished_rows,
    finished_runs,
    own_logdir,
)
from lamp_agents.experiment.units import (
    PRETRAINED_MARK,
    STEPS_FILE,
    AgentSpec,
    StepFile,
    Unit,
    is_pretrained,
    pretrain_folder,
    pretrain_job,
    run_folder,
    steps_file,
    train_run,
    worker_setup,
)
from lamp_envs.checks import check_choice
from lamp_rewards import DEFAULT_PROMPT_STYLE, MODEL_LOADERS


def run_experiment(
    config: ExperimentConfig,
    agent: str = "feature-sac",
    agent_overrides: dict[str, Any] | None = None,
    arms: Sequence[str] | None = None,
    tasks: Sequence[str] | None = None,
    seeds: Sequence[int] | None = None,
    prompt_styles: Sequence[int] = (DEFAULT_PROMPT_STYLE,),
    reward_models: Sequence[str] = (DEFAULT_REWARD_MODEL,),
    alphas: Sequence[float] = (),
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
    check_choice("backend", backend, BACKENDS)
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
        alphas,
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
    if (agent_overrides or {}).get("demo_episodes"):
        raise ValueError(
            "the experiment runs the LAMP protocol, which has no demonstrations: drop "
            "demo_episodes (an optional mode of lamp train)"
        )
    spec = AgentSpec(
        agent, config, dict(agent_overrides or {}), checkpoints, tune_instruction, device
    )
    # A bad agent, config field or arm fails here, before anything is written.
    spec.runner().check_arms(sorted({run.arm for run in grid}))
    logdir = default_logdir(config.name) if logdir is None else Path(logdir)
    check_experiment_logdir(logdir)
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
        finished: list[Run] = []
        pretrained: list[Pretraining] = []

        def counts() -> str:
            runs = f"runs done {skipped + len(finished)}/{len(grid)}"
            if not waiting:
                return runs
            return f"pretrainings done {len(pretrained)}/{len(waiting)}, {runs}"

        bar = tqdm(
            total=total,
            desc=f"lamp experiment {config.name}",
            unit="step",
            postfix=counts(),
            disable=not progress,
            dynamic_ncols=True,
        )

        def on_done(unit: Unit) -> None:
            (pretrained if isinstance(unit, Pretraining) else finished).append(unit)
            bar.set_postfix_str(counts())

        ready = [r for r in todo if r.pretraining not in waiting]
        try:
            # With every run done, neither a Ray instance nor a worker pool is started.
            if not todo or (backend == "local" and workers <= 0):
                for job in waiting:
                    on_done(pretrain_job(spec, job, logdir, bar.update))
                for run in todo:
                    on_done(train_run(spec, run, logdir, bar.update))
            else:
                with _backend(backend, spec, logdir, workers, address) as units:
                    run_units(units, waiting, ready, bar, on_done, partial(steps_file, logdir))
        finally:
            bar.close()
    return finished


def _backend(
    name: str, spec: AgentSpec, logdir: Path, workers: int, address: str | None
) -> Backend:
    if name == "ray":
        from lamp_agents.experiment.ray_backend import RayBackend

        return RayBackend(spec, logdir, address=address, num_cpus=max(workers, 1))
    return LocalBackend(spec, logdir, workers)


__all__ = [
    "BACKENDS",
    "PRETRAINED_MARK",
    "STEPS_FILE",
    "AgentSpec",
    "StepFile",
    "is_pretrained",
    "pretrain_folder",
    "pretrain_job",
    "run_experiment",
    "run_folder",
    "train_run",
    "worker_setup",
]
