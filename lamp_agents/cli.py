"""``lamp``: the command line of the LAMP agents (``lamp --help`` lists the subcommands).

    lamp experiment --preset small --tasks LampReachTarget-v0 LampPickAndLift-v0 --seeds 0 1
    lamp plot --logdir lamp_runs/experiment
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from lamp_agents.experiment import ARMS, PRESETS, TASK_IDS

DEFAULT_LOGDIR = "lamp_runs/experiment"


def _experiment(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from lamp_agents.experiment import get_preset, run_experiment, with_overrides

    try:
        config = with_overrides(
            get_preset(args.preset),
            pretrain_steps=args.pretrain_steps,
            finetune_steps=args.finetune_steps,
        )
        done = run_experiment(
            config,
            tasks=args.tasks,
            arms=args.arms,
            seeds=args.seeds,
            logdir=args.logdir,
            workers=args.workers,
            progress=not args.no_progress,
        )
    except ValueError as error:
        parser.error(str(error))  # exits with status 2 and the message (valid names included)
    print(f"{len(done)} run(s) finished in this call")
    return _plot(args)


def _plot(args: argparse.Namespace) -> int:
    from lamp_agents.plots import plot_finetune_curves

    figure, table_path, table = plot_finetune_curves(args.logdir)
    print(table)
    print(f"figure: {figure}\ntable:  {table_path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lamp", description="LAMP agents: the pretraining comparison and its plots."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    exp = sub.add_parser(
        "experiment",
        help="pretrain + finetune the four arms (Figure 5), resumable",
        description="Run the scratch / rnd / lamp / lamp_rnd comparison; finished runs in "
        "LOGDIR are skipped, so re-running a killed experiment resumes it.",
    )
    exp.add_argument("--preset", default="small", help=f"one of {', '.join(PRESETS)}")
    exp.add_argument(
        "--tasks",
        nargs="+",
        default=["LampReachTarget-v0", "LampPickAndLift-v0"],
        help=f"downstream env ids among {', '.join(TASK_IDS)}",
    )
    exp.add_argument("--arms", nargs="+", default=list(ARMS), help=f"among {', '.join(ARMS)}")
    exp.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    exp.add_argument("--logdir", default=DEFAULT_LOGDIR)
    exp.add_argument("--workers", type=int, default=2, help="worker processes (0: in-process)")
    exp.add_argument("--pretrain-steps", type=int, help="override the preset's")
    exp.add_argument("--finetune-steps", type=int, help="override the preset's")
    exp.add_argument("--no-progress", action="store_true", help="no progress bar")
    exp.set_defaults(handler=lambda args: _experiment(args, exp))

    plot = sub.add_parser("plot", help="redraw the figure and table from a logdir's results.csv")
    plot.add_argument("--logdir", default=DEFAULT_LOGDIR)
    plot.set_defaults(handler=_plot)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``lamp`` console script."""
    args = build_parser().parse_args(argv)
    return args.handler(args)


if __name__ == "__main__":
    raise SystemExit(main())
