"""Greedy evaluation of SB3 agents on layouts no training episode used, the callback that
reports env steps, and a progress bar; shared by every SB3 agent (their runs:
:mod:`lamp_agents.sb3.runs`).

Evaluation layouts are reset seeds ``EVAL_SEED_BASE + i`` (:mod:`lamp_envs.seeds`), outside
every training env's (training envs are seeded ``seed + rank`` once, then draw layouts from
their own generator).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv
from tqdm import tqdm

from lamp_envs.seeds import EVAL_SEED_BASE


def evaluate(
    agent: BaseAlgorithm, venv: VecEnv, episodes: int, seed_base: int = EVAL_SEED_BASE
) -> dict[str, float]:
    """Greedy success rate, mean return and, where the env reports one, the mean
    ``info["eval_reward"]`` sum (``eval_return``: the pretraining env's reach-and-grasp score;
    tasks have none) over ``episodes`` layouts ``seed_base + i``.

    The layouts run in waves of ``venv.num_envs`` side by side, so the encoders and the policy
    see one batch per step instead of one frame: episode ``i`` is layout ``seed_base + i``
    whatever the number of envs, and a sub-env whose episode ended waits (its auto-reset
    episode is not counted) until the wave's last episode ends.
    """
    if episodes <= 0:
        raise ValueError(f"episodes must be positive, got {episodes}")
    successes, returns, eval_returns = [], [], []
    scored = False  # whether the env reports an eval_reward
    for first in range(0, episodes, venv.num_envs):
        wave = min(venv.num_envs, episodes - first)
        venv.seed(seed_base + first)
        obs = venv.reset()
        totals, eval_totals = np.zeros(venv.num_envs), np.zeros(venv.num_envs)
        running = np.arange(venv.num_envs) < wave
        while running.any():
            action, _ = agent.predict(obs, deterministic=True)
            obs, rewards, dones, infos = venv.step(action)
            totals += np.where(running, rewards, 0.0)
            scored = scored or any("eval_reward" in i for i in infos)
            eval_totals += running * np.array([i.get("eval_reward", 0.0) for i in infos], float)
            for i in np.flatnonzero(running & dones):
                successes.append(float(infos[i].get("is_success", False)))
                returns.append(totals[i])
                eval_returns.append(eval_totals[i])
                running[i] = False
    scores = {"success_rate": float(np.mean(successes)), "return": float(np.mean(returns))}
    if scored:
        scores["eval_return"] = float(np.mean(eval_returns))
    return scores


class StepReporter(BaseCallback):
    """Passes the env steps of every ``step()`` on to ``report`` (a progress bar's ``update``,
    an experiment's shared counter); ``action_repeat`` env steps make one agent step."""

    def __init__(self, report: Callable[[int], object], action_repeat: int = 1) -> None:
        super().__init__()
        self.report, self.action_repeat = report, action_repeat

    def _on_step(self) -> bool:
        self.report(self.training_env.num_envs * self.action_repeat)
        return True


def progress_bar(
    steps: int, action_repeat: int = 1, done: int = 0
) -> tuple[StepReporter, Callable[[], None]]:
    """A tqdm bar over ``steps`` env steps, ``done`` of them made before (a resumed run's,
    left out of its rate): its callback and the function that closes it."""
    bar = tqdm(total=steps, initial=done, unit="step", dynamic_ncols=True)
    return StepReporter(bar.update, action_repeat), bar.close


__all__ = [
    "EVAL_SEED_BASE",
    "StepReporter",
    "evaluate",
    "progress_bar",
]
