"""Finetuning a LAMP-pretrained SB3 PPO policy on a downstream task.

A policy pretrained on :func:`~lamp_agents.sb3.mix.make_pretrain_venv` is language-conditioned:
its observations carry ``lang_embedding``. Downstream, the instruction is fixed (the task's own,
``task.instructions[0]`` by default): :func:`make_instructed_venv` conditions every sub-env on that
one instruction with :class:`lamp_rewards.InstructionWrapper`, and the reward is the task's
shaped reward.

``finetune_critic`` names what the pretrained critic (PPO's value function) becomes, as
feature-SAC's field of that name does (:data:`~lamp_agents.common.settings.FINETUNE_CRITICS`,
:func:`start_critic`): the value head ``policy.value_net`` is re-initialised every way (the
pretraining's values are of another reward), and the value body
(``policy.mlp_extractor.value_net``, and the value features extractor
``policy.vf_features_extractor`` when the policy was built with
``share_features_extractor=False``) is frozen (``"probe"``, the paper's critic linear probe,
:func:`linear_probe_critic`), trained from its pretrained weights (``"bodies"``) or
re-initialised (``"fresh"``). ``None`` keeps the whole value function as pretrained, trainable.
With SB3's default shared features extractor the CNN is the actor's too, and is neither frozen
nor reset; pretrain with ``policy_kwargs={"share_features_extractor": False}`` to probe a fully
frozen critic body.
"""

from __future__ import annotations

import warnings
from os import PathLike
from typing import Any

import gymnasium as gym
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv
from torch import nn

import lamp_envs
from lamp_agents.common.settings import check_count, check_finetune_critic
from lamp_agents.sb3.action_repeat import ActionRepeat
from lamp_agents.sb3.safe_load import BoxShape, load_ppo, read_model, space_shapes
from lamp_rewards import LANG_KEY, InstructionWrapper, RewardModel, load_reward_model


def make_instructed_venv(
    env_id: str,
    model: RewardModel,
    instruction: str | None = None,
    n_envs: int = 1,
    seed: int = 0,
    env_kwargs: dict[str, Any] | None = None,
    vec_env_cls: type[VecEnv] = DummyVecEnv,
    action_repeat: int = 1,
) -> VecEnv:
    """``env_id`` with its shaped reward (unless ``env_kwargs`` says otherwise), every sub-env
    conditioned on one instruction (default: the task's first) by
    :class:`lamp_rewards.InstructionWrapper`, embedded by ``model``, and acting every
    ``action_repeat`` env steps (:class:`~lamp_agents.sb3.action_repeat.ActionRepeat`)."""
    check_count("n_envs", n_envs)
    instruction = lamp_envs.instructions(env_id)[0] if instruction is None else instruction

    def wrap(env: gym.Env) -> gym.Env:
        env = ActionRepeat(env, action_repeat) if action_repeat > 1 else env
        return InstructionWrapper(env, model=model, instruction=instruction)

    return make_vec_env(
        env_id,
        n_envs=n_envs,
        seed=seed,
        vec_env_cls=vec_env_cls,
        env_kwargs={"reward_type": "shaped", **(env_kwargs or {})},
        wrapper_class=wrap,
    )


# --- loading and checking a checkpoint --------------------------------------------------------


def checkpoint_spaces(path: str | PathLike) -> tuple[dict[str, BoxShape], dict[str, BoxShape]]:
    """The shapes and dtypes of the (observation, action) spaces a saved SB3 model was trained
    with, by key (``""`` for a plain Box), read without unpickling anything."""
    saved = read_model(path)
    return saved.space_shapes("observation_space"), saved.space_shapes("action_space")


def _describe(shapes: dict[str, BoxShape]) -> dict[str, str]:
    return {key: f"{box.shape} {box.dtype}" for key, box in shapes.items()}


def check_spaces(path: str | PathLike, venv: VecEnv) -> None:
    """Raise a ValueError naming every difference of shape or dtype if ``venv`` does not fit
    the checkpoint."""
    expected_obs, expected_action = map(_describe, checkpoint_spaces(path))
    # SB3 transposes image keys to CHW when it wraps an env; compare what the policy would see.
    wrapped = BaseAlgorithm._wrap_env(venv, verbose=0, monitor_wrapper=False)
    got_obs = _describe(space_shapes(wrapped.observation_space))
    got_action = _describe(space_shapes(wrapped.action_space))
    problems = [
        f"{key!r}: checkpoint {expected_obs.get(key)}, env {got_obs.get(key)}"
        for key in sorted(set(expected_obs) | set(got_obs))
        if expected_obs.get(key) != got_obs.get(key)
    ]
    if got_action != expected_action:
        problems.append(f"action space: checkpoint {expected_action}, env {got_action}")
    if problems:
        lang_missing = LANG_KEY in expected_obs and LANG_KEY not in got_obs
        hint = " (a language-conditioned checkpoint needs an instruction: make_instructed_venv)"
        hint = hint if lang_missing else ""
        raise ValueError(
            f"checkpoint {str(path)!r} does not fit this env{hint}: " + "; ".join(problems)
        )


def linear_probe_critic(model: PPO | SAC) -> list[str]:
    """The paper's critic linear probe: freeze the critic's body, keep its output layer
    trainable; return the frozen parameters' names.

    PPO: the value MLP body (and its own features extractor, see the module docs). SAC: the
    critic's features extractor and every layer of each Q-network but the last (the target
    networks follow by Polyak averaging).
    """
    policy = model.policy
    if isinstance(model, SAC):
        bodies: list[nn.Module] = [q_net[:-1] for q_net in policy.critic.q_networks]
        if not policy.share_features_extractor:
            bodies.append(policy.critic.features_extractor)
    else:
        bodies = [policy.mlp_extractor.value_net]
        if not policy.share_features_extractor:
            bodies.append(policy.vf_features_extractor)
    frozen = {id(p) for body in bodies for p in body.parameters()}
    for body in bodies:
        body.requires_grad_(False)  # grads stay None, so Adam leaves these weights alone
    return [name for name, p in policy.named_parameters() if id(p) in frozen]


