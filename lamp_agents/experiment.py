"""The paper's comparison (Figure 5) on one machine: does LAMP pretraining speed up finetuning?

Four arms, each finetuned with PPO on a downstream task's shaped reward:

    scratch   PPO from scratch (conditioned on the task's instruction, so every arm has the same
              observation space and policy architecture)
    rnd       pretrained on LampPretrain-v0 with the RND bonus only           (alpha = 1)
    lamp      pretrained with the VLM's language reward only                  (alpha = 0)
    lamp_rnd  pretrained with the LAMP mix 0.9 * r_RND + 0.1 * r_LAMP         (alpha = 0.9)

Pretraining is language-conditioned (instructions sampled from ``prompt_style``) and its
checkpoint ``pretrain/{arm}_seed{seed}.zip`` is shared by every task of that arm and seed, and
reused when present. A run is one (arm, task, seed) finetuning.

Curves are logged from the TRAINING episodes (no separate evaluation episodes, which would cost
as much env time as training): every ``log_every`` finetuning steps one row goes to
``results.csv`` with the success rate and mean return of the last ``episode_window`` finished
episodes. Rows are appended as training goes; a finished run is then recorded in
``runs_done.csv``. On restart, finished runs are skipped and the rows of unfinished (killed)
runs are dropped before those runs start over, so every run ends with exactly one curve.
"""

from __future__ import annotations

import csv
import fcntl
import os
import time
import warnings
from collections import deque
from collections.abc import Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field, replace
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

import lamp_envs

ARMS: dict[str, float | None] = {"scratch": None, "rnd": 1.0, "lamp": 0.0, "lamp_rnd": 0.9}
"""Arm name -> pretraining alpha (``None``: no pretraining)."""

PRETRAIN_ENV_ID = "LampPretrain-v0"
TASK_IDS: tuple[str, ...] = tuple(e for e in lamp_envs.ENV_IDS if e != PRETRAIN_ENV_ID)
RESULT_COLUMNS = ("arm", "task", "seed", "step", "success_rate", "return")
DONE_COLUMNS = ("arm", "task", "seed", "steps", "seconds")
RESULTS_FILE, DONE_FILE = "results.csv", "runs_done.csv"


@dataclass(frozen=True)
class ExperimentConfig:
    """Every hyperparameter of the comparison; the presets are in :data:`PRESETS`."""

    name: str
    pretrain_steps: int
    finetune_steps: int
    log_every: int  # finetuning steps between two rows of results.csv
    image_size: int = 64
    n_envs: int = 1  # per run; the parallelism is across runs (``workers``)
    prompt_style: int = 2
    max_episode_steps: int | None = None  # None: the envs' own limit (150)
    episode_window: int = 10  # training episodes averaged into one logged point
    freeze_value_body: bool = False
    ppo: dict[str, Any] = field(
        default_factory=lambda: {
            "n_steps": 256,
            "batch_size": 64,
            "n_epochs": 4,
            "learning_rate": 3e-4,
            "gamma": 0.99,
            "ent_coef": 0.0,
        }
    )

    @property
    def env_kwargs(self) -> dict[str, Any]:
        """Env kwargs shared by pretraining and finetuning (same images, same horizon)."""
        kwargs: dict[str, Any] = {"image_size": self.image_size}
        if self.max_episode_steps is not None:
            kwargs["max_episode_steps"] = self.max_episode_steps
        return kwargs


