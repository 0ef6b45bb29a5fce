"""``lamp experiment``: the paper's comparison of pretraining arms, on any agent (its figures
and table: :mod:`lamp_agents.plots`).

grid.py      the arms, the experiment presets (step budgets), the (arm, task, seed) grid
storage.py   the logdir: results.csv, runs_done.csv, config.json, locks
runners.py   the agents behind one interface (pretrain a job, train a run)
driver.py    the worker pool, the progress bar, resuming
stats.py     rliable's IQM, intervals and probabilities of improvement -> summary.json
"""

from lamp_agents.experiment.driver import run_experiment
from lamp_agents.experiment.grid import (
    ARMS,
    DEFAULT_ARMS,
    PRESETS,
    TASK_IDS,
    ExperimentConfig,
    Run,
    default_logdir,
    get_preset,
    make_grid,
)
from lamp_agents.experiment.runners import RUNNERS

__all__ = [
    "ARMS",
    "DEFAULT_ARMS",
    "PRESETS",
    "RUNNERS",
    "TASK_IDS",
    "ExperimentConfig",
    "Run",
    "default_logdir",
    "get_preset",
    "make_grid",
    "run_experiment",
]
