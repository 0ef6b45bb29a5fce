"""What an experiment runs: the paper's arms, the step budgets (experiment presets), the grid.

Arms (the paper's Figure 5 and its baselines):

    scratch  no pretraining: every part trained on the task
    p2e      pretrained on novelty only, Plan2Explore-like disagreement     (alpha = 1)
    rnd      pretrained on novelty only, RND                                 (alpha = 1)
    lamp     pretrained on 0.9 * r_novelty(P2E) + 0.1 * r_LAMP                (alpha = 0.9)
    vlm      pretrained on the VLM's language reward only                    (alpha = 0)

A pretrained arm is finetuned on the task's instruction with its agent's finetuning protocol
(``finetune_critic``: feature-SAC re-initialises its critics, the choice of
docs/results/finetune_protocols.md; MWM keeps the paper's linear probe). Ablation grids repeat
the pretrained arms for other prompt styles (Figure 6) or reward models (Figure 7), and the
``lamp`` arm for other weights alpha (the paper's alpha ablation; ``p2e`` and ``vlm`` are its
ends, alpha 1 and 0); their runs are labelled ``lamp@style6``, ``lamp@r3m``,
``lamp@alpha0.5``, ...

An experiment preset is a BUDGET (steps, evaluations, the default grid); the agent's own sizes
and schedule are its config preset (``agent_preset``, e.g. feature-SAC's ``default``).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from itertools import zip_longest
from pathlib import Path
from typing import Any

import lamp_envs
from lamp_agents.common.settings import check_count
from lamp_envs.checks import check_choice, check_choices
from lamp_envs.seeds import check_run_seed
from lamp_rewards import DEFAULT_PROMPT_STYLE

TASK_IDS = lamp_envs.TASK_ENV_IDS
DEFAULT_REWARD_MODEL = "builtin"


@dataclass(frozen=True)
class Arm:
    """How an arm pretrains: ``alpha`` weighs novelty against the VLM (``None``: no
    pretraining); ``novelty`` is the novelty term's kind."""

    alpha: float | None
    novelty: str = "p2e"


ARMS: dict[str, Arm] = {
    "scratch": Arm(None),
    "p2e": Arm(1.0, "p2e"),
    "rnd": Arm(1.0, "rnd"),
    "lamp": Arm(0.9, "p2e"),
    "vlm": Arm(0.0),
}
DEFAULT_ARMS = ("scratch", "p2e", "lamp", "vlm")
MIXED_ARM = "lamp"  # the arm an alpha ablation varies
MIXED_ARM_ALPHA = ARMS[MIXED_ARM].alpha


