"""``lamp experiment``: the paper's comparison of pretraining arms, on any agent.

grid.py         the arms, the experiment presets (step budgets), the (arm, task, seed) grid
storage.py      the logdir: results.csv, runs_done.csv, config.json, locks
runners.py      the agents behind one interface (pretrain a job, train a run)
units.py        the unit of work: one pretraining or run, as a worker executes it
backends.py     one loop over a backend that submits units and waits: the local worker pool
ray_backend.py  the same units as Ray tasks (``--backend ray``)
driver.py       the grid to run, the progress bar, resuming
stats.py        rliable's IQM, intervals and probabilities of improvement -> summary.json
plots.py        the experiment's figures and table, and ``lamp plot``'s run figures
report.py       markdown tables of results from their files
commands.py     ``lamp experiment`` and ``lamp plot`` on their parsed arguments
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

__all__ = [
    "ARMS",
    "DEFAULT_ARMS",
    "PRESETS",
    "TASK_IDS",
    "ExperimentConfig",
    "Run",
    "default_logdir",
    "get_preset",
    "make_grid",
    "run_experiment",
]
