"""The agents by name: the one registry of the command line (``lamp train|pretrain|finetune
--agent NAME``) and of the experiment (``lamp experiment --agent NAME``).

Every agent's module offers the same API, so nothing outside it knows which agent runs::

    AGENT, DEFAULT_PRESET, PRESETS, get_config(preset=DEFAULT_PRESET, **fields)
    train_from_scratch(env_id, logdir, steps, config=None, *, seed=0, reward_model="builtin",
                       reward_checkpoint=None, eval_every=EVAL_EVERY, device="cpu",
                       progress=True, report=None) -> RunResult
    pretrain(env_id, logdir, steps, config=None, *, prompt_style=..., <the same keywords>)
    finetune(env_id, logdir, steps, pretrained, *, instruction=None, tune_instruction=0,
             <the same keywords but the reward model's: the pretraining's>, **fields)
    with_novelty(config, alpha, novelty) -> config   (an experiment arm's pretraining reward)

Each run keeps the run contract of :mod:`lamp_agents.common.runs`.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any

from lamp_agents.common.settings import parse_assignments
from lamp_envs.checks import check_choice


@dataclass(frozen=True)
class Agent:
    name: str
    module: str  # the module of its API (above)
    summary: str
    refused_arms: dict[str, str] = field(default_factory=dict)  # experiment arm -> why not
    tunes_instruction: bool = True  # finetune(tune_instruction=N) is built

    def api(self) -> ModuleType:
        return importlib.import_module(self.module)

    def config_class(self) -> type:
        api = self.api()
        return type(api.PRESETS[api.DEFAULT_PRESET])

    def overrides(self, assignments: Sequence[str]) -> dict[str, Any]:
        """``--set FIELD=VALUE`` items checked against this agent's config dataclass."""
        return parse_assignments(self.config_class(), assignments)


AGENTS: dict[str, Agent] = {
    agent.name: agent
    for agent in (
        Agent("feature-sac", "lamp_agents.feature_sac.train",
              "SAC on frozen visual features, the laptop agent"),
        Agent("mwm", "lamp_agents.mwm.runs", "the paper's Masked World Models"),
        Agent("ppo", "lamp_agents.sb3.ppo", "SB3 PPO on pixels, RND its only novelty",
              {"p2e": "--agent ppo has no Plan2Explore: use the rnd arm for novelty only"},
              tunes_instruction=False),
    )
}  # fmt: skip
DEFAULT_AGENT = "feature-sac"


def get_agent(name: str) -> Agent:
    check_choice("agent", name, AGENTS)
    return AGENTS[name]


__all__ = ["AGENTS", "DEFAULT_AGENT", "Agent", "get_agent"]
