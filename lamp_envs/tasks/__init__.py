"""The tasks, by name: one small module each, found and registered on import.

Adding a task is adding a module here with a :class:`Task` subclass that sets ``env_id``.
"""

import importlib
import pkgutil

from lamp_envs.tasks.base import TASK_REGISTRY, Task, Waypoint, WaypointExpert

for _module in pkgutil.iter_modules(__path__):
    if _module.name != "base":
        importlib.import_module(f"{__name__}.{_module.name}")

# The pretraining task first, then the downstream tasks by id.
TASKS: dict[str, type[Task]] = dict(
    sorted(TASK_REGISTRY.items(), key=lambda item: (item[0] != "pretrain", item[1].env_id))
)

__all__ = ["TASKS", "Task", "Waypoint", "WaypointExpert"]
