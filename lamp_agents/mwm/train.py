"""The pretraining and finetuning loops of the MWM agent, resumable from their logdir.

A logdir holds::

    checkpoint.pt    every part, the optimizers, the replay's sampler state (every
                     ``checkpoint_every`` env steps, at an episode's end, and at the end)
    replay/          every finished episode as one .npz (frames stored once, both rewards)
    metrics.csv      one row per finished episode and per logged update window
    eval/            success rate and return of greedy episodes, and a GIF of the first
    tensorboard/     the same scalars, when the tensorboard package is installed

Env steps are counted from the replay: every finished episode is on disk before anything else
happens, so a killed run restarts at its last finished episode with the weights of its last
checkpoint, and ends at the same step count (the first episode end at or past ``steps``) with
no episode lost. Episode ``k`` is reset to ``lamp_envs.seeds.training_episode_seed(seed, k)``,
so a resumed run meets the same scenes.
"""

from __future__ import annotations

import csv
import math
import time
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

import lamp_envs
from lamp_agents.common.locks import hold_logdir
from lamp_agents.common.video import save_gif
from lamp_agents.mwm.agent import MWMAgent, PolicyState
from lamp_agents.mwm.checkpoint import (
    checkpoint_config,
    load_into,
    read_checkpoint,
    save_checkpoint,
)
from lamp_agents.mwm.config import MWMConfig, config_to_dict
from lamp_agents.mwm.envs import make_env, make_eval_envs
from lamp_agents.mwm.replay import EpisodeRecorder, Replay, VLMRelabeler
from lamp_envs.seeds import EVAL_SEED_BASE, check_run_seed, training_episode_seed
from lamp_rewards import DEFAULT_PROMPT_STYLE, InstructionWrapper, RewardModel, load_reward_model

CHECKPOINT = "checkpoint.pt"


@dataclass
class RunResult:
    """What a finished (or resumed and finished) run reports."""

    logdir: Path
    env_steps: int
    episodes: int
    train_steps: int
    last_eval: dict[str, float] | None


class MetricsLog:
    """Append-only CSV of scalar rows (columns grow as new keys appear), plus TensorBoard."""

    def __init__(self, logdir: Path):
        self.path = logdir / "metrics.csv"
        self.columns: list[str] = []
        if self.path.exists():
            with self.path.open() as f:
                self.columns = next(csv.reader(f), [])
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(str(logdir / "tensorboard"))
        except ImportError:  # tensorboard is optional
            self.writer = None

    def write(self, step: int, kind: str, values: dict[str, float]) -> None:
        row = {"step": step, "kind": kind, **values}
        if not set(row) <= set(self.columns):
            self.columns += [k for k in row if k not in self.columns]
            self._rewrite_header()
        with self.path.open("a", newline="") as f:
            csv.DictWriter(f, self.columns).writerow(row)
        if self.writer is not None:
            for key, value in values.items():
                self.writer.add_scalar(f"{kind}/{key}", value, step)

    def _rewrite_header(self) -> None:
        rows = []
        if self.path.exists():
            with self.path.open() as f:
                rows = list(csv.DictReader(f))
        with self.path.open("w", newline="") as f:
            writer = csv.DictWriter(f, self.columns)
            writer.writeheader()
            writer.writerows(rows)


def evaluate(
    agent: MWMAgent,
    envs: Sequence[InstructionWrapper],
    episodes: int,
    seed: int,
    video: Path | None,
) -> dict[str, float]:
    """Greedy episodes (the actor's mode), ``len(envs)`` side by side in waves, episode ``i``
    on layout ``seed + i``: success rate, mean return (and of ``info["eval_reward"]`` where the
    env reports one); a GIF of the first."""
    returns, successes, eval_returns = [], [], []
    for start in range(0, episodes, len(envs)):
        wave = envs[: min(len(envs), episodes - start)]
        observations = [env.reset(seed=seed + start + i)[0] for i, env in enumerate(wave)]
        frames = [wave[0].render()] if start == 0 and video is not None else None
        total, eval_total = np.zeros(len(wave)), np.zeros(len(wave))
        success, done = np.zeros(len(wave), bool), np.zeros(len(wave), bool)
        state: PolicyState = None
        while not done.all():
            batch = {key: np.stack([obs[key] for obs in observations])
                     for key in observations[0] if key != "instruction"}  # fmt: skip
            actions, state = agent.act_batch(batch, state, np.full(len(wave), state is None),
                                             explore=False)  # fmt: skip
            for i in np.flatnonzero(~done):  # a finished env keeps its last observation
                observations[i], reward, terminated, truncated, info = wave[i].step(actions[i])
                total[i] += float(reward)
                eval_total[i] += float(info.get("eval_reward", 0.0))
                success[i] |= bool(info.get("is_success", False))
                done[i] = terminated or truncated
                if frames is not None and i == 0:
                    frames.append(wave[0].render())
        if frames is not None:
            save_gif(frames, video)
        returns += total.tolist()
        successes += success.tolist()
        eval_returns += eval_total.tolist()
    metrics = {"success_rate": float(np.mean(successes)), "return": float(np.mean(returns))}
    if any(eval_returns):  # LampPretrain-v0's evaluation reward (its env reward is 0)
        metrics["eval_return"] = float(np.mean(eval_returns))
    return metrics


