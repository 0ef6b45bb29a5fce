"""``lamp train|pretrain|finetune --agent mwm``: the MWM agent's commands.

    lamp train --agent mwm --preset small --env LampReachTarget-v0 --steps 30000 --logdir runs/s
    lamp pretrain --agent mwm --preset small --steps 30000 --logdir runs/pretrain
    lamp pretrain --agent mwm --preset small --set exploration=rnd alpha=0.5 --logdir runs/rnd
    lamp finetune --agent mwm --checkpoint runs/pretrain/checkpoint.pt --env LampPickUpCup-v0 \
        --steps 20000 --logdir runs/finetune_cup --tune-instruction 3

    lamp plot runs/pretrain runs/finetune_cup --out curves.png

Re-running a command with the same logdir resumes it.
"""

from __future__ import annotations

import argparse
from typing import Any

from lamp_agents.common.settings import parse_assignments
from lamp_agents.mwm.config import MWMConfig

DEFAULT_PRESET = "small"


def _reward_model(args: argparse.Namespace) -> Any:
    from lamp_rewards import load_reward_model

    return load_reward_model(args.reward_model, args.reward_checkpoint, device=args.device)


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    """``--set`` fields, and ``--eval-every`` (a config field of this agent)."""
    overrides = parse_assignments(MWMConfig, args.set)
    if args.eval_every is not None:
        if overrides.get("eval_every", args.eval_every) != args.eval_every:
            raise ValueError("--eval-every and --set eval_every disagree: give one")
        overrides["eval_every"] = args.eval_every
    return overrides


def config(args: argparse.Namespace) -> MWMConfig:
    """The config ``--preset``, ``--set`` and ``--eval-every`` name (a ``ValueError`` says what
    is wrong)."""
    from lamp_agents.mwm.config import get_config

    return get_config(args.preset or DEFAULT_PRESET, **_overrides(args))


def _print_result(result: Any) -> int:
    print(
        f"{result.logdir}: {result.env_steps} env steps, {result.episodes} episodes, "
        f"{result.train_steps} updates"
    )
    if result.last_eval:
        print("last evaluation: " + ", ".join(f"{k} {v:.3f}" for k, v in result.last_eval.items()))
    return 0


def train(args: argparse.Namespace) -> int:
    from lamp_agents.mwm.train import train_from_scratch

    result = train_from_scratch(
        config(args),
        args.env,
        args.logdir,
        steps=args.steps,
        seed=args.seed,
        reward_model=_reward_model(args),
        device=args.device,
        max_episode_steps=args.max_episode_steps,
        progress=not args.no_progress,
    )
    return _print_result(result)


def pretrain(args: argparse.Namespace) -> int:
    from lamp_agents.mwm.train import pretrain as run

    result = run(
        config(args),
        args.logdir,
        env_id=args.env,
        steps=args.steps,
        seed=args.seed,
        reward_model=_reward_model(args),
        prompt_style=args.prompt_style,
        device=args.device,
        max_episode_steps=args.max_episode_steps,
        progress=not args.no_progress,
    )
    return _print_result(result)


def finetune(args: argparse.Namespace) -> int:
    from lamp_agents.mwm.train import finetune as run

    result = run(
        args.checkpoint,
        args.env,
        args.logdir,
        steps=args.steps,
        seed=args.seed,
        instruction=args.instruction,
        tune_instruction=args.tune_instruction,
        reward_model=_reward_model(args),
        device=args.device,
        max_episode_steps=args.max_episode_steps,
        progress=not args.no_progress,
        preset=args.preset,
        **_overrides(args),
    )
    return _print_result(result)


__all__ = ["config", "finetune", "pretrain", "train"]
