"""``lamp``: the command line of the LAMP agents (``lamp --help`` lists the subcommands).

lamp experiment --preset quick   # the whole comparison in minutes -> lamp_runs/quick
lamp experiment --preset small --tasks LampReachTarget-v0 LampPickAndLift-v0 --seeds 0 1
lamp plot --logdir lamp_runs/small            # an experiment's table and figures, redrawn
lamp plot runs/reach runs/push --out curves.png  # runs' learning curves, any agent
lamp train --env LampReachTarget-v0 --steps 40000 --logdir runs/reach  # feature-SAC
lamp pretrain --steps 30000 --logdir runs/pre --set alpha=0.9
lamp finetune --checkpoint runs/pre --env LampPushButton-v0 --logdir runs/push
lamp pretrain --agent mwm --steps 30000 --logdir runs/mwm_pre  # any agent: mwm, ppo
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from lamp_agents.common.arguments import (
    device_name,
    folder,
    non_negative_int,
    positive_int,
    prompt_style,
    refuse,
    run_seed,
    unit_interval,
)
from lamp_agents.common.locks import LogdirInUse, check_run_logdir, logdir_kind
from lamp_agents.common.registry import AGENTS, DEFAULT_AGENT, get_agent
from lamp_agents.common.runs import EVAL_EVERY, package_version
from lamp_agents.experiment import ARMS, PRESETS, TASK_IDS
from lamp_agents.experiment.backends import BACKENDS
from lamp_agents.experiment.commands import DEFAULT_PRESET
from lamp_agents.experiment.stats import BOOTSTRAP_REPS
from lamp_envs import ENV_IDS, PRETRAIN_ENV_ID, instructions
from lamp_rewards import DEFAULT_PROMPT_STYLE


def _bootstrap_argument(
    parser: argparse.ArgumentParser, default: int | None = BOOTSTRAP_REPS
) -> None:
    parser.add_argument(
        "--bootstrap-reps", type=positive_int, default=default, metavar="N",
        help="bootstrap samples per 95%% interval of the summary and figures "
        f"(default {BOOTSTRAP_REPS}; fewer: faster, coarser intervals)",
    )  # fmt: skip


def _experiment_command(name: str, parser: argparse.ArgumentParser) -> Callable[[Any], int]:
    """The handler of ``lamp experiment`` / ``lamp plot``
    (:mod:`lamp_agents.experiment.commands`), usage errors as exit 2."""

    def handler(args: argparse.Namespace) -> int:
        from lamp_agents.experiment import commands

        try:
            return getattr(commands, name)(args)
        except (ValueError, OSError) as error:  # OSError: a logdir that is a file, unwritable
            refuse(parser, str(error))  # the message names the valid values

    return handler


def _diagnose(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from lamp_agents.mwm.diagnostics import diagnose, save

    kind = logdir_kind(args.logdir)
    if kind not in (None, "mwm"):
        what = "an experiment's logdir" if kind == "experiment" else f"a {kind} agent's run"
        refuse(parser, f"{args.logdir} is {what}: lamp diagnose checks an MWM run's folder "
                     "(lamp train / finetune --agent mwm)")  # fmt: skip
    try:
        diagnosis = diagnose(
            args.logdir, args.episodes, device=args.device,
            max_episode_steps=args.max_episode_steps,
        )  # fmt: skip
        files = save(diagnosis, args.out or Path(args.logdir) / "diagnosis")
    except (ValueError, OSError) as error:  # FileNotFoundError: no checkpoint there
        refuse(parser, str(error))
    print(diagnosis.table())
    for path in files:
        print(f"wrote {path}")
    return 0


# Written out, not built from the registry: that would import every agent on ``lamp --help``;
# a test checks it against each agent's PRESETS.
AGENT_PRESETS = (
    "agent presets (network sizes and schedule; --set FIELD=VALUE changes any field): "
    "feature-sac: default (its default), tiny; mwm: small (its default), small-features, "
    "paper, tiny; ppo: default (its default), tiny"
)


def _agent_command(name: str, parser: argparse.ArgumentParser) -> Callable[[Any], int]:
    """The handler of ``lamp NAME``: the chosen agent's own function, usage errors as exit 2."""

    def handler(args: argparse.Namespace) -> int:
        from lamp_agents.common import commands

        chosen, args.agent = args.agent, args.agent or _default_agent(name, args)
        try:
            check_run_logdir(args.logdir, args.agent)
            if name == "finetune":
                _check_instruction(args)
            return getattr(commands, name)(args)
        except ValueError as error:
            refuse(parser, str(error) + ("" if chosen else _other_agent_hint(args)))
        except (OSError, LogdirInUse) as error:  # OSError: a bad or unwritable path
            refuse(parser, str(error))

    return handler


