"""lamp_envs: fast, headless pybullet Franka Panda envs for language reward modulated pretraining.

Importing the package registers every env id in :data:`ENV_IDS` with Gymnasium. Which reset
seeds training, evaluation and held-out episodes use: :mod:`lamp_envs.seeds`.
"""

from __future__ import annotations

import gymnasium

from lamp_envs.quiet import quiet_import

quiet_import("pybullet")  # before any module of the package imports it: no build banner

from lamp_envs.tasks import TASKS, WaypointExpert  # noqa: E402

MAX_EPISODE_STEPS = 150

ENV_IDS: tuple[str, ...] = tuple(task.env_id for task in TASKS.values())
PRETRAIN_ENV_ID = TASKS["pretrain"].env_id
TASK_ENV_IDS: tuple[str, ...] = tuple(e for e in ENV_IDS if e != PRETRAIN_ENV_ID)
"""The eight downstream tasks (every id but the pretraining env's)."""
TASK_OF_ENV_ID: dict[str, str] = {task.env_id: name for name, task in TASKS.items()}

for _env_id, _task in TASK_OF_ENV_ID.items():
    if _env_id not in gymnasium.registry:
        gymnasium.register(
            _env_id,
            entry_point="lamp_envs.env:LampEnv",
            max_episode_steps=MAX_EPISODE_STEPS,
            kwargs={"task": _task},
        )


def instructions(env_id: str | None) -> tuple[str, ...]:
    """A lamp env id's instruction variants (for language-conditioned finetuning)."""
    if env_id not in TASK_OF_ENV_ID:
        raise ValueError(f"env {env_id!r} is not a lamp task: pass the instruction explicitly")
    return TASKS[TASK_OF_ENV_ID[env_id]].instructions


def make_expert(env: gymnasium.Env) -> WaypointExpert:
    """The scripted expert of any lamp env, wrapped or not: ``policy(obs) -> action``."""
    return WaypointExpert(env)


__all__ = [
    "ENV_IDS",
    "MAX_EPISODE_STEPS",
    "PRETRAIN_ENV_ID",
    "TASK_ENV_IDS",
    "TASKS",
    "TASK_OF_ENV_ID",
    "instructions",
    "make_expert",
]
