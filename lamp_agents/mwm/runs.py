"""The MWM agent's runs: training from scratch, LAMP pretraining and finetuning, each kept to
the run contract (:mod:`lamp_agents.common.runs`) around the loop of
:mod:`lamp_agents.mwm.train`.

Env steps are counted from the replay: every finished episode is on disk before anything else
happens, so a killed run restarts at its last finished episode with the weights of its last
checkpoint, and ends at the same step count (the first episode end at or past ``steps``) with
no episode lost. Episode ``k`` is reset to ``lamp_envs.seeds.training_episode_seed(seed, k)``,
so a resumed run meets the same scenes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch

import lamp_envs
from lamp_agents.common.devices import check_device
from lamp_agents.common.runs import (
    EVAL_EVERY,
    OpenRun,
    RunResult,
    check_pretrained,
    check_task,
    finetune_instruction,
    recorded_reward_model,
    reward_settings,
    run_once,
    run_record,
)
from lamp_agents.common.settings import finetuning_config
from lamp_agents.mwm.agent import MWMAgent
from lamp_agents.mwm.checkpoint import checkpoint_config, load_into, read_checkpoint
from lamp_agents.mwm.config import DEFAULT_PRESET, NETWORK_FIELDS, PRESETS, MWMConfig, get_config
from lamp_agents.mwm.envs import make_env, make_eval_envs
from lamp_agents.mwm.replay import Replay, VLMRelabeler
from lamp_agents.mwm.train import CHECKPOINT, evaluate, train, update
from lamp_rewards import DEFAULT_PROMPT_STYLE, InstructionWrapper, RewardModel, load_reward_model

AGENT = "mwm"


def _update_points(config: MWMConfig, env_steps: int) -> int:
    """How many update rounds a run has made by ``env_steps``: one at every multiple of
    ``train_every`` from ``prefill`` on (see :func:`~lamp_agents.mwm.train.train`)."""
    if env_steps < config.prefill:
        return 0
    return env_steps // config.train_every - (config.prefill - 1) // config.train_every


def _restore(agent: MWMAgent, replay: Replay, logdir: Path) -> None:
    """Continue a saved run: every part, the optimizers and the replay's sampler; then make the
    updates owed to episodes that landed after the checkpoint (a kill between an episode's file
    and the next checkpoint), so a resumed run ends with as many updates as an uninterrupted
    one."""
    if not (logdir / CHECKPOINT).exists():
        return
    state = read_checkpoint(logdir / CHECKPOINT)
    load_into(agent, state)
    replay.load_state_dict(state["replay"])
    owed = _update_points(agent.config, replay.num_steps)
    owed -= _update_points(agent.config, int(state["env_steps"]))
    for _ in range(max(owed, 0)):
        update(agent, replay)


def _run(
    run: OpenRun,
    agent: MWMAgent,
    env: InstructionWrapper,
    eval_envs: Sequence[InstructionWrapper],
    replay: Replay,
    steps: int,
    progress: bool,
    report: Callable[[int], object] | None,
) -> RunResult:
    """Resume (where an earlier attempt left a checkpoint) or start, train, close the envs."""
    record = run.record
    if run.resumed:
        _restore(agent, replay, run.logdir)
    extra = {k: record[k] for k in ("kind", "env_id", "seed")}
    extra |= {k: record[k] for k in ("prompt_style", "instruction", "pretrained") if k in record}
    try:
        env_steps, last_eval = train(
            agent, env, replay, steps, run.logdir, record["seed"], eval_envs,
            record["eval_every"], extra, progress, report,
        )  # fmt: skip
    finally:
        env.close()
        for eval_env in eval_envs:
            eval_env.close()
    return run.finish(env_steps, last_eval, agent)


def _record(kind: str, config: MWMConfig, **settings: Any) -> dict[str, Any]:
    return run_record(AGENT, kind, config, PRESETS, **settings)


def pretrain(
    env_id: str,
    logdir: str | Path,
    steps: int,
    config: MWMConfig | None = None,
    *,
    seed: int = 0,
    prompt_style: int = DEFAULT_PROMPT_STYLE,
    reward_model: str = "builtin",
    reward_checkpoint: str | None = None,
    eval_every: int = EVAL_EVERY,
    device: str = "cpu",
    progress: bool = True,
    report: Callable[[int], object] | None = None,
) -> RunResult:
    """Language-conditioned pretraining on ``env_id`` (any lamp env; the paper's is
    ``LampPretrain-v0``) with VLM-relabelled episodes (see the module docs)."""
    config = get_config() if config is None else config
    record = _record("pretrain", config, env_id=env_id, steps=steps, eval_every=eval_every,
                     seed=seed, device=device, prompt_style=prompt_style,
                     reward_model=reward_model, reward_checkpoint=reward_checkpoint)  # fmt: skip

    def start(run: OpenRun) -> RunResult:
        torch.manual_seed(seed)
        model = load_reward_model(reward_model, reward_checkpoint, device=device)
        env = make_env(env_id, model, config, prompt_style)
        eval_envs = make_eval_envs(env_id, model, config, prompt_style=prompt_style)
        agent = MWMAgent(config, env.observation_space, env.action_space, "vlm_reward", device)
        replay = Replay(run.logdir / "replay", config.replay_capacity, seed=seed,
                        relabel=VLMRelabeler(model))  # fmt: skip
        return _run(run, agent, env, eval_envs, replay, steps, progress, report)

    return run_once(logdir, record, start)


def train_from_scratch(
    env_id: str,
    logdir: str | Path,
    steps: int,
    config: MWMConfig | None = None,
    *,
    seed: int = 0,
    reward_model: str = "builtin",
    reward_checkpoint: str | None = None,
    eval_every: int = EVAL_EVERY,
    device: str = "cpu",
    progress: bool = True,
    report: Callable[[int], object] | None = None,
) -> RunResult:
    """Every part trained on ``env_id``'s task reward, the critic included (the paper's scratch
    baseline), conditioned on the task's first instruction (embedded by ``reward_model``)."""
    check_task(env_id)
    config = get_config() if config is None else config
    instruction = lamp_envs.instructions(env_id)[0]
    record = _record("scratch", config, env_id=env_id, steps=steps, eval_every=eval_every,
                     seed=seed, device=device, instruction=instruction,
                     reward_model=reward_model, reward_checkpoint=reward_checkpoint)  # fmt: skip

    def start(run: OpenRun) -> RunResult:
        torch.manual_seed(seed)
        model = load_reward_model(reward_model, reward_checkpoint, device=device)
        env = make_env(env_id, model, config, instruction=instruction)
        eval_envs = make_eval_envs(env_id, model, config, instruction=instruction)
        agent = MWMAgent(config, env.observation_space, env.action_space, "reward", device)
        agent.start_task_training()
        replay = Replay(run.logdir / "replay", config.replay_capacity, seed=seed)
        return _run(run, agent, env, eval_envs, replay, steps, progress, report)

    return run_once(logdir, record, start)


