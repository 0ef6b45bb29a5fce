"""LAMP's language reward for SB3 vector envs: one frozen VLM shared by every sub-env.

:class:`LanguageRewardVecWrapper` is the SB3 counterpart of
:class:`lamp_rewards.wrappers.VectorLanguageRewardWrapper` and reuses its per-episode machinery
(prompt sampling, cached frame features, scoring, reward shaping), so the reward of a step is
exactly what the Gymnasium wrappers give for the same frames and instruction.

SB3 VecEnvs auto-reset in the same step: where ``dones[i]``, ``infos[i]["terminal_observation"]``
is the episode's last observation and the returned observation is the next episode's first. So a
step's batch holds, for every sub-env, the frame that ends its transition (the terminal one where
done) plus, for each finished sub-env, the new episode's first frame; they are encoded in ONE
``model.encode_frames`` call.

Where the scene's object names come from: SB3's ``reset()`` returns no infos, but the base
``DummyVecEnv`` / ``SubprocVecEnv`` keep every sub-env's latest reset info in ``reset_infos``
(set by ``reset()`` and by each auto-reset). The wrapper reads them from the innermost VecEnv
(wrappers like ``VecMonitor`` in between have their own, empty ``reset_infos``), so it works under
any stack of VecEnvWrappers. An env that reports no ``objects`` gets an empty list (fine for user
``prompts``; the paper's prompt styles need objects and raise a clear error).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from lamp_agents.sb3.terminal import TERMINAL_KEY, map_terminal_observations
from lamp_rewards import (
    DEFAULT_PROMPT_STYLE,
    EpisodeScorer,
    FrameSource,
    LanguageReward,
    Prompts,
    RewardModel,
    check_frame,
    with_lang,
    with_lang_space,
)


def base_vec_env(venv: VecEnv) -> VecEnv:
    """The innermost VecEnv under a stack of VecEnvWrappers (the one that owns the sub-envs)."""
    while isinstance(venv, VecEnvWrapper):
        venv = venv.venv
    return venv


class LanguageRewardVecWrapper(VecEnvWrapper):
    """Rewards an SB3 VecEnv's frames with a frozen VLM's score for a sampled instruction.

    Args:
        venv: an SB3 VecEnv with a uint8 HxWx3 image (a Dict's ``image_key``, or an image Box).
        model: the :class:`RewardModel`; ``None`` loads the built-in one (offline).
        prompt_style, prompts: what :class:`~lamp_rewards.prompts.PromptSampler` samples each
            sub-env episode's instruction from (objects from the reset info's ``objects_key``).
        reward_mode, scale, standardize, per_step, context_kwargs: as in
            :class:`lamp_rewards.LanguageRewardWrapper` (``"replace"``: ``scale * vlm``;
            ``"add"``: ``r_env + scale * vlm``).
        seed: seeds the sub-envs' instruction streams (one independent stream each).

    Observations gain ``lang_embedding`` (float32 ``[n_envs, text_dim]``, the instruction's text
    embedding). ``infos[i]`` gain ``instruction`` (the instruction the step was rewarded for:
    where done, the episode that just ended) and ``vlm_reward`` (the raw score; NaN when
    deferred); ``reset_infos[i]["instruction"]`` is each sub-env's current instruction.
    """

    def __init__(
        self,
        venv: VecEnv,
        model: RewardModel | None = None,
        prompt_style: int | None = DEFAULT_PROMPT_STYLE,
        prompts: Prompts = None,
        image_key: str = "image_front",
        objects_key: str = "objects",
        reward_mode: str = "replace",
        scale: float = 1.0,
        standardize: bool = False,
        per_step: bool = True,
        seed: int | None = None,
        context_kwargs: Mapping[str, Any] | None = None,
    ) -> None:
        self._core = LanguageReward(
            model,
            prompt_style=prompt_style,
            prompts=prompts,
            reward_mode=reward_mode,
            scale=scale,
            standardize=standardize,
            per_step=per_step,
            objects_key=objects_key,
            context_kwargs=context_kwargs,
        )
        space = venv.observation_space
        key = image_key if isinstance(space, spaces.Dict) else None
        self._source = FrameSource.of(space, key, render_mode=None, allow_render=False)
        self._dict_obs = isinstance(space, spaces.Dict)
        super().__init__(venv, observation_space=with_lang_space(space, self._core.model))
        streams = np.random.SeedSequence(seed).spawn(self.num_envs)
        self._rngs = [np.random.default_rng(stream) for stream in streams]
        self._episodes: list[EpisodeScorer | None] = [None] * self.num_envs

    @property
    def model(self) -> RewardModel:
        return self._core.model

    @property
    def instructions(self) -> list[str | None]:
        """Each sub-env's current instruction (None before the first reset)."""
        return [None if e is None else e.instruction for e in self._episodes]

    # --- the VecEnv API ---------------------------------------------------------------------

    def reset(self) -> VecEnvObs:
        obs = self.venv.reset()
        frames = [self._frame(obs, i) for i in range(self.num_envs)]
        for i, features in enumerate(self._core.encode(frames)):
            self._start(i, frames[i], features)
        return self._observation(obs)

    def step_wait(self) -> VecEnvStepReturn:
        if any(e is None for e in self._episodes):
            raise RuntimeError("call reset() before step()")
        obs, env_rewards, dones, infos = self.venv.step_wait()
        ended = np.flatnonzero(dones).tolist()
        # Every sub-env's transition-ending frame, then the finished ones' new first frames.
        frames = [self._last_frame(obs, infos[i], bool(dones[i]), i) for i in range(self.num_envs)]
        frames += [self._frame(obs, i) for i in ended]
        features = self._core.encode(frames)  # one batched forward for all sub-envs

        rewards = np.asarray(env_rewards, dtype=np.float32).copy()
        for i, episode in enumerate(self._episodes):
            reward, vlm, final = self._core.advance(
                episode, frames[i], features[i], float(env_rewards[i]), bool(dones[i])
            )
            rewards[i] = reward
            infos[i].update(instruction=episode.instruction, vlm_reward=vlm, **final)
        # The ended episodes' embeddings go with their terminal observations.
        map_terminal_observations(dones, infos, self._embed_terminals)
        for k, i in enumerate(ended, start=self.num_envs):
            self._start(i, frames[k], features[k])
        return self._observation(obs), rewards, dones, infos

    # --- helpers ----------------------------------------------------------------------------

    def _start(self, index: int, frame: np.ndarray, features: Any) -> None:
        """A new episode of sub-env ``index``, its objects read from the base reset info."""
        reset_info = dict(base_vec_env(self.venv).reset_infos[index] or {})
        objects: Sequence[str] | None = reset_info.get(self._core.objects_key)
        episode = self._core.start(objects, self._rngs[index], frame, features)
        self._episodes[index] = episode
        self.reset_infos[index] = {**reset_info, "instruction": episode.instruction}

    def _frame(self, obs: Any, index: int) -> np.ndarray:
        if self._source.kind == "key":
            return check_frame(obs[self._source.key][index], f"obs[{self._source.key!r}]")
        return check_frame(obs[index], "the observation")

    def _last_frame(self, obs: Any, info: dict[str, Any], done: bool, index: int) -> np.ndarray:
        if not done:
            return self._frame(obs, index)
        terminal = info[TERMINAL_KEY]
        if self._source.kind == "key":
            terminal = terminal[self._source.key]
        return check_frame(terminal, TERMINAL_KEY)

    def _with_embedding(self, obs: Any, embedding: np.ndarray) -> dict[str, Any]:
        """One observation (or a batch, with ``embedding`` ``[n, D]``) with its embedding."""
        return with_lang(obs, embedding, self._dict_obs)

    def _embed_terminals(self, indices: np.ndarray, terminals: list[Any]) -> list[dict]:
        return [
            self._with_embedding(terminal, self._episodes[i].embedding.copy())
            for i, terminal in zip(indices, terminals, strict=True)
        ]

    def _observation(self, obs: Any) -> dict[str, Any]:
        return self._with_embedding(obs, np.stack([e.embedding for e in self._episodes]))


__all__ = ["LanguageRewardVecWrapper", "base_vec_env"]
