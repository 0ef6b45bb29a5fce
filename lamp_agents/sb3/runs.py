"""An SB3 agent's run (feature-SAC's and PPO's), kept to the run contract
(:mod:`lamp_agents.common.runs`): a greedy evaluation every ``eval_every`` env steps and at the
end, each a ``curve.csv`` row followed by the checkpoint ``model.zip``; a killed run resumes
from its last checkpoint.

A resumed agent gets its weights, optimizer states and step count back (read without running
code from the file, :mod:`lamp_agents.sb3.safe_load`). An off-policy agent also saves its
replay buffer at every evaluation, ``replay.npz`` beside ``model.zip``
(:mod:`lamp_agents.sb3.replay_file`), and gets it back, so its updates go on at once; where the
replay is missing or of another step than the model (a kill between the two writes), its buffer
starts empty and is refilled for ``learning_starts`` steps of random actions first. A training
env whose wrappers learn (pretraining's novelty models) saves them too, ``env_state.pt``
(:mod:`lamp_agents.sb3.env_state`).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv
from tqdm import tqdm

from lamp_agents.common.files import replacing
from lamp_agents.common.runs import CurveLog, OpenRun, RunResult, evaluation_at
from lamp_agents.sb3.env_state import ENV_STATE_FILE, load_env_state, save_env_state
from lamp_agents.sb3.evaluation import StepReporter, evaluate, progress_bar
from lamp_agents.sb3.replay_file import REPLAY_FILE, can_save, load_replay, save_replay, saved_step
from lamp_agents.sb3.safe_load import load_into, read_model

MODEL_FILE = "model.zip"


class _Evaluations(BaseCallback):
    """Every ``every`` env steps: a greedy evaluation, its ``curve.csv`` row, the checkpoint."""

    def __init__(self, save: Callable[[], None], every: int, action_repeat: int) -> None:
        super().__init__()
        self.save, self.every, self.action_repeat = save, every, action_repeat

    def _on_step(self) -> bool:
        per_step = self.training_env.num_envs * self.action_repeat
        if self.num_timesteps * self.action_repeat % self.every < per_step:
            self.save()
        return True


class _Budget(BaseCallback):
    """Ends an on-policy agent's learning at its budget, ``steps`` agent steps, mid-rollout:
    SB3 would finish the rollout and overshoot by up to ``n_steps`` per env. (An off-policy
    agent's learning ends at the budget by itself.)"""

    def __init__(self, steps: int) -> None:
        super().__init__()
        self.steps = steps

    def _on_step(self) -> bool:
        return self.num_timesteps < self.steps


def _keeps_replay(agent: BaseAlgorithm) -> bool:
    return isinstance(agent, OffPolicyAlgorithm) and can_save(agent.replay_buffer)


def _resume(agent: BaseAlgorithm, logdir: Path) -> None:
    """The checkpoint's weights, optimizer states and step count into ``agent``, and an
    off-policy agent's replay of the same step (else an empty buffer, refilled before the
    updates go on)."""
    saved = read_model(logdir / MODEL_FILE)
    load_into(agent, saved)
    agent.num_timesteps = int(saved.plain("num_timesteps"))
    load_env_state(agent.get_env(), logdir / ENV_STATE_FILE, agent.num_timesteps)
    if not isinstance(agent, OffPolicyAlgorithm):
        return
    if agent.num_timesteps > agent.learning_starts:  # the first update round, and with it a
        agent.critic_warmup = 0  # finetuning's critic-only warm-up, ran before the checkpoint
    replay = logdir / REPLAY_FILE
    if _keeps_replay(agent) and saved_step(replay) == agent.num_timesteps:
        load_replay(agent.replay_buffer, replay)
    else:
        agent.learning_starts += agent.num_timesteps


def learn(
    agent: BaseAlgorithm,
    run: OpenRun,
    eval_venv: VecEnv,
    episodes: int,
    steps: int,
    eval_every: int,
    action_repeat: int = 1,
    progress: bool = True,
    report: Callable[[int], object] | None = None,
) -> RunResult:
    """Train ``agent`` to ``steps`` env steps in ``run``'s logdir (``action_repeat`` env steps
    per agent step), resuming from its checkpoint where an earlier attempt left one."""
    path = run.logdir / MODEL_FILE
    if run.resumed and path.is_file():
        _resume(agent, run.logdir)
    done = agent.num_timesteps * action_repeat
    curve = CurveLog(run.logdir, resume_step=done)
    last: dict[str, float] | None = None

    def save() -> None:
        nonlocal last
        env_steps = agent.num_timesteps * action_repeat
        if env_steps == curve.last_step:
            return
        last = evaluate(agent, eval_venv, episodes)
        row = curve.write(env_steps, last)
        if progress:
            score = f"  eval_return {row['eval_return']:8.2f}" if "eval_return" in last else ""
            tqdm.write(f"step {env_steps:>7}  success {row['success_rate']:.2f}  "
                       f"return {row['return']:8.2f}{score}  {row['seconds']:6.0f} s")  # fmt: skip
        with replacing(path) as tmp:
            agent.save(tmp)
        save_env_state(agent.get_env(), run.logdir / ENV_STATE_FILE, agent.num_timesteps)
        if _keeps_replay(agent):
            save_replay(agent.replay_buffer, run.logdir / REPLAY_FILE, agent.num_timesteps)

    budget = -(-steps // action_repeat)  # agent steps
    callbacks: list[BaseCallback] = [_Evaluations(save, eval_every, action_repeat)]
    if not isinstance(agent, OffPolicyAlgorithm):
        callbacks.append(_Budget(budget))
    if report is not None:
        callbacks.append(StepReporter(report, action_repeat))
    close = None
    if progress:
        bar, close = progress_bar(steps, action_repeat, done)
        callbacks.append(bar)
    remaining = budget - agent.num_timesteps
    try:
        if remaining > 0:
            agent.learn(remaining, callback=CallbackList(callbacks),
                        reset_num_timesteps=not agent.num_timesteps)  # fmt: skip
        save()  # the last evaluation, unless the last step made it
    finally:
        eval_venv.close()  # its pybullet clients: a worker runs many units
        if close is not None:
            close()
    final = agent.num_timesteps * action_repeat
    if last is None:  # the attempt resumed at its last evaluation: that row is the result
        last = evaluation_at(run.logdir, final)
    return run.finish(final, last, agent)


__all__ = ["MODEL_FILE", "REPLAY_FILE", "learn"]
