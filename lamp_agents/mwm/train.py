"""The training loop of the MWM agent and its greedy evaluation, resumable from its logdir
(the runs that use it: :mod:`lamp_agents.mwm.runs`).

Beside the run contract's files (:mod:`lamp_agents.common.runs`), a logdir holds::

    checkpoint.pt    every part, the optimizers, the replay's sampler state (every
                     ``checkpoint_every`` env steps and at every evaluation, at an episode's
                     end, and at the end)
    replay/          every finished episode as one .npz (frames stored once, both rewards)
    metrics.csv      the training log: one row per finished episode (``kind=episode``) and per
                     logged update window (``kind=train``)
    eval/            a GIF of each evaluation's first greedy episode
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
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from lamp_agents.common.files import append_rows, read_rows, write_rows
from lamp_agents.common.runs import CurveLog, evaluation_at
from lamp_agents.common.video import save_gif
from lamp_agents.mwm.agent import MWMAgent, PolicyState
from lamp_agents.mwm.checkpoint import save_checkpoint
from lamp_agents.mwm.replay import EpisodeRecorder, Replay
from lamp_envs.seeds import EVAL_SEED_BASE, training_episode_seed
from lamp_rewards import InstructionWrapper

CHECKPOINT = "checkpoint.pt"


class MetricsLog:
    """The training log ``metrics.csv``: append-only scalar rows (columns grow as new keys
    appear), plus TensorBoard."""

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
        append_rows(self.path, self.columns, [row])
        if self.writer is not None:
            for key, value in values.items():
                self.writer.add_scalar(f"{kind}/{key}", value, step)

    def _rewrite_header(self) -> None:
        write_rows(self.path, self.columns, read_rows(self.path))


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
    eval_envs: Sequence[InstructionWrapper],
    eval_every: int,
    extra_state: dict[str, Any] | None = None,
    progress: bool = True,
    report: Callable[[int], object] | None = None,
) -> tuple[int, dict[str, float]]:
    """Act, store, update and checkpoint until the first episode end at or after ``steps``;
    evaluate (a ``curve.csv`` row, then a checkpoint) at the first episode end at or after
    every multiple of ``eval_every``, and at the end. Returns the env steps and the last
    evaluation."""
    c = agent.config
    log = MetricsLog(logdir)
    rng = np.random.default_rng([seed, replay.num_episodes])
    recorder = EpisodeRecorder()
    window: dict[str, list[float]] = defaultdict(list)
    env_steps = replay.num_steps
    curve = CurveLog(logdir, resume_step=env_steps)
    last_eval = evaluation_at(logdir, curve.last_step)
    next_checkpoint = env_steps + c.checkpoint_every
    next_eval = (max(curve.last_step, 0) // eval_every + 1) * eval_every
    next_log = env_steps + c.log_every
    bar = tqdm(total=steps, initial=min(env_steps, steps), disable=not progress, unit="step",
               desc=f"{logdir.name}", dynamic_ncols=True)
    start, start_updates = time.time(), agent.train_steps

    def checkpoint() -> None:
        save_checkpoint(logdir / CHECKPOINT, agent, env_steps=env_steps,
                        replay=replay.state_dict(), **(extra_state or {}))

    def evaluation() -> dict[str, float]:
        video = logdir / "eval" / f"episode_{env_steps:08d}.gif"
        scores = evaluate(agent, eval_envs, c.eval_episodes, seed=EVAL_SEED_BASE, video=video)
        curve.write(env_steps, scores)
        checkpoint()
        return scores

    while True:
        if env_steps >= next_eval:  # (at a resume: an evaluation the killed attempt owed)
            last_eval = evaluation()
            next_eval = (env_steps // eval_every + 1) * eval_every
        if env_steps >= next_checkpoint:
            checkpoint()
            next_checkpoint = env_steps + c.checkpoint_every
        if env_steps >= steps:
            break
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
            if report is not None:
                report(1)
            if env_steps >= c.prefill and env_steps % c.train_every == 0 and replay.num_episodes:
                for key, value in update(agent, replay).items():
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
    checkpoint()
    if curve.last_step != env_steps:  # the end's evaluation, unless the last episode made it
        last_eval = evaluation()
    bar.close()
    assert last_eval is not None
    return env_steps, last_eval


def update(agent: MWMAgent, replay: Replay) -> dict[str, float]:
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




__all__ = ["CHECKPOINT", "MetricsLog", "evaluate", "train", "update"]
