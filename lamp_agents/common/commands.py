"""``lamp train|pretrain|finetune --agent NAME``: the same three commands for every agent of
:mod:`lamp_agents.common.registry`, each flag meaning the same thing for all of them.

    lamp train --env LampReachTarget-v0 --steps 40000 --logdir runs/reach
    lamp pretrain --agent mwm --steps 30000 --logdir runs/pre --set alpha=0.9
    lamp finetune --agent mwm --checkpoint runs/pre --env LampPushButton-v0 --logdir runs/push

Re-running a command resumes a killed run and does nothing for a finished one
(:mod:`lamp_agents.common.runs`).
"""

from __future__ import annotations

import argparse
from typing import Any

from lamp_agents.common.registry import get_agent
from lamp_agents.common.runs import RunResult, read_record


def overrides(args: argparse.Namespace) -> dict[str, Any]:
    """``--set`` fields, and ``--max-episode-steps`` (every agent's config field)."""
    values = get_agent(args.agent).overrides(args.set)
    if args.max_episode_steps is not None:
        if values.get("max_episode_steps", args.max_episode_steps) != args.max_episode_steps:
            raise ValueError("--max-episode-steps and --set max_episode_steps disagree: give one")
        values["max_episode_steps"] = args.max_episode_steps
    return values


def config(args: argparse.Namespace) -> Any:
    """The config ``--preset`` and ``--set`` name (a ``ValueError`` says what is wrong)."""
    api = get_agent(args.agent).api()
    return api.get_config(args.preset or api.DEFAULT_PRESET, **overrides(args))


def _common(args: argparse.Namespace) -> dict[str, Any]:
    from transformers.utils import logging as transformers_logging

    transformers_logging.disable_progress_bar()  # its "Loading weights" bar garbles the run's
    return {"seed": args.seed, "eval_every": args.eval_every, "device": args.device,
            "progress": not args.no_progress}  # fmt: skip


def _report(result: RunResult) -> int:
    before = result.agent is None  # reported by the run contract without running
    what = "had finished before: nothing to do" if before else "finished"
    print(f"{result.logdir}: {what} ({result.env_steps} env steps)")
    if result.last_eval:
        print("last evaluation: " + ", ".join(f"{k} {v:.3f}" for k, v in result.last_eval.items()))
    return 0


def train(args: argparse.Namespace) -> int:
    api = get_agent(args.agent).api()
    result = api.train_from_scratch(
        args.env, args.logdir, args.steps, config(args), reward_model=args.reward_model,
        reward_checkpoint=args.reward_checkpoint, **_common(args),
    )  # fmt: skip
    return _report(result)


def pretrain(args: argparse.Namespace) -> int:
    api = get_agent(args.agent).api()
    result = api.pretrain(
        args.env, args.logdir, args.steps, config(args), prompt_style=args.prompt_style,
        reward_model=args.reward_model, reward_checkpoint=args.reward_checkpoint,
        **_common(args),
    )  # fmt: skip
    return _report(result)


def _check_language_model(args: argparse.Namespace) -> None:
    """Finetuning embeds the instruction with the pretraining's language model: a
    ``--reward-model`` / ``--reward-checkpoint`` naming another would be ignored, so refuse it."""
    given = (args.reward_model, args.reward_checkpoint)
    saved = read_record(args.checkpoint) if given != ("builtin", None) else None
    if saved is None:  # the defaults, or no pretraining there (finetune says so)
        return
    used = (saved.get("reward_model"), saved.get("reward_checkpoint"))
    if given != used:
        raise ValueError(
            f"finetuning embeds the instruction with its pretraining's language model "
            f"({used[0]}, checkpoint {used[1]}): leave out --reward-model / --reward-checkpoint"
        )


def finetune(args: argparse.Namespace) -> int:
    if args.preset is not None:
        raise ValueError("finetuning takes the pretraining's config: use --set, not --preset")
    _check_language_model(args)
    api = get_agent(args.agent).api()
    result = api.finetune(
        args.env, args.logdir, args.steps, args.checkpoint, instruction=args.instruction,
        tune_instruction=args.tune_instruction, **_common(args), **overrides(args),
    )  # fmt: skip
    return _report(result)


__all__ = ["config", "finetune", "overrides", "pretrain", "train"]