def start_critic(model: PPO, finetune_critic: str) -> list[str]:
    """A loaded PPO's value function made ready for a task as ``finetune_critic`` names
    (module docs); returns the names of the parameters re-initialised. The actor keeps its
    weights and its Adam moments; the value function's moments are dropped (they are of the
    pretraining's reward), as feature-SAC's critics get a fresh optimizer."""
    check_finetune_critic(finetune_critic)
    policy = model.policy
    bodies: list[nn.Module] = [policy.mlp_extractor.value_net]
    if not policy.share_features_extractor:
        bodies.append(policy.vf_features_extractor)
    reset = [policy.value_net, *(bodies if finetune_critic == "fresh" else [])]
    for layer in (layer for module in reset for layer in module.modules()):
        if hasattr(layer, "reset_parameters"):
            layer.reset_parameters()
    if finetune_critic == "probe":
        linear_probe_critic(model)
    for module in (policy.value_net, *bodies):
        for parameter in module.parameters():
            policy.optimizer.state.pop(parameter, None)
    fresh = {id(p) for module in reset for p in module.parameters()}
    return [name for name, p in policy.named_parameters() if id(p) in fresh]


def _critic_choice(finetune_critic: str | None, probe_critic: bool | None) -> str | None:
    """``finetune_critic``, or what the older ``probe_critic=True/False`` meant."""
    if probe_critic is None:
        return finetune_critic
    if finetune_critic is not None:
        raise ValueError("give finetune_critic, not probe_critic as well (its older name)")
    warnings.warn(
        "probe_critic is now finetune_critic: probe_critic=True is finetune_critic='probe', "
        "False is finetune_critic=None",
        DeprecationWarning,
        stacklevel=3,
    )
    return "probe" if probe_critic else None


def load_for_finetuning(
    pretrained_path: str | PathLike,
    venv: VecEnv,
    finetune_critic: str | None = None,
    device: str = "cpu",
    *,
    probe_critic: bool | None = None,
    **ppo_kwargs: Any,
) -> PPO:
    """The checkpoint as a PPO on ``venv`` (checked first), its critic as ``finetune_critic``
    names (:func:`start_critic`; ``None``: as pretrained); read with no code run from the file
    (:func:`~lamp_agents.sb3.safe_load.load_ppo`). ``probe_critic``: the older keyword
    (``True`` is ``finetune_critic="probe"``).

    ``ppo_kwargs`` override saved hyperparameters (e.g. ``n_steps``, ``batch_size``)."""
    finetune_critic = _critic_choice(finetune_critic, probe_critic)
    if finetune_critic is not None:
        check_finetune_critic(finetune_critic)
    check_spaces(pretrained_path, venv)
    model = load_ppo(pretrained_path, venv, device=device, **ppo_kwargs)
    if finetune_critic is not None:
        start_critic(model, finetune_critic)
    return model


def finetune(
    pretrained_path: str | PathLike,
    env_id: str,
    instruction: str | None = None,
    total_timesteps: int = 2048,
    finetune_critic: str | None = None,
    n_envs: int = 1,
    seed: int = 0,
    model: RewardModel | None = None,
    env_kwargs: dict[str, Any] | None = None,
    vec_env_cls: type[VecEnv] = DummyVecEnv,
    device: str = "cpu",
    callback: BaseCallback | None = None,
    *,
    probe_critic: bool | None = None,
    **ppo_kwargs: Any,
) -> PPO:
    """Load a pretrained PPO, its critic as ``finetune_critic`` names (module docs; ``None``:
    as pretrained), and train it on ``env_id``'s shaped reward.

    The env's ``image_size`` defaults to the checkpoint's, and a language-conditioned checkpoint
    gets :func:`make_instructed_venv`'s instruction (``instruction``, default the task's first,
    embedded by ``model``, default the built-in one). ``probe_critic``: the older keyword
    (``True`` is ``finetune_critic="probe"``).
    """
    finetune_critic = _critic_choice(finetune_critic, probe_critic)
    expected_obs, _ = checkpoint_spaces(pretrained_path)
    env_kwargs = {"reward_type": "shaped", **(env_kwargs or {})}
    if "image_front" in expected_obs:
        env_kwargs.setdefault("image_size", max(expected_obs["image_front"].shape))
    venv: VecEnv
    if LANG_KEY in expected_obs:
        model = load_reward_model() if model is None else model
        venv = make_instructed_venv(
            env_id, model, instruction, n_envs, seed, env_kwargs, vec_env_cls=vec_env_cls
        )
    else:
        venv = make_vec_env(
            env_id, n_envs=n_envs, seed=seed, vec_env_cls=vec_env_cls, env_kwargs=env_kwargs
        )
    agent = load_for_finetuning(pretrained_path, venv, finetune_critic, device, **ppo_kwargs)
    agent.set_random_seed(seed)
    agent.learn(total_timesteps=total_timesteps, callback=callback)
    return agent


__all__ = [
    "check_spaces",
    "checkpoint_spaces",
    "finetune",
    "linear_probe_critic",
    "load_for_finetuning",
    "make_instructed_venv",
    "start_critic",
]