def choose_instruction(
    agent: MWMAgent, env_id: str, model: RewardModel, candidates: int, seed: int
) -> tuple[str, dict[str, float]]:
    """The paper's appendix: among ``candidates`` instructions of the task, the one whose
    zero-shot (greedy, before finetuning) episode return is highest; returns it and the returns."""
    instructions = lamp_envs.instructions(env_id)[:candidates]
    returns = {}
    for instruction in instructions:
        env = make_env(env_id, model, agent.config, instruction=instruction)
        returns[instruction] = evaluate(agent, [env], 1, seed, video=None)["return"]
        env.close()
    return max(returns, key=returns.get), returns


def finetune(
    env_id: str,
    logdir: str | Path,
    steps: int,
    pretrained: str | Path,
    *,
    seed: int = 0,
    instruction: str | None = None,
    tune_instruction: int = 0,
    eval_every: int = EVAL_EVERY,
    device: str = "cpu",
    progress: bool = True,
    report: Callable[[int], object] | None = None,
    **overrides: Any,
) -> RunResult:
    """Finetune a pretrained agent (its logdir) on ``env_id``'s task reward, conditioned on one
    instruction (the task's first, the one given, or the best of ``tune_instruction``) embedded
    by the pretraining's language model.

    Everything is finetuned but the critic, which is linear-probed; exploration is off. The
    config is the pretraining's; ``overrides`` change fields such as the schedule (the
    networks' sizes stay the checkpoint's)."""
    check_task(env_id)
    saved = check_pretrained(pretrained, AGENT)
    state = read_checkpoint(Path(pretrained) / CHECKPOINT)
    config = finetuning_config(checkpoint_config(state), overrides, NETWORK_FIELDS)
    check_device(device)
    settings = reward_settings(saved)
    model = recorded_reward_model(saved, device)
    probe_env = make_env(env_id, model, config, instruction=lamp_envs.instructions(env_id)[0])
    agent = MWMAgent(config, probe_env.observation_space, probe_env.action_space, "reward",
                     device)  # fmt: skip
    probe_env.close()
    load_into(agent, state, parts=agent.model_parts(), optimizers=False)
    agent.start_finetuning()

    def tune() -> str:
        torch.manual_seed(seed)
        return choose_instruction(agent, env_id, model, tune_instruction, seed)[0]

    instruction = finetune_instruction(logdir, env_id, instruction, tune_instruction, tune)
    record = _record("finetune", config, env_id=env_id, steps=steps, eval_every=eval_every,
                     seed=seed, device=device, pretrained=str(pretrained),
                     instruction=instruction, tune_instruction=tune_instruction,
                     **settings)  # fmt: skip

    def start(run: OpenRun) -> RunResult:
        torch.manual_seed(seed)
        env = make_env(env_id, model, config, instruction=instruction)
        eval_envs = make_eval_envs(env_id, model, config, instruction=instruction)
        replay = Replay(run.logdir / "replay", config.replay_capacity, seed=seed)
        return _run(run, agent, env, eval_envs, replay, steps, progress, report)

    return run_once(logdir, record, start)


def with_novelty(config: MWMConfig, alpha: float, novelty: str) -> MWMConfig:
    """``config`` pretraining on ``alpha * r_novelty + (1 - alpha) * r_LAMP``, the novelty
    (``exploration``) ``novelty`` names, none at ``alpha == 0`` (an experiment's arm)."""
    return replace(config, exploration=novelty if alpha > 0 else "none", alpha=alpha)


__all__ = [
    "AGENT",
    "DEFAULT_PRESET",
    "PRESETS",
    "MWMConfig",
    "choose_instruction",
    "finetune",
    "get_config",
    "pretrain",
    "train_from_scratch",
    "with_novelty",
]