PRESETS: dict[str, ExperimentConfig] = {
    # For tests: seconds per run. 36 px is the smallest image RND's and SB3's CNNs take.
    "tiny": ExperimentConfig(
        name="tiny",
        pretrain_steps=64,
        finetune_steps=96,
        log_every=32,
        image_size=36,
        max_episode_steps=16,
        episode_window=4,
        ppo={"n_steps": 16, "batch_size": 16, "n_epochs": 1},
    ),
    # Under an hour on 2 CPU cores for 2 tasks x 2 seeds x 4 arms with --workers 2. Measured
    # with two processes running at once (1 torch thread each, 64 px, 1 env, these PPO
    # settings, 1.5k-step runs): pretraining ~50 steps/s (the VLM and RND run every step),
    # finetuning ~115 steps/s (ReachTarget and PickAndLift alike). 6 pretrainings x 20k / 50 =
    # ~2400 s plus 16 finetunings x 10k / 115 = ~1400 s: ~3800 core-s, ~32-40 min on 2 workers.
    "small": ExperimentConfig(
        name="small", pretrain_steps=20_000, finetune_steps=10_000, log_every=500
    ),
    # Paper scale: alpha = 0.9 and the prompt styles are the paper's; the step budgets are
    # order-of-magnitude stand-ins (the paper's agent is a world model, not PPO). Needs a GPU
    # and days of compute.
    "paper": ExperimentConfig(
        name="paper",
        pretrain_steps=1_000_000,
        finetune_steps=500_000,
        log_every=10_000,
        image_size=96,
        n_envs=4,
        episode_window=20,
        ppo={"n_steps": 512, "batch_size": 256, "n_epochs": 10, "learning_rate": 3e-4},
    ),
}


@dataclass(frozen=True)
class Run:
    """One finetuning: (arm, task, seed)."""

    arm: str
    task: str
    seed: int

    @property
    def key(self) -> tuple[str, str, int]:
        return (self.arm, self.task, self.seed)


# --- validation ---------------------------------------------------------------------------------


def _check_choices(kind: str, given: Iterable[str], valid: Iterable[str]) -> None:
    valid = list(valid)
    unknown = [name for name in given if name not in valid]
    if unknown:
        raise ValueError(f"unknown {kind} {unknown}; valid: {', '.join(valid)}")


def get_preset(name: str) -> ExperimentConfig:
    """The preset ``name``, or a ValueError naming the valid ones."""
    _check_choices("preset", [name], PRESETS)
    return PRESETS[name]


def make_grid(arms: Sequence[str], tasks: Sequence[str], seeds: Sequence[int]) -> list[Run]:
    """All (arm, task, seed) runs, checked; arms vary fastest so partial grids stay comparable."""
    _check_choices("arm", arms, ARMS)
    _check_choices("task", tasks, TASK_IDS)
    if not arms or not tasks or not seeds:
        raise ValueError("need at least one arm, one task and one seed")
    return [Run(a, t, int(s)) for s in seeds for t in tasks for a in arms]


# --- the logdir's CSV files (shared by worker processes, so appends are locked) -------------------


def _append_rows(path: Path, columns: Sequence[str], rows: Sequence[dict[str, Any]]) -> None:
    """Append rows (header first if the file is new) under an exclusive lock, flushed at once."""
    with open(path, "a", newline="") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            writer = csv.DictWriter(f, fieldnames=columns)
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


def _key(row: dict[str, str]) -> tuple[str, str, int]:
    return (row["arm"], row["task"], int(row["seed"]))


def finished_runs(logdir: Path) -> set[tuple[str, str, int]]:
    """The (arm, task, seed) of every run marked done in ``runs_done.csv``."""
    return {_key(row) for row in read_rows(logdir / DONE_FILE)}


def drop_unfinished_rows(logdir: Path) -> int:
    """Remove the rows of runs not marked done (a killed run restarts from scratch); returns how
    many were dropped. The file is rewritten atomically, so a kill here loses nothing."""
    path = logdir / RESULTS_FILE
    rows = read_rows(path)
    done = finished_runs(logdir)
    keep = [row for row in rows if _key(row) in done]
    if len(keep) < len(rows):
        tmp = path.with_suffix(".csv.tmp")
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=RESULT_COLUMNS)
            writer.writeheader()
            writer.writerows(keep)
        os.replace(tmp, path)
    return len(rows) - len(keep)


# --- worker side ----------------------------------------------------------------------------------

_REWARD_MODEL = None


def _worker_setup() -> Any:
    """One torch thread per worker (tiny nets on shared cores) and one reward model per process."""
    global _REWARD_MODEL
    import torch

    torch.set_num_threads(1)
    warnings.filterwarnings("ignore", category=UserWarning)
    if _REWARD_MODEL is None:
        from lamp_rewards import load_reward_model

        _REWARD_MODEL = load_reward_model(device="cpu", bf16=False)
    return _REWARD_MODEL


