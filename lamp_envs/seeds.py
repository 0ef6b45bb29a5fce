"""Where layouts come from: the reset seeds of training, evaluation and held-out episodes, in
one place, so that no evaluation or diagnosis meets a layout a training episode was reset to.

A run's seed ``s`` is one of :data:`RUN_SEEDS` (``0 <= s < MAX_RUN_SEED``; a seed outside is
refused where it is taken, with :func:`check_run_seed`). Its training episodes are reset to:

- MWM: episode ``k`` of the run to :func:`training_episode_seed` ``(s, k) = s *
  EPISODE_SEED_STRIDE + k``;
- the Stable-Baselines3 agents (feature-SAC, PPO): sub-env ``r`` of the training venv is seeded
  ``s + r`` once, and its later episodes draw their layouts from that env's own generator.

Both lie in :data:`TRAINING_SEEDS`. Feature-SAC's optional demonstrations (never part of the
LAMP protocol) come from a one-env venv seeded :func:`demonstration_seed` ``(s)`` once, in
:data:`DEMONSTRATION_SEEDS`, a training range of its own. Every agent evaluates on the same
layouts, episode ``i`` of every evaluation being :func:`evaluation_seed` ``(i) = EVAL_SEED_BASE
+ i`` (:data:`EVALUATION_SEEDS`); the MWM diagnosis replays :data:`HELD_OUT_SEEDS`.

The built-in reward model's demonstrations (:mod:`lamp_rewards.builtin.data`) have their own
two ranges: its training episodes, :func:`reward_data_seed` in
:data:`REWARD_DATA_TRAINING_SEEDS`, and the episodes it is evaluated on,
:func:`reward_data_eval_seed` in :data:`REWARD_DATA_EVALUATION_SEEDS`.

Every evaluation and held-out range is disjoint from every training range and from the others
(``tests/envs/test_seeds.py``).
"""

from __future__ import annotations

import numbers

MAX_RUN_SEED = 1000
RUN_SEEDS = range(MAX_RUN_SEED)

# agents
EPISODE_SEED_STRIDE = 100_000  # MWM: training episodes per run seed
TRAINING_SEEDS = range(MAX_RUN_SEED * EPISODE_SEED_STRIDE)
DEMONSTRATION_SEED_BASE = 1_500_000_000  # feature-SAC's scripted-expert episodes, per run seed
DEMONSTRATION_SEEDS = range(DEMONSTRATION_SEED_BASE, DEMONSTRATION_SEED_BASE + MAX_RUN_SEED)
EVAL_SEED_BASE = 2_000_000_000
HELD_OUT_SEED = 3_000_000_000
EVALUATION_SEEDS = range(EVAL_SEED_BASE, HELD_OUT_SEED)
HELD_OUT_SEEDS = range(HELD_OUT_SEED, HELD_OUT_SEED + 1_000_000_000)

# the built-in reward model's data: env k's block of seeds, expert (kind 0) and random (kind 1)
REWARD_DATA_SEED_STRIDE = 1_000_000  # seeds per run seed of the data
REWARD_DATA_ENV_STRIDE = 10_000  # seeds per env within one run seed's block
REWARD_DATA_KIND_STRIDE = 5_000  # training episodes per (env, kind)
REWARD_DATA_MAX_ENVS = REWARD_DATA_SEED_STRIDE // REWARD_DATA_ENV_STRIDE
REWARD_DATA_TRAINING_SEEDS = range(MAX_RUN_SEED * REWARD_DATA_SEED_STRIDE)
REWARD_DATA_EVAL_SEED_BASE = 1_000_000_000
REWARD_DATA_EVALUATION_SEEDS = range(
    REWARD_DATA_EVAL_SEED_BASE, REWARD_DATA_EVAL_SEED_BASE + REWARD_DATA_SEED_STRIDE
)


def _integer(value: object, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{what} must be an integer, got {value!r}")
    return int(value)


def _index(value: object, stop: int, what: str) -> int:
    value = _integer(value, what)
    if not 0 <= value < stop:
        raise ValueError(f"{what} must be in 0..{stop - 1}, got {value}")
    return value


def check_run_seed(seed: object, what: str = "seed") -> int:
    """``seed`` as an int, or a ValueError where it is not a run seed (``0 <= seed <
    MAX_RUN_SEED``): a larger one would reset training episodes to evaluation layouts."""
    seed = _integer(seed, what)
    if not 0 <= seed < MAX_RUN_SEED:
        raise ValueError(
            f"{what} {seed} is outside 0..{MAX_RUN_SEED - 1}: a run seed past that would train "
            "on the layouts evaluations use (lamp_envs.seeds)"
        )
    return seed


def training_episode_seed(seed: int, episode: int) -> int:
    """The reset seed of a run's ``episode``-th training episode (MWM)."""
    seed = check_run_seed(seed)
    return seed * EPISODE_SEED_STRIDE + _index(episode, EPISODE_SEED_STRIDE, "training episode")


def demonstration_seed(seed: int) -> int:
    """The seed of run ``seed``'s demonstration venv (feature-SAC's optional expert episodes)."""
    return DEMONSTRATION_SEED_BASE + check_run_seed(seed)


def evaluation_seed(index: int) -> int:
    """The reset seed of episode ``index`` of every evaluation (every agent)."""
    return EVAL_SEED_BASE + _index(index, len(EVALUATION_SEEDS), "evaluation episode")


def held_out_seed(index: int) -> int:
    """The reset seed of the ``index``-th held-out episode (the MWM diagnosis)."""
    return HELD_OUT_SEED + _index(index, len(HELD_OUT_SEEDS), "held-out episode")


def reward_data_seed(seed: int, env_index: int, kind: int, index: int) -> int:
    """The reset seed of training episode ``index`` of kind ``kind`` (0 expert, 1 random) of env
    ``env_index`` in the built-in reward model's data of run seed ``seed``."""
    return (
        check_run_seed(seed) * REWARD_DATA_SEED_STRIDE
        + _index(env_index, REWARD_DATA_MAX_ENVS, "env index") * REWARD_DATA_ENV_STRIDE
        + _index(kind, 2, "episode kind") * REWARD_DATA_KIND_STRIDE
        + _index(index, REWARD_DATA_KIND_STRIDE, "episode index")
    )


def reward_data_eval_seed(env_index: int, index: int) -> int:
    """The reset seed of evaluation episode ``index`` of env ``env_index`` of the built-in
    reward model (the same for every run seed)."""
    return (
        REWARD_DATA_EVAL_SEED_BASE
        + _index(env_index, REWARD_DATA_MAX_ENVS, "env index") * REWARD_DATA_ENV_STRIDE
        + _index(index, REWARD_DATA_ENV_STRIDE, "episode index")
    )


__all__ = [
    "DEMONSTRATION_SEEDS",
    "DEMONSTRATION_SEED_BASE",
    "EPISODE_SEED_STRIDE",
    "EVALUATION_SEEDS",
    "EVAL_SEED_BASE",
    "HELD_OUT_SEED",
    "HELD_OUT_SEEDS",
    "MAX_RUN_SEED",
    "REWARD_DATA_EVALUATION_SEEDS",
    "REWARD_DATA_EVAL_SEED_BASE",
    "REWARD_DATA_TRAINING_SEEDS",
    "RUN_SEEDS",
    "TRAINING_SEEDS",
    "check_run_seed",
    "demonstration_seed",
    "evaluation_seed",
    "held_out_seed",
    "reward_data_seed",
    "reward_data_eval_seed",
    "training_episode_seed",
]
