"""Language reward wrappers: a frozen vision-language model's score of the agent's frames as reward.

LAMP pretrains an agent on rewards that a frozen VLM gives its camera frames for a sampled
instruction. These wrappers add that to any Gymnasium env with pixels, for any
:class:`~lamp_rewards.models.base.RewardModel`:

- :class:`LanguageRewardWrapper` wraps one env. Frames come from a Dict observation's image key
  (``image_front`` if present, else the only uint8 HxWx3 Box), an image Box observation, or,
  when the observation has no image, ``env.render()`` (the env must use
  ``render_mode="rgb_array"``).
- :class:`VectorLanguageRewardWrapper` wraps a vector env with Dict image observations: one model
  for all sub-envs and one batched image encoding per step.
- :func:`relabel_episode` scores a stored episode in one batched pass (replay-buffer relabelling).

Each reset samples an instruction with a :class:`~lamp_rewards.prompts.PromptSampler` (from the
class names in ``info["objects"]`` when the env reports them) and adds its text embedding to the
observation as ``lang_embedding`` (float32 ``[model.text_dim]``), so the agent knows what it is
rewarded for; the text itself goes in ``info["instruction"]``, keeping observations to numeric
Boxes as Stable-Baselines3 requires. A Dict observation space gains the ``lang_embedding`` key; any
other observation becomes ``Dict(observation=<original>, lang_embedding=...)``.

The per-step reward of step ``t`` (whose new frame is frame ``t``; frame 0 is the reset frame) is
``model.score(features[0..t], context, [t])``, with the features of earlier frames and the
instruction's context cached, so a step costs one image encoding and a small head, and equals
``model.score_episode(frames, instruction)[t]`` of the same frames. A model output that is NaN or
infinite raises :class:`FloatingPointError` rather than reaching the agent.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from os import PathLike
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.utils import RecordConstructorArgs
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper
from gymnasium.vector.utils import batch_space

import lamp_envs
from lamp_rewards.models import load_reward_model
from lamp_rewards.models.base import RewardModel, fast_inference
from lamp_rewards.prompts import DEFAULT_PROMPT_STYLE, PromptSampler
from lamp_rewards.running_stats import RunningMeanStd

REWARD_MODES = ("replace", "add")
LANG_KEY = "lang_embedding"
DEFAULT_IMAGE_KEY = "image_front"
STD_EPS = 1e-8

Prompts = Sequence[str] | str | PathLike | None


# --- input checks -----------------------------------------------------------------------------


def check_reward_mode(reward_mode: str) -> None:
    """``"replace"`` (the reward is the term alone) or ``"add"`` (the env's reward plus it)."""
    if reward_mode not in REWARD_MODES:
        raise ValueError(f"reward_mode must be one of {REWARD_MODES}, got {reward_mode!r}")


def check_finite(values: torch.Tensor | np.ndarray, what: str) -> None:
    """Raise instead of letting a NaN or inf from a model reach the agent or a replay buffer."""
    if isinstance(values, torch.Tensor):
        finite = bool(torch.isfinite(values).all())
    else:
        finite = bool(np.isfinite(values).all())
    if not finite:
        raise FloatingPointError(f"{what} is not finite (contains NaN or inf)")


def instruction_embedding(model: RewardModel, instruction: str) -> np.ndarray:
    """``model``'s text embedding of ``instruction`` as float32 numpy (the ``lang_embedding``
    observation), checked finite."""
    embedding = model.encode_text([instruction])[0]
    check_finite(embedding, f"{model.name}'s text embedding of {instruction!r}")
    return embedding.detach().float().cpu().numpy()


def check_frame(frame: Any, source: str) -> np.ndarray:
    """One uint8 HxWx3 frame, or a clear error naming where it came from."""
    if not isinstance(frame, np.ndarray):
        raise TypeError(f"{source} must be a numpy uint8 [H, W, 3] frame, got {type(frame)}")
    if frame.dtype != np.uint8:
        raise ValueError(f"{source} must be uint8 (0-255), got {frame.dtype}")
    if frame.ndim != 3 or frame.shape[-1] != 3:
        raise ValueError(f"{source} must have shape [H, W, 3], got {frame.shape}")
    return frame


def _as_frames(frames: np.ndarray | Sequence[np.ndarray]) -> np.ndarray:
    """uint8 ``[T, H, W, 3]`` from an array or a list of ``[H, W, 3]`` frames."""
    if not isinstance(frames, np.ndarray):
        if len(frames) == 0:
            raise ValueError("an episode needs at least one frame")
        frames = np.stack([check_frame(f, f"frame {i}") for i, f in enumerate(frames)])
    if frames.ndim != 4 or frames.shape[-1] != 3:
        raise ValueError(f"frames must have shape [T, H, W, 3], got {frames.shape}")
    if frames.dtype != np.uint8:
        raise ValueError(f"frames must be uint8 (0-255), got {frames.dtype}")
    return frames


def _is_image_space(space: spaces.Space) -> bool:
    return (
        isinstance(space, spaces.Box)
        and space.dtype == np.uint8
        and len(space.shape) == 3
        and space.shape[-1] == 3
    )


# --- where frames come from and what the observation becomes ----------------------------------


@dataclass(frozen=True)
class FrameSource:
    """Where an env's frames are: a Dict observation's key, the observation itself, or render()."""

    kind: str  # "key", "observation" or "render"
    key: str | None = None

    @classmethod
    def of(
        cls,
        space: spaces.Space,
        image_key: str | None,
        render_mode: str | None,
        allow_render: bool = True,
    ) -> FrameSource:
        if isinstance(space, spaces.Dict):
            if LANG_KEY in space.spaces:
                raise ValueError(f"the observation already has a {LANG_KEY!r} key")
            if image_key is not None:
                if image_key not in space.spaces:
                    raise KeyError(f"image_key {image_key!r} not in {list(space.spaces)}")
                if not _is_image_space(space[image_key]):
                    raise ValueError(
                        f"observation {image_key!r} must be a uint8 HxWx3 Box, got "
                        f"{space[image_key]}"
                    )
                return cls("key", image_key)
            images = [k for k, s in space.spaces.items() if _is_image_space(s)]
            if DEFAULT_IMAGE_KEY in images:
                return cls("key", DEFAULT_IMAGE_KEY)
            if len(images) == 1:
                return cls("key", images[0])
            if len(images) > 1:
                raise ValueError(f"several image keys {images}: choose one with image_key=")
        elif image_key is not None:
            raise ValueError(f"image_key={image_key!r} needs a Dict observation space, got {space}")
        elif _is_image_space(space):
            return cls("observation")
        if not allow_render:
            raise ValueError(f"the observation space {space} has no uint8 HxWx3 image key")
        if render_mode != "rgb_array":
            raise ValueError(
                f"the observation space {space} has no uint8 HxWx3 image and the env does not "
                f"render frames (render_mode={render_mode!r}): make the env with "
                "render_mode='rgb_array' or give it image observations"
            )
        return cls("render")

    def frame(self, observation: Any, render: Callable[[], Any]) -> np.ndarray:
        if self.kind == "key":
            return check_frame(observation[self.key], f"observation[{self.key!r}]")
        if self.kind == "observation":
            return check_frame(observation, "the observation")
        return check_frame(render(), "env.render()")


def with_lang_space(space: spaces.Space, model: RewardModel) -> spaces.Dict:
    """A Dict space gains ``lang_embedding`` (``model``'s size and bounds); any other is nested
    as ``observation``."""
    bound = model.text_bound
    lang = spaces.Box(-bound, bound, (int(model.text_dim),), np.float32)
    if isinstance(space, spaces.Dict):
        return spaces.Dict({**space.spaces, LANG_KEY: lang})
    return spaces.Dict({"observation": space, LANG_KEY: lang})


def task_prompts(env: gym.Env | VectorEnv, prompts: Prompts) -> Prompts:
    """``prompts``, or on a lamp downstream task given none, the task's own instructions: task
    envs report no ``info["objects"]`` for the paper's prompt styles to describe."""
    spec = getattr(env, "spec", None)
    if prompts is None and spec is not None and spec.id in lamp_envs.TASK_ENV_IDS:
        return lamp_envs.instructions(spec.id)
    return prompts


def _prompt_rng(wrapper_seed: int | None, reset_seed: int) -> np.random.Generator:
    """The instruction stream of an env reset with ``reset_seed``: reproducible per reset seed
    (as Gymnasium's reset determinism asks), and distinct across wrapper seeds."""
    entropy = reset_seed if wrapper_seed is None else [wrapper_seed, reset_seed]
    return np.random.default_rng(entropy)


# --- reward arithmetic and per-episode state (shared by both wrappers) ------------------------


class _RewardShaper:
    """Raw VLM scores -> rewards: optional per-instruction standardisation, then mode and scale.

    Standardisation keeps one :class:`RunningMeanStd` per instruction (VLM scores' offsets and
    spreads differ between instructions), updates it with each new score, then gives
    ``(score - mean) / (std + 1e-8)`` (so an instruction's first score is 0).
    """

    def __init__(self, reward_mode: str, scale: float, standardize: bool):
        check_reward_mode(reward_mode)
        if not math.isfinite(scale):
            raise ValueError(f"scale must be finite, got {scale}")
        self.reward_mode = reward_mode
        self.scale = float(scale)
        self.stats: dict[str, RunningMeanStd] | None = {} if standardize else None

    def __call__(self, env_reward: float, vlm_reward: float, instruction: str) -> float:
        term = vlm_reward
        if self.stats is not None:
            stats = self.stats.setdefault(instruction, RunningMeanStd())
            stats.update(vlm_reward)
            term = float((vlm_reward - stats.mean) / (stats.std + STD_EPS))
        term *= self.scale
        return term if self.reward_mode == "replace" else float(env_reward) + term


class EpisodeScorer:
    """One episode of one env: its instruction, the model's context and text embedding of it
    (computed once), and its frames so far — as features when scored per step, as raw frames
    when scoring is deferred — so memory grows with the episode's length only."""

    def __init__(
        self, model: RewardModel, instruction: str, context_kwargs: Mapping[str, Any]
    ) -> None:
        self.model = model
        self.instruction = instruction
        self.context_kwargs = dict(context_kwargs)
        self.context = model.instruction_context(instruction, **self.context_kwargs)
        self.embedding = instruction_embedding(model, instruction)
        self.length = 0  # frames seen, the reset frame included
        self._features: torch.Tensor | None = None  # [capacity, F]; rows [:length] are used
        self.frames: list[np.ndarray] = []
        self.env_rewards: list[float] = []

    def add_features(self, features: torch.Tensor) -> None:
        """Append one frame's features ``[F]`` (capacity doubles, so appends are amortised O(1))."""
        if self._features is None or self.length == len(self._features):
            grown = torch.empty(
                (max(64, 2 * self.length), features.shape[-1]),
                dtype=features.dtype,
                device=features.device,
            )
            if self._features is not None:
                grown[: self.length] = self._features
            self._features = grown
        self._features[self.length] = features
        self.length += 1

    def add_frame(self, frame: np.ndarray, env_reward: float | None = None) -> None:
        """Keep a raw frame (copied: vector envs may reuse their buffers) for deferred scoring."""
        self.frames.append(np.array(frame, copy=True))
        if env_reward is not None:
            self.env_rewards.append(float(env_reward))
        self.length += 1

    def score_last(self) -> float:
        """The reward of the newest frame given all of the episode's frames so far."""
        with fast_inference(self.model.device, self.model.bf16):
            reward = self.model.score(
                self._features[: self.length], self.context, [self.length - 1]
            )
        check_finite(reward, f"{self.model.name}'s reward")
        return float(reward.float()[0])

    def score_steps(self) -> np.ndarray:
        """Deferred: the rewards ``[T]`` of the episode's steps in one batched pass."""
        rewards = relabel_episode(self.model, self.frames, self.instruction, **self.context_kwargs)
        return rewards[1:]


class LanguageReward:
    """What both wrappers share: the model, prompt sampling, reward shaping, and the per-step
    logic that turns a frame (and its features) into a reward for an episode."""

    def __init__(
        self,
        model: RewardModel | None,
        prompt_style: int | None,
        prompts: Prompts,
        reward_mode: str,
        scale: float,
        standardize: bool,
        per_step: bool,
        objects_key: str,
        context_kwargs: Mapping[str, Any] | None,
    ) -> None:
        if model is None:
            model = load_reward_model()  # the built-in model shipped with the package
        if not isinstance(model, RewardModel):
            raise TypeError(f"model must be a lamp_rewards RewardModel, got {type(model)}")
        self.model = model
        self.shaper = _RewardShaper(reward_mode, scale, standardize)
        self.sampler = PromptSampler(style=prompt_style, prompts=prompts)
        self.per_step = bool(per_step)
        self.objects_key = objects_key
        self.context_kwargs = dict(context_kwargs or {})

    def encode(self, frames: Sequence[np.ndarray]) -> list[torch.Tensor | None]:
        """Per-step: every frame's features in ONE batched forward; deferred: no model work."""
        if not self.per_step or not frames:
            return [None] * len(frames)
        features = self.model.encode_frames(np.stack(frames))
        check_finite(features, f"{self.model.name}'s frame features")
        return list(features)

    def start(
        self,
        objects: Sequence[str] | None,
        rng: np.random.Generator,
        frame: np.ndarray,
        features: torch.Tensor | None,
    ) -> EpisodeScorer:
        """A new episode: a fresh instruction, its context, and the reset frame."""
        instruction = self.sampler.sample(list(objects) if objects is not None else [], rng)
        episode = EpisodeScorer(self.model, instruction, self.context_kwargs)
        self._add(episode, frame, features, None)
        return episode

    def advance(
        self,
        episode: EpisodeScorer,
        frame: np.ndarray,
        features: torch.Tensor | None,
        env_reward: float,
        done: bool,
    ) -> tuple[float, float, dict[str, np.ndarray]]:
        """A step's (reward, raw VLM score, end-of-episode info): scored now when per-step, else
        the env reward and NaN, with the whole episode scored at its end."""
        self._add(episode, frame, features, env_reward)
        if self.per_step:
            vlm = episode.score_last()
            return self.shaper(env_reward, vlm, episode.instruction), vlm, {}
        if not done:
            return float(env_reward), math.nan, {}
        vlm_rewards = episode.score_steps()
        shaped = [
            self.shaper(r, v, episode.instruction)
            for r, v in zip(episode.env_rewards, vlm_rewards.tolist(), strict=True)
        ]
        final = {
            "episode_vlm_rewards": vlm_rewards,
            "episode_rewards": np.asarray(shaped, dtype=np.float32),
        }
        return float(env_reward), math.nan, final

    @staticmethod
    def _add(
        episode: EpisodeScorer,
        frame: np.ndarray,
        features: torch.Tensor | None,
        env_reward: float | None,
    ) -> None:
        if features is not None:
            episode.add_features(features)
        else:
            episode.add_frame(frame, env_reward)


# --- the wrappers ------------------------------------------------------------------------------


class LanguageRewardWrapper(gym.Wrapper, RecordConstructorArgs):
    """Rewards any pixel env with a frozen VLM's score of its frames for a sampled instruction.

    Args:
        env: a Gymnasium env whose frames are a Dict observation's image key, an image Box
            observation, or ``render()`` (``render_mode="rgb_array"``).
        model: the :class:`RewardModel` that scores frames; ``None`` loads the built-in one.
        prompt_style, prompts: passed to :class:`~lamp_rewards.prompts.PromptSampler`, which
            samples each episode's instruction from the objects in ``info[objects_key]``; on a
            lamp downstream task, ``prompts=None`` means the task's own instructions.
        image_key: the Dict observation's image key (default: ``image_front`` if present, else
            the only uint8 HxWx3 Box).
        reward_mode: ``"replace"`` (reward = ``scale * vlm``) or ``"add"`` (env reward +
            ``scale * vlm``).
        scale: the VLM term's factor.
        standardize: standardise the VLM term with a running mean and std per instruction
            (Welford; updated with each score, then applied; an instruction's first score gives
            0) before scaling.
        per_step: score each step as it happens (``info["vlm_reward"]``). ``False`` defers:
            steps return the env reward with ``info["vlm_reward"] = nan``, and the step that ends
            the episode (terminated or truncated) carries ``info["episode_vlm_rewards"]`` (raw
            scores, float32 ``[T]``, one per step) and ``info["episode_rewards"]`` (what the
            per-step mode would have returned) from one batched pass, to relabel a replay buffer.
        objects_key: the ``info`` key with the scene's object class names.
        seed: seeds the instruction sampling (combined with ``reset(seed=...)`` when given).
        context_kwargs: options for ``model.instruction_context`` (model-specific).

    Observations gain ``lang_embedding`` (see the module docs); ``info["instruction"]`` is the
    episode's instruction at every reset and step.
    """

    def __init__(
        self,
        env: gym.Env,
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
        RecordConstructorArgs.__init__(
            self,
            model=model,
            prompt_style=prompt_style,
            prompts=prompts,
            image_key=image_key,
            reward_mode=reward_mode,
            scale=scale,
            standardize=standardize,
            per_step=per_step,
            objects_key=objects_key,
            seed=seed,
            context_kwargs=context_kwargs,
        )
        gym.Wrapper.__init__(self, env)
        self._core = LanguageReward(
            model,
            prompt_style=prompt_style,
            prompts=task_prompts(env, prompts),
            reward_mode=reward_mode,
            scale=scale,
            standardize=standardize,
            per_step=per_step,
            objects_key=objects_key,
            context_kwargs=context_kwargs,
        )
        self._source = FrameSource.of(env.observation_space, image_key, env.render_mode)
        self._dict_obs = isinstance(env.observation_space, spaces.Dict)
        self.observation_space = with_lang_space(env.observation_space, self._core.model)
        self._seed = seed
        self._rng = np.random.default_rng(seed)
        self._episode: EpisodeScorer | None = None

    @property
    def instruction(self) -> str | None:
        """The current episode's instruction (None before the first reset)."""
        return None if self._episode is None else self._episode.instruction

    @property
    def reward_stats(self) -> dict[str, RunningMeanStd] | None:
        """The per-instruction running statistics of ``standardize=True`` (else None)."""
        return self._core.shaper.stats

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        if seed is not None:
            self._rng = _prompt_rng(self._seed, seed)
        frame = self._source.frame(obs, self.env.render)
        (features,) = self._core.encode([frame])
        self._episode = self._core.start(
            info.get(self._core.objects_key), self._rng, frame, features
        )
        return self._observation(obs), {**info, "instruction": self._episode.instruction}

    def step(self, action: Any) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        if self._episode is None:
            raise RuntimeError("call reset() before step()")
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        frame = self._source.frame(obs, self.env.render)
        (features,) = self._core.encode([frame])
        reward, vlm, final = self._core.advance(
            self._episode, frame, features, float(env_reward), bool(terminated or truncated)
        )
        info = {**info, "instruction": self._episode.instruction, "vlm_reward": vlm, **final}
        return self._observation(obs), reward, terminated, truncated, info

    def _observation(self, obs: Any) -> dict[str, Any]:
        embedding = self._episode.embedding.copy()  # a fresh array per step, never shared
        if self._dict_obs:
            return {**obs, LANG_KEY: embedding}
        return {"observation": obs, LANG_KEY: embedding}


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


def relabel_episode(
    model: RewardModel,
    frames: np.ndarray | Sequence[np.ndarray],
    instruction: str,
    **kwargs: Any,
) -> np.ndarray:
    """Rewards ``[T]`` (float32) of a stored episode's uint8 frames ``[T, H, W, 3]`` (an array or
    a list of ``[H, W, 3]`` frames) for ``instruction``, in one batched pass.

    For replay buffers: relabel transitions with a new instruction or a new model without
    re-running the env. ``rewards[t]`` scores frame ``t`` given frames ``0..t``; with frame 0
    the reset frame, ``rewards[1:]`` are the per-step rewards :class:`LanguageRewardWrapper` gave
    (before shaping). ``kwargs`` go to ``model.instruction_context``.
    """
    rewards = model.score_episode(_as_frames(frames), instruction, **kwargs)
    check_finite(rewards, f"{model.name}'s rewards of the episode")
    return rewards


__all__ = [
    "LANG_KEY",
    "REWARD_MODES",
    "EpisodeScorer",
    "FrameSource",
    "LanguageReward",
    "LanguageRewardWrapper",
    "Prompts",
    "VectorLanguageRewardWrapper",
    "check_frame",
    "check_reward_mode",
    "instruction_embedding",
    "relabel_episode",
    "with_lang_space",
]