@dataclass(frozen=True)
class ExperimentConfig:
    """An experiment's budget and default grid; the presets are in :data:`PRESETS`."""

    name: str
    pretrain_steps: int
    finetune_steps: int
    eval_every: int  # finetuning (and pretraining) env steps between two evaluations
    eval_episodes: int = 20  # greedy episodes per evaluation, on layouts no training used
    max_episode_steps: int = 150
    agent_preset: str = "default"
    tasks: tuple[str, ...] = ("LampReachTarget-v0",)
    seeds: tuple[int, ...] = (0,)
    arms: tuple[str, ...] = DEFAULT_ARMS

    def check(self) -> None:
        for name in ("pretrain_steps", "finetune_steps", "eval_every", "eval_episodes"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.max_episode_steps <= 0:
            raise ValueError(f"max_episode_steps must be positive, got {self.max_episode_steps}")


PRESETS: dict[str, ExperimentConfig] = {
    # For tests: the smallest budgets, two evaluations per run.
    "tiny": ExperimentConfig(
        name="tiny", pretrain_steps=60, finetune_steps=60, eval_every=30, eval_episodes=2,
        max_episode_steps=15, agent_preset="tiny",
    ),
    # Figure 5's three arms on one task and seed (the README's first experiment).
    "quick": ExperimentConfig(
        name="quick", pretrain_steps=2_000, finetune_steps=8_000, eval_every=2_000,
        arms=("scratch", "p2e", "lamp"),
    ),
    # Two tasks x three seeds x four arms, the envs' 150-step episodes: 33 units, for 2 workers
    # (its run and timings: docs/results/small_experiment.md).
    "small": ExperimentConfig(
        name="small", pretrain_steps=3_000, finetune_steps=8_000, eval_every=2_000,
        tasks=("LampReachTarget-v0", "LampPushButton-v0"), seeds=(0, 1, 2),
    ),
    # The paper's ablation task: 9 pretrainings, 9 finetunings and 3 scratch runs, sized for 2
    # workers on 2 cores (its run and timings: docs/results/grasp_experiment.md); the pretraining
    # budget is read off docs/results/pretraining_curve.md.
    "grasp": ExperimentConfig(
        name="grasp", pretrain_steps=10_000, finetune_steps=20_000, eval_every=5_000,
        tasks=("LampPickUpCup-v0",), seeds=(0, 1, 2),
    ),
    # The eight-task table: feature-SAC from scratch on all eight tasks, three seeds, at the
    # budget where the grasp tasks are learned (docs/results/grasping.md; the 20k-step table of
    # docs/results/feature_sac_table.md learned none): 24 runs of about 40 minutes each here.
    "table": ExperimentConfig(
        name="table", pretrain_steps=1, finetune_steps=50_000, eval_every=10_000,
        tasks=TASK_IDS, seeds=(0, 1, 2), arms=("scratch",),
    ),
    # The paper's budgets (Figure 5: 1M pretraining steps; its finetuning axes end near
    # 100k-500k steps) on all eight tasks and three seeds, for GPUs.
    "paper": ExperimentConfig(
        name="paper", pretrain_steps=1_000_000, finetune_steps=500_000, eval_every=10_000,
        tasks=TASK_IDS, seeds=(0, 1, 2),
    ),
}  # fmt: skip


def get_preset(name: str, **overrides: Any) -> ExperimentConfig:
    """The preset ``name`` with fields replaced (``None`` values ignored), checked."""
    check_choice("preset", name, PRESETS)
    config = replace(PRESETS[name], **{k: v for k, v in overrides.items() if v is not None})
    config.check()
    return config


def default_logdir(preset: str) -> Path:
    """One folder per preset, so trying ``quick`` first never blocks ``small``."""
    return Path("lamp_runs") / preset


@dataclass(frozen=True)
class Pretraining:
    """One pretraining, shared by every task of its arm, seed, prompt style, reward model and
    alpha (``None``: the arm's own)."""

    arm: str
    seed: int
    prompt_style: int = DEFAULT_PROMPT_STYLE
    reward_model: str = DEFAULT_REWARD_MODEL
    alpha: float | None = None

    @property
    def mix(self) -> float:
        """The weight of novelty against the VLM this pretraining uses."""
        own = ARMS[self.arm].alpha
        assert own is not None, f"{self.arm} does not pretrain"
        return own if self.alpha is None else self.alpha

    @property
    def label(self) -> str:
        """The arm, tagged with its ablation variant: ``lamp``, ``lamp@style6``, ``lamp@r3m``,
        ``lamp@alpha0.5``."""
        tags = []
        if self.prompt_style != DEFAULT_PROMPT_STYLE:
            tags.append(f"style{self.prompt_style}")
        if self.reward_model != DEFAULT_REWARD_MODEL:
            tags.append(self.reward_model)
        if self.alpha is not None:
            tags.append(f"alpha{self.alpha:g}")
        return "@".join([self.arm, *tags])

    @property
    def name(self) -> str:
        return f"{self.label}_seed{self.seed}"


@dataclass(frozen=True)
class Run:
    """One finetuning (or from-scratch training) of an arm variant on a task."""

    label: str
    task: str
    seed: int
    pretraining: Pretraining | None

    @property
    def arm(self) -> str:
        return self.label.split("@")[0]

    @property
    def key(self) -> tuple[str, str, int]:
        return (self.label, self.task, self.seed)

    @property
    def name(self) -> str:
        return f"{self.label}_{self.task}_seed{self.seed}"


def _unique(values: Sequence[Any]) -> list[Any]:
    return list(dict.fromkeys(values))


def make_grid(
    arms: Sequence[str],
    tasks: Sequence[str],
    seeds: Sequence[int],
    prompt_styles: Sequence[int] = (DEFAULT_PROMPT_STYLE,),
    reward_models: Sequence[str] = (DEFAULT_REWARD_MODEL,),
    alphas: Sequence[float] = (),
) -> list[Run]:
    """Every run, each once (repeated names on the command line count once); ``scratch`` does
    not pretrain, so it runs once per task and seed whatever the ablation. ``alphas`` (each in
    [0, 1]) vary the ``lamp`` arm's mix, whose own 0.9 is one of them only where given; the
    other arms are defined by their alpha and keep it."""
    from lamp_rewards import MODEL_LOADERS, PROMPT_STYLES

    check_choices("arm", arms, ARMS)
    check_choices("task", tasks, TASK_IDS)
    check_choices("prompt style", prompt_styles, PROMPT_STYLES)
    check_choices("reward model", reward_models, MODEL_LOADERS)
    for seed in seeds:  # a negative one fails in a worker (gymnasium), 1.5 would become 1
        check_count("seed", seed, least=0)
    for alpha in alphas:
        if isinstance(alpha, bool) or not isinstance(alpha, int | float) or not 0 <= alpha <= 1:
            raise ValueError(f"alpha must be a number in [0, 1], got {alpha!r}")
    if alphas and MIXED_ARM not in arms:
        raise ValueError(
            f"alphas vary the {MIXED_ARM} arm, which this grid does not run: add {MIXED_ARM} to "
            "--arms"
        )
    mixes = [None if a == MIXED_ARM_ALPHA else float(a) for a in _unique(alphas)] or [None]
    arms, tasks = _unique(arms), _unique(tasks)
    seeds = _unique([check_run_seed(int(s)) for s in seeds])
    if not arms or not tasks or not seeds:
        raise ValueError("need at least one arm, one task and one seed")
    runs = []
    for seed in seeds:
        for task in tasks:
            for arm in arms:
                if ARMS[arm].alpha is None:
                    runs.append(Run(arm, task, seed, None))
                    continue
                for style in _unique(prompt_styles):
                    for model in _unique(reward_models):
                        for mix in mixes if arm == MIXED_ARM else [None]:
                            job = Pretraining(arm, seed, int(style), model, mix)
                            runs.append(Run(job.label, task, seed, job))
    return runs


def start_order(
    pretrainings: Iterable[Pretraining], ready: Iterable[Run]
) -> list[Pretraining | Run]:
    """The order the first jobs start in: the pretrainings and the runs that need none,
    alternately. Pretrainings first would leave the runs that need none waiting behind them,
    then queued with the pretrained runs, so that a small grid such as ``quick`` (two
    pretrainings, three finetunings, two workers) ends with one finetuning alone on one worker.
    Alternating, one worker trains scratch while the other pretrains."""
    order: list[Pretraining | Run] = []
    for pair in zip_longest(pretrainings, ready):
        order += [what for what in pair if what is not None]
    return order


__all__ = [
    "ARMS",
    "DEFAULT_ARMS",
    "PRESETS",
    "TASK_IDS",
    "Arm",
    "ExperimentConfig",
    "Pretraining",
    "Run",
    "default_logdir",
    "get_preset",
    "make_grid",
    "start_order",
]