def train(
    agent: MWMAgent,
    env: InstructionWrapper,
    replay: Replay,
    steps: int,
    logdir: Path,
    seed: int,
    eval_envs: Sequence[InstructionWrapper] = (),
    extra_state: dict[str, Any] | None = None,
    progress: bool = True,
) -> RunResult:
    """Act, store, update and checkpoint until the first episode end at or after ``steps``."""
    c = agent.config
    log = MetricsLog(logdir)
    rng = np.random.default_rng([seed, replay.num_episodes])
    recorder = EpisodeRecorder()
    window: dict[str, list[float]] = defaultdict(list)
    last_eval: dict[str, float] | None = None
    env_steps = replay.num_steps
    next_checkpoint = env_steps + c.checkpoint_every
    next_eval = (env_steps // c.eval_every + 1) * c.eval_every
    next_log = env_steps + c.log_every
    bar = tqdm(total=steps, initial=min(env_steps, steps), disable=not progress, unit="step",
               desc=f"{logdir.name}", dynamic_ncols=True)
    start, start_updates = time.time(), agent.train_steps

    def checkpoint() -> None:
        save_checkpoint(logdir / CHECKPOINT, agent, env_steps=env_steps,
                        replay=replay.state_dict(), **(extra_state or {}))

    while env_steps < steps:
        obs, info = env.reset(seed=training_episode_seed(seed, replay.num_episodes))
        recorder.reset(obs, info)
        state: PolicyState = None
        episode = None
        while episode is None:
            if env_steps < c.prefill:
                action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
            else:
                action, state = agent.act(obs, state, explore=True)
            obs, reward, terminated, truncated, info = env.step(action)
            episode = recorder.step(action, obs, reward, terminated, truncated, info)
            env_steps += 1
            bar.update(1)
            if env_steps >= c.prefill and env_steps % c.train_every == 0 and replay.num_episodes:
                for key, value in _update(agent, replay).items():
                    window[key].append(value)
        episode = replay.add(episode)
        log.write(env_steps, "episode", _episode_stats(episode))
        if env_steps >= next_log and window:
            means = {k: float(np.mean(v)) for k, v in window.items()}
            # updates of this call per wall second, acting and env steps included
            means["updates_per_s"] = (agent.train_steps - start_updates) / (time.time() - start)
            log.write(env_steps, "train", means)
            bar.set_postfix(wm=f"{means.get('wm_feature_loss', math.nan):.3f}",
                            ret=f"{means.get('imag_return', math.nan):.2f}")
            window.clear()
            next_log = env_steps + c.log_every
        if eval_envs and env_steps >= next_eval and env_steps >= c.prefill:
            video = logdir / "eval" / f"episode_{env_steps:08d}.gif"
            last_eval = evaluate(agent, eval_envs, c.eval_episodes, seed=EVAL_SEED_BASE,
                                 video=video)
            log.write(env_steps, "eval", last_eval)
            next_eval = env_steps + c.eval_every
        if env_steps >= next_checkpoint:
            checkpoint()
            next_checkpoint = env_steps + c.checkpoint_every
    checkpoint()
    bar.close()
    return RunResult(logdir, env_steps, replay.num_episodes, agent.train_steps, last_eval)


def _update(agent: MWMAgent, replay: Replay) -> dict[str, float]:
    """One MAE step (where the agent has one) and one world-model / exploration /
    actor-critic step."""
    c = agent.config
    metrics = {} if agent.mae is None else agent.train_mae(replay.sample(c.mae_batch, c.mae_length))
    return metrics | agent.train_step(replay.sample(c.batch, c.length))


def _episode_stats(episode: dict[str, Any]) -> dict[str, float]:
    stats = {"length": float(len(episode["reward"]) - 1), "return": float(episode["reward"].sum())}
    if "vlm_reward" in episode:
        stats["vlm_return"] = float(episode["vlm_reward"][1:].sum())
    if "success" in episode:
        stats["success"] = float(episode["success"].any())
    return stats


# --- the two commands ---------------------------------------------------------------------------


def _saved_run(logdir: Path) -> dict[str, Any] | None:
    """The checkpoint of a run already in ``logdir``, or None for a new run."""
    path = logdir / CHECKPOINT
    return read_checkpoint(path) if path.exists() else None


def _check_resume(
    logdir: Path, state: dict[str, Any] | None, settings: dict[str, Any], config: MWMConfig
) -> None:
    """Refuse to continue a saved run with other settings (they would be mixed into one replay
    and checkpoint), naming each that differs; settings an older checkpoint lacks pass."""
    if state is None:
        return
    saved = {**{k: state[k] for k in settings if k in state}, **state["config"]}
    ours = {**settings, **config_to_dict(config)}
    differ = [f"{k}: saved {saved[k]!r}, given {ours[k]!r}" for k in saved if saved[k] != ours[k]]
    if differ:
        raise ValueError(
            f"{logdir} holds a run with other settings ({'; '.join(differ)}): resume it with its "
            "own settings or pass another --logdir"
        )


def _update_points(config: MWMConfig, env_steps: int) -> int:
    """How many update rounds a run has made by ``env_steps``: one at every multiple of
    ``train_every`` from ``prefill`` on (see :func:`train`)."""
    if env_steps < config.prefill:
        return 0
    return env_steps // config.train_every - (config.prefill - 1) // config.train_every


def _restore(agent: MWMAgent, replay: Replay, state: dict[str, Any] | None) -> None:
    """Continue a saved run: every part, the optimizers and the replay's sampler; then make the
    updates owed to episodes that landed after the checkpoint (a kill between an episode's file
    and the next checkpoint), so a resumed run ends with as many updates as an uninterrupted
    one."""
    if state is None:
        return
    load_into(agent, state)
    replay.load_state_dict(state["replay"])
    owed = _update_points(agent.config, replay.num_steps)
    owed -= _update_points(agent.config, int(state["env_steps"]))
    for _ in range(max(owed, 0)):
        _update(agent, replay)


def _resume_and_train(
    agent: MWMAgent,
    env: InstructionWrapper,
    eval_envs: Sequence[InstructionWrapper],
    replay: Replay,
    resumed: dict[str, Any] | None,
    settings: dict[str, Any],
    steps: int,
    logdir: Path,
    seed: int,
    progress: bool,
) -> RunResult:
    """Continue ``resumed`` (if its settings are these) or start, train, close the envs."""
    _check_resume(logdir, resumed, settings, agent.config)
    _restore(agent, replay, resumed)
    try:
        return train(agent, env, replay, steps, logdir, seed, eval_envs, settings, progress)
    finally:
        env.close()
        for eval_env in eval_envs:
            eval_env.close()


def pretrain(
    config: MWMConfig,
    logdir: str | Path,
    env_id: str = lamp_envs.PRETRAIN_ENV_ID,
    steps: int = 100_000,
    seed: int = 0,
    reward_model: RewardModel | None = None,
    prompt_style: int = DEFAULT_PROMPT_STYLE,
    device: str = "cpu",
    max_episode_steps: int | None = None,
    progress: bool = True,
) -> RunResult:
    """Language-conditioned pretraining with VLM-relabelled episodes (see the module docs)."""
    seed = check_run_seed(seed)
    with hold_logdir(logdir) as logdir:  # one process per logdir
        torch.manual_seed(seed)
        model = load_reward_model() if reward_model is None else reward_model
        env = make_env(env_id, model, config.image_size, prompt_style,
                       max_episode_steps=max_episode_steps)
        eval_envs = make_eval_envs(env_id, model, config, max_episode_steps,
                                   prompt_style=prompt_style)
        agent = MWMAgent(config, env.observation_space, env.action_space, "vlm_reward", device)
        replay = Replay(logdir / "replay", config.replay_capacity, seed=seed,
                        relabel=VLMRelabeler(model))
        extra = {"kind": "pretrain", "env_id": env_id, "prompt_style": prompt_style,
                 "seed": seed}
        return _resume_and_train(agent, env, eval_envs, replay, _saved_run(logdir), extra, steps,
                                 logdir, seed, progress)


def train_from_scratch(
    config: MWMConfig,
    env_id: str,
    logdir: str | Path,
    steps: int = 100_000,
    seed: int = 0,
    reward_model: RewardModel | None = None,
    device: str = "cpu",
    max_episode_steps: int | None = None,
    progress: bool = True,
) -> RunResult:
    """Every part trained on ``env_id``'s task reward, the critic included (the paper's scratch
    baseline), conditioned on the task's first instruction; a logdir with a run resumes it."""
    if env_id not in lamp_envs.TASK_ENV_IDS:
        tasks = ", ".join(lamp_envs.TASK_ENV_IDS)
        raise ValueError(f"{env_id!r} is not a downstream task: {tasks}")
    seed = check_run_seed(seed)
    with hold_logdir(logdir) as logdir:  # one process per logdir
        torch.manual_seed(seed)
        model = load_reward_model() if reward_model is None else reward_model
        instruction = lamp_envs.instructions(env_id)[0]
        env = make_env(env_id, model, config.image_size, instruction=instruction,
                       max_episode_steps=max_episode_steps)
        eval_envs = make_eval_envs(env_id, model, config, max_episode_steps,
                                   instruction=instruction)
        agent = MWMAgent(config, env.observation_space, env.action_space, "reward", device)
        agent.start_task_training()
        replay = Replay(logdir / "replay", config.replay_capacity, seed=seed)
        extra = {"kind": "scratch", "env_id": env_id, "instruction": instruction, "seed": seed}
        return _resume_and_train(agent, env, eval_envs, replay, _saved_run(logdir), extra, steps,
                                 logdir, seed, progress)


def choose_instruction(
    agent: MWMAgent, env_id: str, model: RewardModel, candidates: int, seed: int,
    max_episode_steps: int | None = None,
) -> tuple[str, dict[str, float]]:
    """The paper's appendix: among ``candidates`` instructions of the task, the one whose
    zero-shot (greedy, before finetuning) episode return is highest; returns it and the returns."""
    instructions = lamp_envs.instructions(env_id)[:candidates]
    returns = {}
    for instruction in instructions:
        env = make_env(env_id, model, agent.config.image_size, instruction=instruction,
                       max_episode_steps=max_episode_steps)
        returns[instruction] = evaluate(agent, [env], 1, seed, video=None)["return"]
        env.close()
    return max(returns, key=returns.get), returns


def finetune(
    checkpoint: str | Path,
    env_id: str,
    logdir: str | Path,
    steps: int = 100_000,
    seed: int = 0,
    instruction: str | None = None,
    tune_instruction: int = 0,
    reward_model: RewardModel | None = None,
    device: str = "cpu",
    max_episode_steps: int | None = None,
    progress: bool = True,
    preset: str | None = None,
    **overrides: Any,
) -> RunResult:
    """Finetune a pretrained agent on ``env_id``'s task reward, conditioned on one instruction.

    Everything is finetuned but the critic, which is linear-probed; exploration is off. The
    config is the checkpoint's (``preset``, if given, must be its name; ``overrides`` change
    fields such as the schedule). A logdir that already holds a finetuning checkpoint resumes
    from it instead."""
    seed = check_run_seed(seed)
    with hold_logdir(logdir) as logdir:  # one process per logdir
        torch.manual_seed(seed)
        state = read_checkpoint(checkpoint)
        config = checkpoint_config(state)
        if preset is not None and preset != config.name:
            raise ValueError(
                f"{checkpoint} was pretrained with preset {config.name!r}, not {preset!r}: the "
                "networks' sizes come from the checkpoint"
            )
        if overrides:
            config = replace(config, **overrides)
        model = load_reward_model() if reward_model is None else reward_model
        resumed = _saved_run(logdir)
        probe_env = make_env(env_id, model, config.image_size,  # only its spaces are used
                             instruction=lamp_envs.instructions(env_id)[0])
        agent = MWMAgent(config, probe_env.observation_space, probe_env.action_space, "reward",
                         device)
        probe_env.close()
        load_into(agent, state, parts=agent.model_parts(), optimizers=False)
        agent.start_finetuning()
        if resumed is not None:
            instruction = resumed["instruction"]
        elif instruction is None:
            if tune_instruction > 1:
                instruction, _ = choose_instruction(
                    agent, env_id, model, tune_instruction, seed, max_episode_steps
                )
            else:
                instruction = lamp_envs.instructions(env_id)[0]
        env = make_env(env_id, model, config.image_size, instruction=instruction,
                       max_episode_steps=max_episode_steps)
        eval_envs = make_eval_envs(env_id, model, config, max_episode_steps,
                                   instruction=instruction)
        replay = Replay(logdir / "replay", config.replay_capacity, seed=seed)
        extra = {"kind": "finetune", "env_id": env_id, "instruction": instruction,
                 "pretrained": str(checkpoint), "seed": seed}
        return _resume_and_train(agent, env, eval_envs, replay, resumed, extra, steps, logdir,
                                 seed, progress)


__all__ = ["CHECKPOINT", "RunResult", "choose_instruction", "evaluate", "finetune", "pretrain",
           "train", "train_from_scratch"]