def _default_agent(name: str, args: argparse.Namespace) -> str:
    """The agent a command without ``--agent`` runs: a finetuning's is its pretraining's
    (``config.json`` names it), any other command's :data:`DEFAULT_AGENT`."""
    pretrained = logdir_kind(args.checkpoint) if name == "finetune" else None
    return pretrained if pretrained in AGENTS else DEFAULT_AGENT


def _check_instruction(args: argparse.Namespace) -> None:
    """``--instruction`` must say something, and cannot be given with ``--tune-instruction``
    (which it would silently override); ``--tune-instruction`` counts the task's own
    instructions."""
    if args.instruction is not None and not args.instruction.strip():
        raise ValueError("--instruction is empty: give the instruction, or leave it out for the "
                         "task's first")  # fmt: skip
    if args.instruction is not None and args.tune_instruction:
        raise ValueError("give --instruction or --tune-instruction, not both (the instruction "
                         "given would be used, untuned)")  # fmt: skip
    known = len(instructions(args.env)) if args.env in ENV_IDS else None
    if known is not None and args.tune_instruction > known:
        raise ValueError(f"--tune-instruction {args.tune_instruction}: {args.env} has "
                         f"{known} instructions")  # fmt: skip


def _names_its_own(args: argparse.Namespace) -> bool:
    """Whether ``--preset`` is ``args.agent``'s and its config parses every ``--set``."""
    agent = get_agent(args.agent)
    api = agent.api()
    if (args.preset or api.DEFAULT_PRESET) not in api.PRESETS:
        return False
    try:
        agent.overrides(args.set or ())
    except ValueError:
        return False
    return True


def _other_agent_hint(args: argparse.Namespace) -> str:
    """Where ``--preset`` / ``--set`` fail for the default agent but suit another one (``lamp
    pretrain --preset small --set rssm_deter=128`` means MWM), say which ``--agent`` to add;
    nothing where the error is not the config's."""
    from lamp_agents.common.commands import config

    if args.preset is None and not args.set:
        return ""
    try:
        config(args)
        return ""  # the default agent takes this config: the error is another one
    except ValueError:
        pass
    if _names_its_own(args):
        return ""  # its preset and fields, a value out of range: another agent is no fix
    for other in AGENTS:
        if other == args.agent:
            continue
        try:
            config(argparse.Namespace(**{**vars(args), "agent": other}))
        except ValueError:
            continue
        return f" (the {other} agent takes these settings: add --agent {other})"
    return ""