def pretrain_path(logdir: Path, arm: str, seed: int) -> Path:
    return Path(logdir) / "pretrain" / f"{arm}_seed{seed}.zip"


def pretrain(config: ExperimentConfig, arm: str, seed: int, logdir: Path) -> Path:
    """Pretrain arm ``arm`` on LampPretrain-v0 (language-conditioned, reward mix of the arm's
    alpha) unless its checkpoint exists; the save is atomic so a kill leaves no half file."""
    from stable_baselines3 import PPO

    from lamp_agents.sb3 import make_pretrain_venv

    path = pretrain_path(logdir, arm, seed)
    if path.exists():
        return path
    model = _worker_setup()
    alpha = ARMS[arm]
    if alpha is None:
        raise ValueError(f"arm {arm!r} has no pretraining")
    venv = make_pretrain_venv(
        PRETRAIN_ENV_ID,
        n_envs=config.n_envs,
        alpha=alpha,
        model=model,
        prompt_style=config.prompt_style,
        image_size=config.image_size,
        seed=seed,
        env_kwargs={k: v for k, v in config.env_kwargs.items() if k != "image_size"},
    )
    agent = PPO("MultiInputPolicy", venv, seed=seed, device="cpu", **config.ppo)
    agent.learn(config.pretrain_steps)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.stem}.tmp.zip")
    agent.save(tmp)
    os.replace(tmp, path)
    venv.close()
    return path


