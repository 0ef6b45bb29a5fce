"""``lamp train|pretrain|finetune --agent feature-sac``: the feature-SAC agent's commands.

lamp train --env LampReachTarget-v0 --steps 40000 --logdir runs/reach
lamp pretrain --steps 30000 --logdir runs/pre --set alpha=0.9 novelty=p2e
lamp finetune --checkpoint runs/pre --env LampPushButton-v0 --logdir runs/push
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from lamp_agents.common.settings import parse_assignments
from lamp_agents.feature_sac.config import FeatureSACConfig, get_config

EVAL_EVERY = 5_000  # env steps per evaluation unless --eval-every says otherwise


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    """``--set`` fields, and ``--max-episode-steps`` (a config field of this agent)."""
    overrides = parse_assignments(FeatureSACConfig, args.set)
    if args.max_episode_steps is not None:
        overrides["max_episode_steps"] = args.max_episode_steps
    return overrides


def _eval_every(args: argparse.Namespace) -> int:
    return EVAL_EVERY if args.eval_every is None else args.eval_every


def config(args: argparse.Namespace) -> FeatureSACConfig:
    """The config ``--preset`` and ``--set`` name (a ``ValueError`` says what is wrong)."""
    return get_config(args.preset or "default", **_overrides(args))


def _report(logdir: str) -> int:
    from pathlib import Path

    rows = (Path(logdir) / "curve.csv").read_text().splitlines()
    header, last = rows[0].split(","), rows[-1].split(",")
    print(f"{logdir}: last evaluation " + json.dumps(dict(zip(header, last, strict=True))))
    return 0


def train(args: argparse.Namespace) -> int:
    from lamp_agents.feature_sac.train import train_from_scratch

    train_from_scratch(
        args.env, config(args), args.steps, args.logdir, seed=args.seed,
        reward_model=args.reward_model, reward_checkpoint=args.reward_checkpoint,
        eval_every=_eval_every(args), device=args.device, progress=not args.no_progress,
    )  # fmt: skip
    return _report(args.logdir)


def pretrain(args: argparse.Namespace) -> int:
    import lamp_envs
    from lamp_agents.feature_sac.train import pretrain as run

    if args.env != lamp_envs.PRETRAIN_ENV_ID:
        raise ValueError(
            f"feature-SAC pretrains on {lamp_envs.PRETRAIN_ENV_ID} only, not {args.env!r}"
        )
    run(
        config(args), args.steps, args.logdir, seed=args.seed, prompt_style=args.prompt_style,
        reward_model=args.reward_model, reward_checkpoint=args.reward_checkpoint,
        eval_every=_eval_every(args), device=args.device, progress=not args.no_progress,
    )  # fmt: skip
    return _report(args.logdir)


def _check_language_model(args: argparse.Namespace) -> None:
    """Finetuning embeds the instruction with the pretraining's language model: a
    ``--reward-model`` / ``--reward-checkpoint`` naming another would be ignored, so refuse it."""
    from lamp_agents.feature_sac.train import read_run

    given = (args.reward_model, args.reward_checkpoint)
    if given == ("builtin", None):  # the defaults: nothing asked for
        return
    saved = read_run(args.checkpoint)  # the errors finetuning itself gives for a bad logdir
    used = (saved["reward_model"], saved["reward_checkpoint"])
    if given != used:
        raise ValueError(
            f"feature-SAC finetuning embeds the instruction with its pretraining's language "
            f"model ({used[0]}, checkpoint {used[1]}): leave out --reward-model / "
            "--reward-checkpoint"
        )


def _check_model_file(logdir: str) -> None:
    """Read the pretraining's model file the safe way before anything is written, so a file
    that is refused (:mod:`lamp_agents.sb3.safe_load`) leaves no new logdir behind."""
    from pathlib import Path

    from lamp_agents.feature_sac.train import MODEL_FILE
    from lamp_agents.sb3.safe_load import read_model

    if (Path(logdir) / MODEL_FILE).is_file():  # else finetuning says the pretraining did not end
        read_model(Path(logdir) / MODEL_FILE)


def finetune(args: argparse.Namespace) -> int:
    from lamp_agents.feature_sac.train import finetune as run

    if args.preset is not None:
        raise ValueError("feature-SAC finetuning takes the pretraining's config: use --set")
    _check_language_model(args)
    _check_model_file(args.checkpoint)
    run(
        args.checkpoint, args.env, args.steps, args.logdir, seed=args.seed,
        instruction=args.instruction, tune_instruction=args.tune_instruction,
        eval_every=_eval_every(args), device=args.device, progress=not args.no_progress,
        **_overrides(args),
    )  # fmt: skip
    return _report(args.logdir)


__all__ = ["config", "finetune", "pretrain", "train"]
