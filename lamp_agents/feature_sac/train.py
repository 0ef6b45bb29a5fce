"""Training the feature-SAC agent: from scratch on a task, LAMP pretraining, and finetuning,
each with greedy evaluation on held-out layouts.

The agent is stable-baselines3's SAC (:class:`~lamp_agents.feature_sac.update.FeatureSAC`,
the same update with less work, and
:class:`~lamp_agents.feature_sac.policy.FeatureSACPolicy`) on
``{features, state, lang_embedding}``: the frozen features of both camera views
(:class:`~lamp_agents.feature_sac.features.FrozenFeatureVecEnv`), the 10-D proprio and an
instruction's text embedding. A logdir is the run contract's (:mod:`lamp_agents.common.runs`),
with ``model.zip`` (the SB3 agent's file, read back with
:func:`lamp_agents.sb3.safe_load.load_into`, which runs no code from it) and ``replay.npz`` (the
replay buffer's arrays, :mod:`lamp_agents.sb3.replay_file`) as the checkpoint
(:mod:`lamp_agents.sb3.runs`).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, fields, replace
from pathlib import Path
from typing import Any

import torch
from stable_baselines3 import SAC
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv
from tqdm import tqdm

import lamp_envs
from lamp_agents.common.devices import check_device
from lamp_agents.common.files import write_text
from lamp_agents.common.runs import (
    EVAL_EVERY,
    OpenRun,
    RunResult,
    check_pretrain_env,
    check_pretrained,
    check_task,
    finetune_instruction,
    read_record,
    reward_settings,
    run_once,
    run_record,
)
from lamp_agents.common.settings import finetuning_config
from lamp_agents.feature_sac.config import NETWORK_FIELDS, PRESETS, FeatureSACConfig, get_config
from lamp_agents.feature_sac.demonstrations import add_demonstrations
from lamp_agents.feature_sac.features import FrozenFeatureVecEnv
from lamp_agents.feature_sac.novelty import FeatureDisagreementVecEnv
from lamp_agents.feature_sac.policy import FeatureSACPolicy
from lamp_agents.feature_sac.update import FeatureSAC
from lamp_agents.sb3.action_repeat import repeat_wrapper
from lamp_agents.sb3.evaluation import evaluate
from lamp_agents.sb3.finetune import linear_probe_critic, make_instructed_venv
from lamp_agents.sb3.language import LanguageRewardVecWrapper
from lamp_agents.sb3.rnd import RNDRewardWrapper
from lamp_agents.sb3.runs import MODEL_FILE, learn
from lamp_agents.sb3.safe_load import load_into, read_model
from lamp_envs.seeds import EVAL_SEED_BASE, demonstration_seed
from lamp_rewards import DEFAULT_PROMPT_STYLE, RewardModel, load_reward_model

AGENT = "feature-sac"
DEMONSTRATIONS_FILE = "demonstrations.json"  # what the optional demonstrations mode recorded
DEFAULT_PRESET = "default"


class Models:
    """The frozen models a run uses, each loaded once: the feature encoder (the config's) and
    the language model (``reward_model``: LAMP's reward and the instruction embeddings)."""

    def __init__(
        self,
        config: FeatureSACConfig,
        reward_model: str = "builtin",
        reward_checkpoint: str | None = None,
        device: str | None = None,
    ) -> None:
        if device is not None:
            check_device(device)  # a device this machine's torch build lacks, refused up front
        self.encoder = load_reward_model(config.encoder, config.encoder_checkpoint, device)
        same = (reward_model, reward_checkpoint) == (config.encoder, config.encoder_checkpoint)
        self.language: RewardModel = (
            self.encoder if same else load_reward_model(reward_model, reward_checkpoint, device)
        )
        self.settings = {"reward_model": reward_model, "reward_checkpoint": reward_checkpoint}


def make_task_venv(
    env_id: str,
    config: FeatureSACConfig,
    models: Models,
    seed: int,
    n_envs: int | None = None,
    instruction: str | None = None,
    novelty: bool = False,
) -> VecEnv:
    """``env_id`` (shaped reward) conditioned on one instruction (default: the task's first),
    images turned into features. ``novelty=True`` (a training env) adds
    ``config.novelty_bonus * r_novelty`` to the reward where that bonus is set."""
    venv = make_instructed_venv(
        env_id,
        models.language,
        instruction,
        n_envs=config.n_envs if n_envs is None else n_envs,
        seed=seed,
        env_kwargs={"max_episode_steps": config.max_episode_steps},
        action_repeat=config.action_repeat,
    )
    return encode_frames(venv, config, models, config.novelty_bonus if novelty else 0.0, seed)


def encode_frames(
    venv: VecEnv, config: FeatureSACConfig, models: Models, novelty_scale: float, seed: int
) -> VecEnv:
    """Frames turned into the encoder's features, with ``novelty_scale * r_novelty`` added to
    the reward where the scale is positive: feature disagreement (``config.novelty == "p2e"``,
    on the features) or RND (``"rnd"``, on the front camera's frames)."""
    if novelty_scale > 0 and config.novelty == "rnd":
        venv = RNDRewardWrapper(venv, reward_mode="add", scale=novelty_scale, seed=seed)
    venv = FrozenFeatureVecEnv(venv, models.encoder)
    if novelty_scale > 0 and config.novelty == "p2e":
        venv = FeatureDisagreementVecEnv(
            venv,
            members=config.novelty_members,
            hidden=config.novelty_hidden,
            reward_mode="add",
            scale=novelty_scale,
            seed=seed,
        )
    return venv


def make_pretrain_venv(
    config: FeatureSACConfig,
    models: Models,
    seed: int,
    prompt_style: int = DEFAULT_PROMPT_STYLE,
    n_envs: int | None = None,
    novelty: bool = True,
) -> VecEnv:
    """``LampPretrain-v0`` with reward ``alpha * r_novelty + (1 - alpha) * r_LAMP``.

    The LAMP term is the language model's reward for a prompt sampled per episode
    (:class:`~lamp_agents.sb3.language.LanguageRewardVecWrapper`, which also adds the prompt's
    ``lang_embedding``); :func:`encode_frames` adds the novelty term. ``novelty=False``
    leaves it out (evaluation).
    """
    alpha = config.alpha
    venv: VecEnv = make_vec_env(
        lamp_envs.PRETRAIN_ENV_ID,
        n_envs=config.n_envs if n_envs is None else n_envs,
        seed=seed,
        env_kwargs={"max_episode_steps": config.max_episode_steps},
        **repeat_wrapper(config.action_repeat),
    )
    venv = LanguageRewardVecWrapper(
        venv,
        models.language,
        prompt_style=prompt_style,
        reward_mode="replace",
        scale=1 - alpha,
        seed=seed,
    )
    return encode_frames(venv, config, models, alpha if novelty else 0.0, seed)


def new_agent(config: FeatureSACConfig, venv: VecEnv, seed: int, device: str = "cpu") -> SAC:
    """An untrained SAC of the config's sizes on ``venv``."""
    return FeatureSAC(
        FeatureSACPolicy,
        venv,
        seed=seed,
        verbose=0,
        device=device,
        policy_kwargs=config.policy_kwargs(),
        **config.sac_kwargs(),
    )


def _record(kind: str, config: FeatureSACConfig, **settings: Any) -> dict[str, Any]:
    return run_record(AGENT, kind, config, PRESETS, **settings)


def train_from_scratch(
    env_id: str,
    logdir: str | Path,
    steps: int,
    config: FeatureSACConfig | None = None,
    *,
    seed: int = 0,
    reward_model: str = "builtin",
    reward_checkpoint: str | None = None,
    eval_every: int = EVAL_EVERY,
    device: str = "cpu",
    progress: bool = True,
    report: Callable[[int], object] | None = None,
) -> RunResult:
    """SAC with every part trained (actor, both critics, temperature) on ``env_id``; the
    instruction is embedded by ``reward_model``'s text encoder. With ``config.demo_episodes``
    the scripted expert's episodes join the replay first (an optional mode, not LAMP's:
    :mod:`lamp_agents.feature_sac.demonstrations`)."""
    check_task(env_id)
    config = get_config() if config is None else config
    record = _record("scratch", config, env_id=env_id, steps=steps, eval_every=eval_every,
                     seed=seed, device=device, reward_model=reward_model,
                     reward_checkpoint=reward_checkpoint)  # fmt: skip

    def start(run: OpenRun) -> RunResult:
        models = Models(config, reward_model, reward_checkpoint, device)
        venv = make_task_venv(env_id, config, models, seed, novelty=True)
        eval_venv = make_task_venv(env_id, config, models, EVAL_SEED_BASE, config.eval_sub_envs)
        agent = new_agent(config, venv, seed, device)
        if config.demo_episodes:
            if progress:
                tqdm.write(f"recording {config.demo_episodes} scripted-expert episodes")
            demo_venv = make_task_venv(env_id, config, models, demonstration_seed(seed), 1)
            horizon = -(-config.max_episode_steps // config.action_repeat)
            made = add_demonstrations(agent, demo_venv, config.demo_episodes, horizon)
            write_text(run.logdir / DEMONSTRATIONS_FILE, json.dumps(asdict(made), indent=2))
            if progress:
                tqdm.write(made.line())
        return learn(agent, run, eval_venv, config.eval_episodes, steps, eval_every,
                     config.action_repeat, progress, report)  # fmt: skip

    return run_once(logdir, record, start)


def _no_demonstrations(config: FeatureSACConfig, kind: str) -> None:
    if config.demo_episodes:
        raise ValueError(
            f"demo_episodes is for training from scratch (lamp train); a {kind} follows the "
            "LAMP protocol, which has no demonstrations"
        )


def pretrain(
    env_id: str,
    logdir: str | Path,
    steps: int,
    config: FeatureSACConfig | None = None,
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
    """Language-conditioned SAC on ``LampPretrain-v0``'s mixed reward (the only ``env_id`` it
    takes); the greedy evaluation episodes (unseen scenes, sampled prompts) log the
    reach-and-grasp ``eval_return``."""
    check_pretrain_env(env_id, "feature-SAC")
    config = get_config() if config is None else config
    _no_demonstrations(config, "pretraining")
    record = _record("pretrain", config, env_id=env_id, steps=steps, eval_every=eval_every,
                     seed=seed, device=device, prompt_style=prompt_style,
                     reward_model=reward_model, reward_checkpoint=reward_checkpoint)  # fmt: skip

    def start(run: OpenRun) -> RunResult:
        models = Models(config, reward_model, reward_checkpoint, device)
        venv = make_pretrain_venv(config, models, seed, prompt_style)
        eval_venv = make_pretrain_venv(
            config, models, EVAL_SEED_BASE, prompt_style, config.eval_sub_envs, novelty=False
        )
        agent = new_agent(config, venv, seed, device)
        return learn(agent, run, eval_venv, config.eval_episodes, steps, eval_every,
                     config.action_repeat, progress, report)  # fmt: skip

    return run_once(logdir, record, start)


def choose_instruction(
    agent: SAC,
    env_id: str,
    config: FeatureSACConfig,
    models: Models,
    candidates: int,
    seed: int,
) -> tuple[str, dict[str, float]]:
    """The paper's appendix: of the task's first ``candidates`` instructions, the one whose
    zero-shot greedy return (one training-seed layout, before finetuning) is highest."""
    returns = {}
    for instruction in lamp_envs.instructions(env_id)[:candidates]:
        venv = make_task_venv(env_id, config, models, seed, n_envs=1, instruction=instruction)
        returns[instruction] = evaluate(agent, venv, 1, seed_base=seed)["return"]
        venv.close()
    return max(returns, key=returns.__getitem__), returns


def start_finetuning(agent: FeatureSAC, critic: str = "probe", critic_warmup: int = 0) -> None:
    """A loaded pretrained SAC made ready for a task: the actor keeps its weights and trains
    fully; the temperature restarts at SAC's initial 1.0; the critics become what ``critic``
    names (:data:`~lamp_agents.feature_sac.config.FINETUNE_CRITICS`): ``"probe"``, the paper's
    linear probe (frozen bodies under fresh output layers), ``"bodies"`` (trainable bodies
    under fresh output layers) or ``"fresh"`` (re-initialised whole). Output layers are fresh
    every way: the pretraining's Q-values are of another reward, on another scale. Then
    ``critic_warmup`` critic-only updates come before the first actor update."""
    q_nets = agent.policy.critic.q_networks
    with torch.no_grad():
        layers = [m for q in q_nets for m in q] if critic == "fresh" else [q[-1] for q in q_nets]
        if critic == "fresh":
            layers += list(agent.policy.critic.features_extractor.modules())
        for layer in layers:
            if hasattr(layer, "reset_parameters"):
                layer.reset_parameters()
        agent.policy.critic_target.load_state_dict(agent.policy.critic.state_dict())
        if agent.log_ent_coef is not None:
            agent.log_ent_coef.zero_()
    if critic == "probe":
        linear_probe_critic(agent)
    optimizer = agent.policy.critic.optimizer
    agent.policy.critic.optimizer = type(optimizer)(
        agent.policy.critic.parameters(), **optimizer.defaults
    )
    if agent.ent_coef_optimizer is not None:
        optimizer = agent.ent_coef_optimizer
        agent.ent_coef_optimizer = type(optimizer)([agent.log_ent_coef], **optimizer.defaults)
    agent.critic_warmup = critic_warmup


def read_run(logdir: str | Path) -> dict[str, Any]:
    """A feature-SAC logdir's saved settings, with its config as a :class:`FeatureSACConfig`."""
    saved = read_record(logdir)
    if saved is None:
        raise FileNotFoundError(f"{logdir} holds no feature-SAC run (no config.json)")
    if saved.get("agent") != AGENT or not isinstance(saved.get("config"), dict):
        raise ValueError(f"{Path(logdir) / 'config.json'} is not a feature-SAC run's config")
    known = {f.name for f in fields(FeatureSACConfig)}
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in saved["config"].items()}
    if "critic_probe" in values:  # runs saved before finetune_critic named the protocol
        values.setdefault("finetune_critic", "probe" if values.pop("critic_probe") else "bodies")
    saved["config"] = get_config("default", **{k: v for k, v in values.items() if k in known})
    return saved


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
    """A pretrained agent (its logdir) on ``env_id``'s shaped reward, conditioned on one fixed
    instruction (the task's first, the one given, or the best of ``tune_instruction``).

    Actor and temperature train fully; the critics become what ``finetune_critic`` names
    (:func:`start_finetuning`; the paper's linear probe is ``"probe"``), after
    ``critic_warmup`` critic-only updates. The replay buffer
    starts empty (a resumed finetuning's: as its checkpoint saved it). ``overrides`` replace
    config fields (the networks' sizes stay the checkpoint's). The instruction is embedded by
    the pretraining's language model.
    """
    check_task(env_id)
    check_pretrained(pretrained, AGENT)
    pretrained = Path(pretrained)
    saved = read_run(pretrained)
    model_file = read_model(pretrained / MODEL_FILE)  # refused here, before the logdir is made
    config = finetuning_config(saved["config"], overrides, NETWORK_FIELDS)
    _no_demonstrations(config, "finetuning")
    models = Models(config, **reward_settings(saved), device=device)

    def tune() -> str:
        probe = make_task_venv(env_id, config, models, seed)
        agent = load_into(new_agent(config, probe, seed, device), model_file)
        return choose_instruction(agent, env_id, config, models, tune_instruction, seed)[0]

    instruction = finetune_instruction(logdir, env_id, instruction, tune_instruction, tune)
    record = _record("finetune", config, env_id=env_id, steps=steps, eval_every=eval_every,
                     seed=seed, device=device, pretrained=str(pretrained),
                     instruction=instruction, tune_instruction=tune_instruction,
                     **models.settings)  # fmt: skip

    def start(run: OpenRun) -> RunResult:
        venv = make_task_venv(env_id, config, models, seed, instruction=instruction, novelty=True)
        agent = load_into(new_agent(config, venv, seed, device), model_file)
        start_finetuning(agent, config.finetune_critic, config.critic_warmup)
        agent.set_random_seed(seed)
        eval_venv = make_task_venv(
            env_id, config, models, EVAL_SEED_BASE, config.eval_sub_envs, instruction=instruction
        )
        return learn(agent, run, eval_venv, config.eval_episodes, steps, eval_every,
                     config.action_repeat, progress, report)  # fmt: skip

    return run_once(logdir, record, start)


def with_novelty(config: FeatureSACConfig, alpha: float, novelty: str) -> FeatureSACConfig:
    """``config`` pretraining on ``alpha * r_novelty + (1 - alpha) * r_LAMP`` with the novelty
    ``novelty`` names (an experiment's arm)."""
    return replace(config, alpha=alpha, novelty=novelty)


__all__ = [
    "AGENT",
    "DEFAULT_PRESET",
    "MODEL_FILE",
    "PRESETS",
    "FeatureSACConfig",
    "Models",
    "choose_instruction",
    "encode_frames",
    "finetune",
    "get_config",
    "make_pretrain_venv",
    "make_task_venv",
    "new_agent",
    "pretrain",
    "read_run",
    "start_finetuning",
    "train_from_scratch",
    "with_novelty",
]
