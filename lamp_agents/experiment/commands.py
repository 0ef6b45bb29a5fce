"""``lamp experiment`` and ``lamp plot``: what the two commands do with their parsed arguments
(the parser is :mod:`lamp_agents.cli`'s). A usage error is a ``ValueError`` (or an
``OSError`` for a path), which the command line reports as one.

    lamp experiment --preset quick                   # the comparison -> lamp_runs/quick
    lamp plot --logdir lamp_runs/small               # an experiment's table and figures
    lamp plot runs/reach runs/push --out curves.png  # runs' learning curves, any agent
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

from lamp_agents.common.registry import get_agent
from lamp_agents.experiment.grid import default_logdir
from lamp_agents.experiment.stats import BOOTSTRAP_REPS

DEFAULT_PRESET = "quick"


def named_paths(pairs: Sequence[str]) -> dict[str, str]:
    """``["r3m=PATH", ...]`` -> ``{"r3m": "PATH"}``."""
    out = {}
    for pair in pairs:
        name, sep, path = pair.partition("=")
        if not sep or not name or not path:
            raise ValueError(f"--reward-checkpoint takes NAME=PATH, got {pair!r}")
        out[name] = path
    return out


def experiment(args: argparse.Namespace) -> int:
    """Run the grid's unfinished units, then draw the experiment's summary and figures."""
    from lamp_agents.experiment.driver import run_experiment
    from lamp_agents.experiment.grid import get_preset

    config = get_preset(
        args.preset,
        pretrain_steps=args.pretrain_steps,
        finetune_steps=args.finetune_steps,
        eval_every=args.eval_every,
    )
    args.logdir = args.logdir or default_logdir(config.name)
    done = run_experiment(
        config,
        agent=args.agent,
        agent_overrides=get_agent(args.agent).overrides(args.set),
        arms=args.arms,
        tasks=args.tasks,
        seeds=args.seeds,
        prompt_styles=args.prompt_styles,
        reward_models=args.reward_models,
        alphas=args.alphas,
        reward_checkpoints=named_paths(args.reward_checkpoint),
        tune_instruction=args.tune_instruction,
        logdir=args.logdir,
        workers=args.workers,
        progress=not args.no_progress,
        backend=args.backend,
        address=args.address,
        device=args.device,
    )
    print(f"{len(done)} run(s) finished in this call")
    return draw([str(args.logdir)], args.bootstrap_reps)


def plot(args: argparse.Namespace) -> int:
    """One experiment logdir (``--logdir``, or given alone), or run logdirs with their
    figure's options; an option the chosen kind does not take is refused, not dropped."""
    from lamp_agents.experiment.plots import is_experiment_logdir

    if args.logdir and args.logdirs:
        raise ValueError(f"give --logdir or logdirs, not both ({args.logdirs} would be ignored)")
    default = [str(default_logdir(DEFAULT_PRESET))]
    logdirs = [args.logdir] if args.logdir else args.logdirs or default
    figure = {"out": args.out, "window": args.window, "title": args.title}
    if len(logdirs) == 1 and is_experiment_logdir(logdirs[0]):
        options = [f"--{name}" for name, value in figure.items() if value is not None]
        if options:
            raise ValueError(f"{logdirs[0]} is an experiment's logdir, whose figures take no "
                             f"{', '.join(options)} (those are for run logdirs)")  # fmt: skip
        return draw(logdirs, args.bootstrap_reps or BOOTSTRAP_REPS)
    if args.bootstrap_reps is not None:
        raise ValueError("--bootstrap-reps is for an experiment's logdir: a figure of run "
                         "logdirs has no intervals")  # fmt: skip
    figure = {"out": "curves.png", "window": 5} | {k: v for k, v in figure.items() if v is not None}
    return draw(logdirs, BOOTSTRAP_REPS, **figure)


def draw(logdirs: list[str], reps: int, **run_figure: Any) -> int:
    """An experiment logdir's summary, table and figures (``reps`` bootstrap samples per
    interval), or one figure of run logdirs; prints what it wrote."""
    from lamp_agents.experiment.plots import is_experiment_logdir, plot_runs, report

    if len(logdirs) == 1 and is_experiment_logdir(logdirs[0]):
        table, files = report(logdirs[0], reps)
        print(table)
    else:
        files = [plot_runs(logdirs, **run_figure)]
    for path in files:
        print(f"wrote {path}")
    return 0


__all__ = ["DEFAULT_PRESET", "draw", "experiment", "named_paths", "plot"]
