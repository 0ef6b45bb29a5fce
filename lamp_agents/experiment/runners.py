"""The agents an experiment runs, through the one API every agent offers
(:mod:`lamp_agents.common.registry`): pretrain a
:class:`~lamp_agents.experiment.grid.Pretraining` into a folder, train a
:class:`~lamp_agents.experiment.grid.Run` into a folder (from scratch, or finetuning a
pretraining's folder). Each folder is a run logdir of the run contract
(:mod:`lamp_agents.common.runs`); the experiment reads only its ``curve.csv``.

A new agent is one entry in :data:`~lamp_agents.common.registry.AGENTS`; the experiment never
sees its insides.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any

import lamp_envs
from lamp_agents.common.registry import get_agent
from lamp_agents.experiment.grid import ARMS, ExperimentConfig, Pretraining, Run

Report = Callable[[int], object]


class AgentRunner:
    """One agent in an experiment: the experiment's budget, the agent's config (its preset,
    the budget's episode length and evaluation size, the user's ``--set``), the reward models'
    weights and the torch device every network of a run lives on."""

    def __init__(
        self,
        name: str,
        config: ExperimentConfig,
        overrides: dict[str, Any],
        reward_checkpoints: dict[str, str],
        tune_instruction: int = 0,
        device: str = "cpu",
    ) -> None:
        self.entry = get_agent(name)
        self.api = self.entry.api()
        self.config, self.tune_instruction, self.device = config, tune_instruction, device
        self.reward_checkpoints = reward_checkpoints
        budget = {"max_episode_steps": config.max_episode_steps,
                  "eval_episodes": config.eval_episodes}  # fmt: skip
        known = {f.name for f in fields(self.entry.config_class())}
        # finetunings take their sizes from the pretraining, but these fields from here
        self.fields = {**{k: v for k, v in budget.items() if k in known}, **overrides}
        preset = config.agent_preset  # "default": each agent's own default preset
        preset = self.api.DEFAULT_PRESET if preset == "default" else preset
        self.agent = self.api.get_config(preset, **self.fields)

    def check_arms(self, arms: Sequence[str]) -> None:
        """A ValueError for an arm this agent cannot run, before anything starts."""
        for arm in arms:
            if arm in self.entry.refused_arms:
                raise ValueError(self.entry.refused_arms[arm])
        if self.tune_instruction and not self.entry.tunes_instruction:
            raise ValueError(f"--tune-instruction is not built for --agent {self.entry.name}")

    def _common(self, seed: int, report: Report) -> dict[str, Any]:
        return {"seed": seed, "eval_every": self.config.eval_every, "device": self.device,
                "progress": False, "report": report}  # fmt: skip

    def pretrain(self, job: Pretraining, folder: Path, report: Report) -> None:
        self.api.pretrain(
            lamp_envs.PRETRAIN_ENV_ID, folder, self.config.pretrain_steps,
            self.api.with_novelty(self.agent, job.mix, ARMS[job.arm].novelty),
            prompt_style=job.prompt_style, reward_model=job.reward_model,
            reward_checkpoint=self.reward_checkpoints.get(job.reward_model),
            **self._common(job.seed, report),
        )  # fmt: skip

    def train(self, run: Run, pretrained: Path | None, folder: Path, report: Report) -> None:
        steps, common = self.config.finetune_steps, self._common(run.seed, report)
        if pretrained is None:
            self.api.train_from_scratch(run.task, folder, steps, self.agent, **common)
        else:
            self.api.finetune(
                run.task, folder, steps, pretrained, tune_instruction=self.tune_instruction,
                **common, **self.fields,
            )  # fmt: skip


__all__ = ["AgentRunner"]
