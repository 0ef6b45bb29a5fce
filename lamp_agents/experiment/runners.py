"""The agents an experiment can run, behind one small interface: pretrain a
:class:`~lamp_agents.experiment.grid.Pretraining` into a folder, train a
:class:`~lamp_agents.experiment.grid.Run` into a folder (from scratch, or finetuning a
pretraining's folder). Each folder is the agent's own logdir; the experiment only reads the
``curve.csv`` of evaluations it leaves (``step, success_rate, return, eval_return, ...``).

A new agent is one class here and one entry in :data:`RUNNERS`; the experiment never sees its
insides.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any, Protocol

from lamp_agents.experiment.grid import ARMS, ExperimentConfig, Pretraining, Run

Report = Callable[[int], object]


class AgentRunner(Protocol):
    """What the experiment asks of an agent."""

    def pretrain(self, job: Pretraining, folder: Path, report: Report) -> None: ...

    def train(self, run: Run, pretrained: Path | None, folder: Path, report: Report) -> None: ...

    def check_arms(self, arms: Sequence[str]) -> None:
        """A ValueError for an arm this agent cannot run, before anything starts."""


class _Runner:
    """What the runners share: the experiment's budget, the agent's config (its preset, the
    budget's episode length and evaluation size, the user's ``--set``), the reward models and
    the torch device every network of a run lives on."""

    def __init__(
        self,
        config: ExperimentConfig,
        overrides: dict[str, Any],
        reward_checkpoints: dict[str, str],
        tune_instruction: int = 0,
        device: str = "cpu",
    ) -> None:
        self.config, self.tune_instruction, self.device = config, tune_instruction, device
        self.reward_checkpoints = reward_checkpoints
        budget = {"max_episode_steps": config.max_episode_steps}
        budget |= {"eval_every": config.eval_every, "eval_episodes": config.eval_episodes}
        known = {f.name for f in fields(self.config_class())}
        self.agent = self._agent_config(
            config.agent_preset, {**{k: v for k, v in budget.items() if k in known}, **overrides}
        )

    @staticmethod
    def config_class() -> type:
        raise NotImplementedError

    def _agent_config(self, preset: str, values: dict[str, Any]) -> Any:
        raise NotImplementedError

    def check_arms(self, arms: Sequence[str]) -> None:
        """Every arm runs on every agent unless the agent says otherwise."""

    def _model(self, name: str = "builtin") -> Any:
        from lamp_rewards import load_reward_model

        return load_reward_model(name, self.reward_checkpoints.get(name), device=self.device)


class FeatureSACRunner(_Runner):
    """feature-SAC (:mod:`lamp_agents.feature_sac`), the default agent."""

    @staticmethod
    def config_class() -> type:
        from lamp_agents.feature_sac.config import FeatureSACConfig

        return FeatureSACConfig

    def _agent_config(self, preset: str, values: dict[str, Any]) -> Any:
        from lamp_agents.feature_sac.config import get_config

        return get_config(preset, **values)

    def _callbacks(self, report: Report) -> list[Any]:
        from lamp_agents.sb3.evaluation import StepReporter

        return [StepReporter(report)]

    def pretrain(self, job: Pretraining, folder: Path, report: Report) -> None:
        from dataclasses import replace

        from lamp_agents.feature_sac.train import pretrain

        arm = ARMS[job.arm]
        pretrain(
            replace(self.agent, alpha=arm.alpha, novelty=arm.novelty),
            self.config.pretrain_steps,
            folder,
            seed=job.seed,
            prompt_style=job.prompt_style,
            reward_model=job.reward_model,
            reward_checkpoint=self.reward_checkpoints.get(job.reward_model),
            eval_every=self.config.eval_every,
            device=self.device,
            progress=False,
            callbacks=self._callbacks(report),
        )

    def train(self, run: Run, pretrained: Path | None, folder: Path, report: Report) -> None:
        from lamp_agents.feature_sac.train import finetune, train_from_scratch

        common = {
            "seed": run.seed,
            "eval_every": self.config.eval_every,
            "device": self.device,
            "progress": False,
            "callbacks": self._callbacks(report),
        }
        if pretrained is None:
            train_from_scratch(run.task, self.agent, self.config.finetune_steps, folder, **common)
        else:
            finetune(
                pretrained, run.task, self.config.finetune_steps, folder,
                tune_instruction=self.tune_instruction, **common,
            )  # fmt: skip


class PPORunner(_Runner):
    """SB3 PPO on pixels (:mod:`lamp_agents.sb3.ppo`): RND is its only novelty, so it is the
    novelty of every arm that has one (``lamp`` is 0.9 x RND + 0.1 x VLM here) and the
    ``p2e`` arm is refused."""

    def check_arms(self, arms: Sequence[str]) -> None:
        if "p2e" in arms:
            raise ValueError("--agent ppo has no Plan2Explore: use the rnd arm for novelty only")

    @staticmethod
    def config_class() -> type:
        from lamp_agents.sb3.ppo import PPOConfig

        return PPOConfig

    def _agent_config(self, preset: str, values: dict[str, Any]) -> Any:
        from lamp_agents.sb3.ppo import get_config

        if self.tune_instruction:
            raise ValueError("--tune-instruction is not built for --agent ppo")
        return get_config(preset, **values)

    def pretrain(self, job: Pretraining, folder: Path, report: Report) -> None:
        from lamp_agents.sb3.evaluation import StepReporter
        from lamp_agents.sb3.ppo import pretrain

        pretrain(
            self.agent, ARMS[job.arm].alpha, "rnd", self.config.pretrain_steps, folder,
            self._model(job.reward_model), seed=job.seed, prompt_style=job.prompt_style,
            eval_every=self.config.eval_every, device=self.device,
            callbacks=[StepReporter(report)],
        )  # fmt: skip

    def train(self, run: Run, pretrained: Path | None, folder: Path, report: Report) -> None:
        from lamp_agents.sb3.evaluation import StepReporter
        from lamp_agents.sb3.ppo import train

        model = self._model(run.pretraining.reward_model if run.pretraining else "builtin")
        train(
            run.task, self.agent, self.config.finetune_steps, folder, model, pretrained,
            seed=run.seed, eval_every=self.config.eval_every, device=self.device,
            callbacks=[StepReporter(report)],
        )  # fmt: skip


class MWMRunner(_Runner):
    """The paper's agent (:mod:`lamp_agents.mwm`). Its own ``metrics.csv`` evaluations become
    the folder's ``curve.csv``; its steps are reported when a run ends (it has no callbacks).
    The experiment's ``default`` agent preset is MWM's ``small``."""

    @staticmethod
    def config_class() -> type:
        from lamp_agents.mwm.config import MWMConfig

        return MWMConfig

    def _agent_config(self, preset: str, values: dict[str, Any]) -> Any:
        from lamp_agents.mwm.config import get_config

        # A finetuning takes its sizes from the checkpoint, but the budget's evaluations.
        self.schedule = {k: values[k] for k in ("eval_every", "eval_episodes")}
        return get_config("small" if preset == "default" else preset, **values)

    @staticmethod
    def _write_curve(folder: Path) -> None:
        from lamp_agents.experiment.storage import append_rows, read_rows
        from lamp_agents.sb3.evaluation import CURVE_COLUMNS, CURVE_FILE

        evaluations = [r for r in read_rows(folder / "metrics.csv") if r["kind"] == "eval"]
        append_rows(folder / CURVE_FILE, CURVE_COLUMNS, evaluations)

    def pretrain(self, job: Pretraining, folder: Path, report: Report) -> None:
        from dataclasses import replace

        from lamp_agents.mwm.train import pretrain

        arm = ARMS[job.arm]
        exploration = arm.novelty if arm.alpha > 0 else "none"
        result = pretrain(
            replace(self.agent, exploration=exploration, alpha=arm.alpha), folder,
            steps=self.config.pretrain_steps, seed=job.seed,
            reward_model=self._model(job.reward_model), prompt_style=job.prompt_style,
            max_episode_steps=self.config.max_episode_steps, device=self.device, progress=False,
        )  # fmt: skip
        report(result.env_steps)
        self._write_curve(folder)

    def train(self, run: Run, pretrained: Path | None, folder: Path, report: Report) -> None:
        from lamp_agents.mwm.train import finetune, train_from_scratch

        common = {
            "steps": self.config.finetune_steps,
            "seed": run.seed,
            "max_episode_steps": self.config.max_episode_steps,
            "device": self.device,
            "progress": False,
        }
        if pretrained is None:
            result = train_from_scratch(self.agent, run.task, folder, **common)
        else:
            assert run.pretraining is not None
            result = finetune(
                pretrained / "checkpoint.pt", run.task, folder,
                tune_instruction=self.tune_instruction,
                reward_model=self._model(run.pretraining.reward_model), **common, **self.schedule,
            )  # fmt: skip
        report(result.env_steps)
        self._write_curve(folder)


RUNNERS: dict[str, type] = {"feature-sac": FeatureSACRunner, "ppo": PPORunner, "mwm": MWMRunner}


def _check_agent(name: str) -> None:
    if name not in RUNNERS:
        raise ValueError(f"unknown agent {name!r}; valid: {', '.join(RUNNERS)}")


def agent_overrides(name: str, assignments: Sequence[str]) -> dict[str, Any]:
    """``--set FIELD=VALUE`` items checked against the agent's config dataclass."""
    from lamp_agents.common.settings import parse_assignments

    _check_agent(name)
    return parse_assignments(RUNNERS[name].config_class(), assignments)


def make_runner(name: str, config: ExperimentConfig, **kwargs: Any) -> AgentRunner:
    _check_agent(name)
    return RUNNERS[name](config, **kwargs)


__all__ = ["RUNNERS", "AgentRunner", "FeatureSACRunner", "agent_overrides", "make_runner"]