def _run_arguments(parser: argparse.ArgumentParser, steps: int, finetune: bool = False) -> None:
    """What every agent command takes: the agent, its config, the run's settings. Finetuning
    takes its config and language model from the pretraining: there ``--preset`` and another
    ``--reward-model`` are refused with a reason, and left out of the help."""
    from lamp_rewards import MODEL_LOADERS

    parser.add_argument(
        "--agent", choices=list(AGENTS),
        help=f"the agent (default: {DEFAULT_AGENT}; a finetuning's, its pretraining's): "
        + "; ".join(f"{a.name}, {a.summary}" for a in AGENTS.values()),
    )  # fmt: skip
    hidden = argparse.SUPPRESS
    parser.add_argument("--preset", help=hidden if finetune else "the agent's preset (see below)")
    parser.add_argument(
        "--set", nargs="+", action="extend", default=[], metavar="FIELD=VALUE",
        help="override config fields (repeatable: every --set given applies)",
    )
    parser.add_argument(
        "--steps", type=positive_int, default=steps, help=f"env steps in all (default {steps})"
    )
    parser.add_argument("--logdir", required=True, type=folder, help="the run's folder")
    parser.add_argument(
        "--seed", type=run_seed, default=0,
        help="the run's seed, 0-999 (networks, exploration, training layouts; default 0)",
    )  # fmt: skip
    parser.add_argument(
        "--device", default="cpu", type=device_name, help="cpu (default), cuda, cuda:1, ..."
    )
    parser.add_argument(
        "--reward-model",
        default="builtin",
        choices=sorted(MODEL_LOADERS),
        help=hidden if finetune else "the VLM that rewards pretraining and embeds instructions",
    )
    parser.add_argument(
        "--reward-checkpoint",
        help=hidden if finetune else "local weights for r3m / clip-zest / video",
    )
    episode = "the pretraining's" if finetune else "the env's 150"
    parser.add_argument(
        "--max-episode-steps", type=positive_int,
        help=f"env steps per episode, {episode} unless given (--set max_episode_steps=N)",
    )  # fmt: skip
    parser.add_argument(
        "--eval-every", type=positive_int, default=EVAL_EVERY,
        help="env steps between two greedy evaluations (each also saves the checkpoint; the "
        "run's end is evaluated too; default %(default)s)",
    )  # fmt: skip
    parser.add_argument(
        "--no-progress", action="store_true", help="no progress bar (nor its evaluation lines)"
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lamp",
        description="LAMP agents: training, pretraining and finetuning (feature-SAC, the "
        "default, MWM or PPO: the same commands and flags for each), the pretraining "
        "comparison and its plots, and an MWM run's diagnosis. Re-running a train / "
        "pretrain / finetune command resumes a killed run and does nothing for a finished "
        "one; the same --logdir with other settings is refused, naming them.",
    )
    parser.add_argument("--version", action="version", version=f"lamp {package_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    exp = sub.add_parser(
        "experiment",
        help="pretrain + finetune the paper's arms (Figure 5) and their statistics, resumable",
        description="Run the scratch / p2e / rnd / lamp / vlm comparison (ablations: prompt "
        "styles, reward models, the lamp arm's alpha), then write summary.json (rliable: IQM "
        "success AUC with 95% intervals, probabilities of improvement) and the figures; "
        "finished runs in LOGDIR are skipped, so re-running a killed experiment resumes it.",
        epilog="experiment presets (step budgets): tiny (tests), quick (the main job: scratch, "
        "p2e, lamp on LampReachTarget-v0), small (2 tasks x 3 seeds x 4 arms), grasp "
        "(LampPickUpCup-v0 x 3 seeds x 4 arms), table (scratch on all 8 tasks x 3 seeds), "
        "paper (8 tasks, paper budgets, a GPU). " + AGENT_PRESETS,
    )
    exp.add_argument(
        "--preset",
        default=DEFAULT_PRESET,
        help=f"one of {', '.join(PRESETS)} (default %(default)s)",
    )
    exp.add_argument(
        "--agent", default=DEFAULT_AGENT, choices=list(AGENTS),
        help=f"the agent every arm uses (default: {DEFAULT_AGENT})",
    )  # fmt: skip
    exp.add_argument(
        "--set", nargs="+", action="extend", default=[], metavar="FIELD=VALUE",
        help="override agent config fields (repeatable: every --set given applies)",
    )
    exp.add_argument(
        "--tasks", nargs="+", help=f"downstream env ids among {', '.join(TASK_IDS)} (default: "
        "the preset's)",
    )  # fmt: skip
    exp.add_argument("--arms", nargs="+", help=f"among {', '.join(ARMS)} (default: the preset's)")
    exp.add_argument(
        "--seeds", nargs="+", type=run_seed,
        help="the seeds each arm runs, e.g. 0 1 2 (default: the preset's)",
    )  # fmt: skip
    exp.add_argument(
        "--prompt-styles", nargs="+", type=prompt_style, default=[DEFAULT_PROMPT_STYLE],
        help=f"Figure 6: e.g. 1 2 6 (default: {DEFAULT_PROMPT_STYLE})",
    )  # fmt: skip
    exp.add_argument(
        "--reward-models", nargs="+", default=["builtin"],
        help="Figure 7: e.g. builtin r3m clip-zest video (default: builtin)",
    )  # fmt: skip
    exp.add_argument(
        "--alphas", nargs="+", type=unit_interval, default=[], metavar="ALPHA",
        help="the lamp arm's novelty weights, e.g. 0.5 0.9 (p2e is alpha 1, vlm alpha 0)",
    )  # fmt: skip
    exp.add_argument(
        "--reward-checkpoint", nargs="+", action="extend", default=[], metavar="NAME=PATH",
        help="local weights of each non-builtin reward model",
    )  # fmt: skip
    exp.add_argument(
        "--tune-instruction", type=non_negative_int, default=0, metavar="N",
        help="finetune on the best zero-shot of the task's first N instructions",
    )  # fmt: skip
    exp.add_argument("--logdir", type=folder, help="(default: lamp_runs/PRESET)")
    exp.add_argument(
        "--workers", type=non_negative_int, default=2,
        help="worker processes (default 2; 0: in-process); with --backend ray, a local Ray's "
        "CPUs",
    )  # fmt: skip
    exp.add_argument(
        "--backend", choices=BACKENDS, default="local",
        help="local: a process pool of --workers; ray: Ray tasks (pip install -e '.[ray]')",
    )  # fmt: skip
    exp.add_argument(
        "--address", help="ray: a running cluster's address (default: a local Ray of --workers)"
    )
    exp.add_argument(
        "--device", default="cpu",
        help="every run's torch device: cpu (default), cuda, cuda:1 (ray: cuda, one GPU per "
        "unit)",
    )  # fmt: skip
    exp.add_argument("--pretrain-steps", type=positive_int, help="override the preset's")
    exp.add_argument("--finetune-steps", type=positive_int, help="override the preset's")
    exp.add_argument("--eval-every", type=positive_int, help="override the preset's")
    exp.add_argument("--no-progress", action="store_true", help="no progress bar")
    _bootstrap_argument(exp)
    exp.set_defaults(handler=_experiment_command("experiment", exp))

    plot = sub.add_parser(
        "plot",
        help="draw an experiment's summary.json, table and figures, or runs' learning curves",
        description="One experiment logdir: its summary, table and figures, redrawn. Run "
        "logdirs (lamp train / pretrain / finetune, any agent): one figure of their "
        "evaluations' success and return (and MWM's training-episode returns).",
    )
    plot.add_argument(
        "logdirs", nargs="*",
        help="an experiment logdir, or run logdirs (default: the quick experiment's)",
    )  # fmt: skip
    plot.add_argument("--logdir", help="an experiment logdir (the same as giving it alone)")
    plot.add_argument("--out", help="the runs' figure (PNG; default curves.png)")
    plot.add_argument(
        "--window", type=positive_int, help="episodes per average (runs; default 5)"
    )
    plot.add_argument("--title", help="the runs' figure's title")
    _bootstrap_argument(plot, default=None)
    plot.set_defaults(handler=_experiment_command("plot", plot))

    diag = sub.add_parser(
        "diagnose",
        help="check an MWM task run: reward head, critic, imagination, actions, features",
        description="Five checks of a trained MWM task run (lamp train / finetune --agent "
        "mwm), the first three on scripted-expert episodes of its task on held-out layouts: "
        "the reward head against the reward, the critic against the real return-to-go, "
        "open-loop imagined reward sums against the real ones; then the share of actions at "
        "+-1 over training, and how much of the reward a probe finds in proprio, the MAE's "
        "tokens and the world model's latent of the run's own episodes. Writes diagnosis.json "
        "and diagnosis.png.",
    )
    diag.add_argument("logdir", help="the run's folder")
    diag.add_argument(
        "--episodes", type=positive_int, default=5, help="expert episodes (default 5)"
    )
    diag.add_argument(
        "--max-episode-steps", type=positive_int,
        help="env steps per expert episode (default: the run's own)",
    )  # fmt: skip
    diag.add_argument("--out", help="the folder for the files (default: LOGDIR/diagnosis)")
    diag.add_argument("--device", default="cpu", type=device_name, help="cpu (default), cuda, ...")
    diag.set_defaults(handler=lambda args: _diagnose(args, diag))

    train = sub.add_parser(
        "train",
        help="train an agent from scratch on a downstream task",
        description="Every part of the agent trained on the task's shaped reward; greedy "
        "evaluations on layouts no training episode used.",
        epilog=AGENT_PRESETS,
    )
    train.add_argument("--env", required=True, help="a downstream lamp env id")
    _run_arguments(train, steps=40_000)

    pre = sub.add_parser(
        "pretrain",
        help="pretrain an agent with VLM rewards and novelty",
        description="Language-conditioned pretraining on LampPretrain-v0, reward "
        "alpha * r_novelty + (1 - alpha) * r_LAMP (alpha, the novelty kind: config fields; "
        "feature-sac: p2e or rnd; mwm: exploration p2e, rnd or none; ppo: RND only). "
        "feature-sac and ppo pretrain on LampPretrain-v0 only; mwm on any lamp env.",
        epilog=AGENT_PRESETS,
    )
    pre.add_argument(
        "--env", default=PRETRAIN_ENV_ID,
        help=f"the pretraining env (default {PRETRAIN_ENV_ID}; mwm: any lamp env)",
    )  # fmt: skip
    pre.add_argument(
        "--prompt-style", type=prompt_style, default=DEFAULT_PROMPT_STYLE,
        help=f"the paper's style 1-6 (default {DEFAULT_PROMPT_STYLE})",
    )  # fmt: skip
    _run_arguments(pre, steps=30_000)

    fin = sub.add_parser(
        "finetune",
        help="finetune a pretrained agent on a downstream task",
        description="Finetune the pretrained actor on the task's shaped reward; the critic "
        "becomes what finetune_critic names (feature-sac: fresh, re-initialised, by default; "
        "ppo: probe; =probe is the paper's linear probe, =bodies trains the pretrained body "
        "under a fresh head). MWM follows the paper: its critic is linear-probed on the world "
        "model's latent. The networks' sizes, the config (--set changes a field) and the "
        "language model that embeds the instruction are the pretraining's.",
    )
    fin.add_argument(
        "--checkpoint", required=True,
        help="the pretraining's logdir (lamp pretrain --logdir); its agent is this run's",
    )
    fin.add_argument("--env", required=True, help="a downstream lamp env id")
    fin.add_argument("--instruction", help="condition on this (default: the task's first)")
    fin.add_argument(
        "--tune-instruction", type=non_negative_int, default=0, metavar="N",
        help="pick the best zero-shot of the task's first N instructions (feature-sac, mwm)",
    )  # fmt: skip
    _run_arguments(fin, steps=20_000, finetune=True)
    for name, command in (("train", train), ("pretrain", pre), ("finetune", fin)):
        command.set_defaults(handler=_agent_command(name, command))
    return parser


class _PrintHandler(logging.Handler):
    """The package's INFO messages (a run resumed or extended) as plain lines on stdout."""

    def emit(self, record: logging.LogRecord) -> None:
        print(self.format(record), flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``lamp`` console script."""
    args = build_parser().parse_args(argv)
    package_log = logging.getLogger("lamp")
    if not any(isinstance(handler, _PrintHandler) for handler in package_log.handlers):
        package_log.addHandler(_PrintHandler())
        package_log.setLevel(logging.INFO)
    try:
        return args.handler(args)
    except KeyboardInterrupt:  # Ctrl-C: one line, not the traceback of wherever it landed
        resumes = args.command in ("train", "pretrain", "finetune", "experiment")
        again = " (the same command goes on from the last checkpoint)" if resumes else ""
        print(f"\nlamp {args.command}: interrupted{again}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