def _curve_callback(config: ExperimentConfig, run: Run, logdir: Path) -> Any:
    """An SB3 callback appending (step, success_rate, return) of recent training episodes."""
    from stable_baselines3.common.callbacks import BaseCallback

    class CurveLogger(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.episodes: deque[tuple[float, float]] = deque(maxlen=config.episode_window)
            self.next_log = config.log_every
            self.last_logged = -1

        def _log(self) -> None:
            if not self.episodes or self.num_timesteps == self.last_logged:
                return  # nothing finished yet: no point rather than a made-up one
            success = sum(s for s, _ in self.episodes) / len(self.episodes)
            ret = sum(r for _, r in self.episodes) / len(self.episodes)
            row = {"arm": run.arm, "task": run.task, "seed": run.seed}
            row |= {"step": self.num_timesteps, "success_rate": success, "return": ret}
            _append_rows(logdir / RESULTS_FILE, RESULT_COLUMNS, [row])
            self.last_logged = self.num_timesteps

        def _on_step(self) -> bool:
            for info, done in zip(self.locals["infos"], self.locals["dones"], strict=True):
                if done and "episode" in info:  # Monitor's episode summary at the last step
                    success = float(info.get("is_success", False))
                    self.episodes.append((success, float(info["episode"]["r"])))
            if self.num_timesteps >= self.next_log:
                self._log()
                while self.next_log <= self.num_timesteps:
                    self.next_log += config.log_every
            return True

        def _on_training_end(self) -> None:
            self._log()

    return CurveLogger()


def finetune_run(config: ExperimentConfig, run: Run, logdir: Path) -> Run:
    """Finetune one run (from its arm's checkpoint or from scratch), log its curve, mark it done."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    from lamp_agents.sb3 import condition_on_instruction, finetune

    model = _worker_setup()
    start = time.time()
    callback = _curve_callback(config, run, logdir)
    env_kwargs = {"reward_type": "shaped", **config.env_kwargs}
    if ARMS[run.arm] is None:
        venv = make_vec_env(run.task, n_envs=config.n_envs, seed=run.seed, env_kwargs=env_kwargs)
        venv = condition_on_instruction(venv, model=model)
        agent = PPO("MultiInputPolicy", venv, seed=run.seed, device="cpu", **config.ppo)
        agent.learn(config.finetune_steps, callback=callback)
    else:
        agent = finetune(
            pretrain_path(logdir, run.arm, run.seed),
            run.task,
            total_timesteps=config.finetune_steps,
            freeze_value_body=config.freeze_value_body,
            n_envs=config.n_envs,
            seed=run.seed,
            model=model,
            env_kwargs=env_kwargs,
            callback=callback,
            **config.ppo,
        )
    agent.get_env().close()
    done = {"arm": run.arm, "task": run.task, "seed": run.seed, "steps": agent.num_timesteps}
    done["seconds"] = round(time.time() - start, 1)
    _append_rows(logdir / DONE_FILE, DONE_COLUMNS, [done])
    return run


# --- the driver -----------------------------------------------------------------------------------


def run_experiment(
    config: ExperimentConfig | str = "small",
    tasks: Sequence[str] = ("LampReachTarget-v0", "LampPickAndLift-v0"),
    arms: Sequence[str] = tuple(ARMS),
    seeds: Sequence[int] = (0, 1),
    logdir: str | os.PathLike = "lamp_runs/experiment",
    workers: int = 2,
    progress: bool = True,
) -> list[Run]:
    """Run every unfinished (arm, task, seed) of the grid; returns the runs done in this call.

    Pretrainings (one per pretrained arm and seed) start first; each one's finetunings are
    queued as soon as it finishes, scratch runs right away. ``workers`` processes (spawned, so
    torch and pybullet start clean); ``workers=0`` runs everything in this process (debugging).
    """
    config = get_preset(config) if isinstance(config, str) else config
    grid = make_grid(arms, tasks, seeds)
    logdir = Path(logdir)
    logdir.mkdir(parents=True, exist_ok=True)
    drop_unfinished_rows(logdir)
    done = finished_runs(logdir)
    todo = [run for run in grid if run.key not in done]
    (logdir / "config.txt").write_text(f"{asdict(config)}\n")
    skipped = len(grid) - len(todo)
    bar = tqdm(total=len(grid), initial=skipped, desc="runs", unit="run", disable=not progress)
    pretrain_jobs = sorted({(r.arm, r.seed) for r in todo if ARMS[r.arm] is not None})
    finished: list[Run] = []

    def finetunings(arm: str | None, seed: int | None) -> list[Run]:
        """The runs waiting for (arm, seed)'s checkpoint; (None, None): the scratch runs."""
        if arm is None:
            return [r for r in todo if ARMS[r.arm] is None]
        return [r for r in todo if (r.arm, r.seed) == (arm, seed)]

    try:
        if workers <= 0:
            for arm, seed in pretrain_jobs:
                pretrain(config, arm, seed, logdir)
            for run in todo:
                finished.append(finetune_run(config, run, logdir))
                bar.update()
            return finished
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
            pending: dict[Future, tuple[str, Any]] = {}
            for arm, seed in pretrain_jobs:
                future = pool.submit(pretrain, config, arm, seed, logdir)
                pending[future] = ("pretrain", (arm, seed))
            for run in finetunings(None, None):
                pending[pool.submit(finetune_run, config, run, logdir)] = ("run", run)
            while pending:
                ready, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in ready:
                    kind, what = pending.pop(future)
                    future.result()  # re-raise a worker's error here
                    if kind == "pretrain":
                        for run in finetunings(*what):
                            pending[pool.submit(finetune_run, config, run, logdir)] = ("run", run)
                    else:
                        finished.append(what)
                        bar.update()
        return finished
    finally:
        bar.close()


def with_overrides(config: ExperimentConfig, **overrides: Any) -> ExperimentConfig:
    """``config`` with some fields replaced (``None`` values are ignored), e.g. from the CLI."""
    overrides = {k: v for k, v in overrides.items() if v is not None}
    return replace(config, **overrides) if overrides else config


__all__ = [
    "ARMS",
    "PRESETS",
    "TASK_IDS",
    "ExperimentConfig",
    "Run",
    "drop_unfinished_rows",
    "finetune_run",
    "finished_runs",
    "get_preset",
    "make_grid",
    "pretrain",
    "read_rows",
    "run_experiment",
    "with_overrides",
]
