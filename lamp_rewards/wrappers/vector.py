"""The language reward on a vector env: :class:`VectorLanguageRewardWrapper`, one model and
one batched image encoding per step for all sub-envs."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper
from gymnasium.vector.utils import batch_space

from lamp_rewards.models.base import RewardModel
from lamp_rewards.prompts import DEFAULT_PROMPT_STYLE
from lamp_rewards.running_stats import RunningMeanStd
from lamp_rewards.wrappers.inputs import (
    LANG_KEY,
    FrameSource,
    Prompts,
    _prompt_rng,
    check_frame,
    task_prompts,
    with_lang_space,
)
from lamp_rewards.wrappers.scoring import EpisodeScorer, LanguageReward


def _vector_info(infos: Mapping[str, Any], key: str, index: int) -> Any:
    """Sub-env ``index``'s entry of a vector env's batched ``infos`` (None where it has none)."""
    if key not in infos:
        return None
    mask = infos.get(f"_{key}")
    return infos[key][index] if mask is None or mask[index] else None


class VectorLanguageRewardWrapper(VectorWrapper):
    """:class:`LanguageRewardWrapper` for a vector env with Dict image observations.

    One model serves all sub-envs: each step encodes every sub-env's new frame in one batched
    forward; each sub-env has its own instruction, context and feature history. Gymnasium 1.x
    autoreset modes are handled:

    - ``NEXT_STEP`` (default): the step after a sub-env's episode ended returns its reset
      observation and reward 0; that step starts its new episode (fresh instruction, history
      from the reset frame) and gives reward 0 with ``vlm_reward`` NaN.
    - ``SAME_STEP``: the ending step's reward scores ``info["final_obs"]``'s frame for the old
      episode, while the returned reset observation starts the new one (so ``instruction`` and
      ``lang_embedding`` are already the new episode's).
    - ``DISABLED``: episodes restart on ``reset(options={"reset_mask": ...})``.

    ``infos`` gain ``instruction`` (object array of str) and ``vlm_reward`` (float32 ``[n]``),
    with Gymnasium's ``_key`` masks; deferred scoring (``per_step=False``) adds
    ``episode_vlm_rewards`` / ``episode_rewards`` (object arrays, set where an episode ended).
    Observations gain ``lang_embedding`` ``[n_envs, model.text_dim]``. The arguments are
    :class:`LanguageRewardWrapper`'s; ``seed`` seeds the sub-envs' instruction streams.
    """

    def __init__(
        self,
        envs: VectorEnv,
        model: RewardModel | None = None,
        prompt_style: int | None = DEFAULT_PROMPT_STYLE,
        prompts: Prompts = None,
        image_key: str | None = None,
        reward_mode: str = "replace",
        scale: float = 1.0,
        standardize: bool = False,
        per_step: bool = True,
        objects_key: str = "objects",
        seed: int | None = None,
        context_kwargs: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__(envs)
        self._core = LanguageReward(
            model,
            prompt_style=prompt_style,
            prompts=task_prompts(envs, prompts),
            reward_mode=reward_mode,
            scale=scale,
            standardize=standardize,
            per_step=per_step,
            objects_key=objects_key,
            context_kwargs=context_kwargs,
        )
        single = envs.single_observation_space
        if not isinstance(single, spaces.Dict):
            raise ValueError(
                f"VectorLanguageRewardWrapper needs Dict observations with an image key, got "
                f"{single}; wrap each sub-env in LanguageRewardWrapper instead"
            )
        self._source = FrameSource.of(single, image_key, render_mode=None, allow_render=False)
        try:
            self._autoreset = AutoresetMode(
                envs.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
            )
        except ValueError as error:
            raise ValueError(
                f"unsupported autoreset mode {envs.metadata.get('autoreset_mode')!r}; "
                f"supported: {[m.value for m in AutoresetMode]}"
            ) from error
        self.single_observation_space = with_lang_space(single, self._core.model)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._seed = seed
        streams = np.random.SeedSequence(seed).spawn(self.num_envs)
        self._rngs = [np.random.default_rng(stream) for stream in streams]
        self._episodes: list[EpisodeScorer | None] = [None] * self.num_envs
        self._needs_reset = np.zeros(self.num_envs, dtype=bool)

    @property
    def instructions(self) -> list[str | None]:
        """Each sub-env's current instruction."""
        return [None if e is None else e.instruction for e in self._episodes]

    @property
    def reward_stats(self) -> dict[str, RunningMeanStd] | None:
        """The per-instruction running statistics of ``standardize=True`` (else None)."""
        return self._core.shaper.stats

    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        mask = None if options is None else options.get("reset_mask")  # the env pops it
        obs, infos = self.env.reset(seed=seed, options=options)
        if seed is not None:
            seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else seed
            for i, sub_seed in enumerate(seeds):
                if sub_seed is not None:
                    self._rngs[i] = _prompt_rng(self._seed, sub_seed)
        indices = range(self.num_envs) if mask is None else np.flatnonzero(mask).tolist()
        frames = [self._frame(obs, i) for i in indices]
        for i, frame, features in zip(indices, frames, self._core.encode(frames), strict=True):
            self._start(i, infos, frame, features)
            self._needs_reset[i] = False
        return self._observation(obs), self._infos(infos, np.full(self.num_envs, np.nan))

    def step(
        self, actions: Any
    ) -> tuple[dict[str, Any], np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if any(e is None for e in self._episodes):
            raise RuntimeError("call reset() before step()")
        obs, env_rewards, terminations, truncations, infos = self.env.step(actions)
        dones = np.logical_or(terminations, truncations)
        n = self.num_envs
        if self._autoreset == AutoresetMode.NEXT_STEP:
            starting = self._needs_reset.copy()
            continuing = ~starting
            self._needs_reset = dones.copy()
        elif self._autoreset == AutoresetMode.SAME_STEP:
            starting, continuing = dones, np.ones(n, dtype=bool)
        else:
            starting, continuing = np.zeros(n, dtype=bool), np.ones(n, dtype=bool)
        go_on, new = np.flatnonzero(continuing).tolist(), np.flatnonzero(starting).tolist()
        frames = [self._continuing_frame(obs, infos, i, dones[i]) for i in go_on]
        frames += [self._frame(obs, i) for i in new]
        features = self._core.encode(frames)  # one batched forward for every sub-env

        rewards = np.array(env_rewards, dtype=np.float64)
        vlm = np.full(n, np.nan)
        finals: dict[str, np.ndarray] = {}
        for k, i in enumerate(go_on):
            rewards[i], vlm[i], final = self._core.advance(
                self._episodes[i], frames[k], features[k], float(env_rewards[i]), bool(dones[i])
            )
            for key, value in final.items():
                finals.setdefault(key, np.full(n, None, dtype=object))[i] = value
        for k, i in enumerate(new, start=len(go_on)):
            self._start(i, infos, frames[k], features[k])
        infos = self._infos(infos, vlm)
        for key, values in finals.items():
            infos[key], infos[f"_{key}"] = values, np.array([v is not None for v in values])
        return self._observation(obs), rewards, terminations, truncations, infos

    # --- helpers ----------------------------------------------------------------------------

    def _frame(self, obs: Mapping[str, np.ndarray], index: int) -> np.ndarray:
        return check_frame(obs[self._source.key][index], f"observation[{self._source.key!r}]")

    def _continuing_frame(
        self, obs: Mapping[str, np.ndarray], infos: Mapping[str, Any], index: int, done: bool
    ) -> np.ndarray:
        """The frame that ends this step of the running episode (SAME_STEP: the final obs's)."""
        if done and self._autoreset == AutoresetMode.SAME_STEP:
            final = _vector_info(infos, "final_obs", index)
            if final is None:
                raise KeyError("SAME_STEP autoreset but infos has no 'final_obs' of a done env")
            return check_frame(final[self._source.key], f"final_obs[{self._source.key!r}]")
        return self._frame(obs, index)

    def _start(
        self,
        index: int,
        infos: Mapping[str, Any],
        frame: np.ndarray,
        features: torch.Tensor | None,
    ) -> None:
        objects = _vector_info(infos, self._core.objects_key, index)
        self._episodes[index] = self._core.start(objects, self._rngs[index], frame, features)

    def _observation(self, obs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {**obs, LANG_KEY: np.stack([e.embedding for e in self._episodes])}

    def _infos(self, infos: dict[str, Any], vlm: np.ndarray) -> dict[str, Any]:
        everyone = np.ones(self.num_envs, dtype=bool)
        return {
            **infos,
            "instruction": np.array(self.instructions, dtype=object),
            "_instruction": everyone,
            "vlm_reward": vlm.astype(np.float32),
            "_vlm_reward": everyone.copy(),
        }
