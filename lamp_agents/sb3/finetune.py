"""Finetuning a LAMP-pretrained SB3 PPO policy on a downstream task.

A policy pretrained on :func:`~lamp_agents.sb3.mix.make_pretrain_venv` is language-conditioned:
its observations carry ``lang_embedding``. Downstream, the instruction is fixed (the task's own,
``task.instructions[0]`` by default), so :func:`condition_on_instruction` appends that one
instruction's embedding to every observation, and the reward is the task's shaped reward.

``probe_critic=True`` is the paper's critic linear probe (:func:`linear_probe_critic`): the value
MLP body (``policy.mlp_extractor.value_net``, and the value features extractor
``policy.vf_features_extractor`` when the policy was built with
``share_features_extractor=False``) gets ``requires_grad=False``, so only the value head
``policy.value_net`` (and the actor) train. With SB3's default shared features extractor the CNN
is the actor's too and keeps training; pretrain with
``policy_kwargs={"share_features_extractor": False}`` to probe a fully frozen critic body.
"""

from __future__ import annotations

from os import PathLike
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn
from torch import nn

import lamp_envs
from lamp_agents.sb3.language import LanguageObservationMixin
from lamp_rewards.models import load_reward_model
from lamp_rewards.models.base import RewardModel
from lamp_rewards.wrappers import LANG_KEY, instruction_embedding


def task_instructions(venv: VecEnv) -> tuple[str, ...]:
    """The downstream task's instruction variants of a VecEnv of a lamp env id (via the sub-env's
    spec, which pickles, so this works with ``SubprocVecEnv`` too)."""
    (spec,) = venv.get_attr("spec", indices=[0])
    return lamp_envs.instructions(None if spec is None else spec.id)


class InstructionConditionedVecEnv(LanguageObservationMixin, VecEnvWrapper):
    """Appends ONE fixed instruction's text embedding as ``lang_embedding`` to observations."""

    def __init__(self, venv: VecEnv, model: RewardModel, instruction: str) -> None:
        self.instruction = instruction
        self.embedding = instruction_embedding(model, instruction)
        space = self._lang_observation_space(venv.observation_space, model)
        super().__init__(venv, observation_space=space)

    def _batch(self, obs: VecEnvObs) -> dict[str, Any]:
        return self._with_embedding(obs, np.tile(self.embedding, (self.num_envs, 1)))

    def reset(self) -> VecEnvObs:
        return self._batch(self.venv.reset())

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, dones, infos = self.venv.step_wait()
        for i in np.flatnonzero(dones):
            terminal = infos[i]["terminal_observation"]
            infos[i]["terminal_observation"] = self._with_embedding(terminal, self.embedding.copy())
        for info in infos:
            info["instruction"] = self.instruction
        return self._batch(obs), rewards, dones, infos


def condition_on_instruction(
    venv: VecEnv, model: RewardModel | None = None, instruction: str | None = None
) -> InstructionConditionedVecEnv:
    """``venv`` with a fixed instruction's ``lang_embedding`` (default: the lamp task's first
    instruction) from ``model`` (default: the built-in model, as at pretraining)."""
    model = load_reward_model() if model is None else model
    instruction = task_instructions(venv)[0] if instruction is None else instruction
    return InstructionConditionedVecEnv(venv, model, instruction)


# --- loading and checking a checkpoint --------------------------------------------------------


def checkpoint_spaces(path: str | PathLike) -> tuple[spaces.Space, spaces.Space]:
    """The (observation, action) spaces a saved SB3 model was trained with."""
    data, _, _ = load_from_zip_file(path, load_data=True, device="cpu")
    return data["observation_space"], data["action_space"]


def _describe(space: spaces.Space) -> dict[str, str]:
    if isinstance(space, spaces.Dict):
        return {key: f"{s.shape} {s.dtype}" for key, s in space.spaces.items()}
    return {"": f"{space.shape} {space.dtype}"}


def check_spaces(path: str | PathLike, venv: VecEnv) -> None:
    """Raise a ValueError naming every difference if ``venv`` does not fit the checkpoint."""
    expected_obs, expected_action = checkpoint_spaces(path)
    # SB3 transposes image keys to CHW when it wraps an env; compare what the policy would see.
    wrapped = BaseAlgorithm._wrap_env(venv, verbose=0, monitor_wrapper=False)
    problems = []
    if wrapped.observation_space != expected_obs:
        want, got = _describe(expected_obs), _describe(wrapped.observation_space)
        for key in sorted(set(want) | set(got)):
            if want.get(key) != got.get(key):
                problems.append(f"{key!r}: checkpoint {want.get(key)}, env {got.get(key)}")
        if not problems:
            problems.append(f"bounds: checkpoint {expected_obs}, env {wrapped.observation_space}")
    if wrapped.action_space != expected_action:
        problems.append(f"action space: checkpoint {expected_action}, env {wrapped.action_space}")
    if problems:
        lang_missing = LANG_KEY in _describe(expected_obs) and LANG_KEY not in _describe(
            wrapped.observation_space
        )
        hint = " (a language-conditioned checkpoint needs condition_on_instruction)"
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


def load_for_finetuning(
    pretrained_path: str | PathLike,
    venv: VecEnv,
    probe_critic: bool = False,
    device: str = "cpu",
    **ppo_kwargs: Any,
) -> PPO:
    """The checkpoint as a PPO on ``venv`` (checked first), optionally critic-probed.

    ``ppo_kwargs`` override saved hyperparameters (e.g. ``n_steps``, ``batch_size``)."""
    check_spaces(pretrained_path, venv)
    model = PPO.load(pretrained_path, env=venv, device=device, **ppo_kwargs)
    if probe_critic:
        linear_probe_critic(model)
    return model


def finetune(
    pretrained_path: str | PathLike,
    env_id: str,
    instruction: str | None = None,
    total_timesteps: int = 2048,
    probe_critic: bool = False,
    n_envs: int = 1,
    seed: int = 0,
    model: RewardModel | None = None,
    env_kwargs: dict[str, Any] | None = None,
    vec_env_cls: type[VecEnv] = DummyVecEnv,
    device: str = "cpu",
    callback: BaseCallback | None = None,
    **ppo_kwargs: Any,
) -> PPO:
    """Load a pretrained PPO and train it on ``env_id``'s shaped reward.

    The env's ``image_size`` defaults to the checkpoint's, and a language-conditioned checkpoint
    gets :func:`condition_on_instruction` (``instruction``, default the task's first).
    """
    expected_obs, _ = checkpoint_spaces(pretrained_path)
    env_kwargs = {"reward_type": "shaped", **(env_kwargs or {})}
    if isinstance(expected_obs, spaces.Dict) and "image_front" in expected_obs.spaces:
        env_kwargs.setdefault("image_size", max(expected_obs["image_front"].shape))
    venv: VecEnv = make_vec_env(
        env_id, n_envs=n_envs, seed=seed, vec_env_cls=vec_env_cls, env_kwargs=env_kwargs
    )
    if isinstance(expected_obs, spaces.Dict) and LANG_KEY in expected_obs.spaces:
        venv = condition_on_instruction(venv, model=model, instruction=instruction)
    agent = load_for_finetuning(
        pretrained_path, venv, probe_critic, device=device, **ppo_kwargs
    )
    agent.set_random_seed(seed)
    agent.learn(total_timesteps=total_timesteps, callback=callback)
    return agent


__all__ = [
    "InstructionConditionedVecEnv",
    "check_spaces",
    "checkpoint_spaces",
    "condition_on_instruction",
    "finetune",
    "linear_probe_critic",
    "load_for_finetuning",
    "task_instructions",
]
