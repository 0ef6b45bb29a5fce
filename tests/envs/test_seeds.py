"""lamp_envs.seeds: training, evaluation and held-out layouts cannot meet, for every run seed
allowed; a seed outside the range is refused where it is taken."""

from __future__ import annotations

import itertools

import pytest

from lamp_envs import seeds
from lamp_envs.seeds import (
    DEMONSTRATION_SEEDS,
    EPISODE_SEED_STRIDE,
    EVALUATION_SEEDS,
    HELD_OUT_SEEDS,
    MAX_RUN_SEED,
    REWARD_DATA_EVALUATION_SEEDS,
    REWARD_DATA_TRAINING_SEEDS,
    RUN_SEEDS,
    TRAINING_SEEDS,
)

TRAINING = {
    "agents' training": TRAINING_SEEDS,
    "reward data's training": REWARD_DATA_TRAINING_SEEDS,
    "feature-SAC's demonstrations": DEMONSTRATION_SEEDS,
}
EVALUATION = {
    "agents' evaluation": EVALUATION_SEEDS,
    "MWM diagnosis's held-out": HELD_OUT_SEEDS,
    "reward model's evaluation": REWARD_DATA_EVALUATION_SEEDS,
}


def _disjoint(a: range, b: range) -> bool:
    return a.stop <= b.start or b.stop <= a.start


@pytest.mark.parametrize("name", list(EVALUATION))
def test_every_evaluation_range_is_disjoint_from_every_training_range(name):
    for training, seeds_range in TRAINING.items():
        assert _disjoint(EVALUATION[name], seeds_range), f"{name} meets {training}"


def test_the_evaluation_and_held_out_ranges_are_disjoint():
    for (a, one), (b, other) in itertools.combinations(EVALUATION.items(), 2):
        assert _disjoint(one, other), f"{a} meets {b}"


def test_the_seed_functions_stay_in_their_ranges_at_their_extremes():
    last_seed = MAX_RUN_SEED - 1
    assert seeds.training_episode_seed(0, 0) == 0
    assert seeds.training_episode_seed(last_seed, EPISODE_SEED_STRIDE - 1) == TRAINING_SEEDS[-1]
    # SB3 agents: sub-env r of the training venv is seeded seed + r once
    assert last_seed + 10_000 in TRAINING_SEEDS
    assert seeds.evaluation_seed(0) == EVALUATION_SEEDS[0] == seeds.EVAL_SEED_BASE
    assert seeds.demonstration_seed(0) == DEMONSTRATION_SEEDS[0]
    assert seeds.demonstration_seed(last_seed) == DEMONSTRATION_SEEDS[-1]
    assert seeds.held_out_seed(0) == HELD_OUT_SEEDS[0] == seeds.HELD_OUT_SEED
    assert seeds.reward_data_seed(0, 0, 0, 0) == REWARD_DATA_TRAINING_SEEDS[0]
    top = seeds.reward_data_seed(
        last_seed, seeds.REWARD_DATA_MAX_ENVS - 1, 1, seeds.REWARD_DATA_KIND_STRIDE - 1
    )
    assert top == REWARD_DATA_TRAINING_SEEDS[-1]
    assert seeds.reward_data_eval_seed(0, 0) == REWARD_DATA_EVALUATION_SEEDS[0]
    top = seeds.reward_data_eval_seed(
        seeds.REWARD_DATA_MAX_ENVS - 1, seeds.REWARD_DATA_ENV_STRIDE - 1
    )
    assert top == REWARD_DATA_EVALUATION_SEEDS[-1]


def test_distinct_arguments_give_distinct_training_seeds():
    episodes = {seeds.training_episode_seed(s, k) for s in (0, 1, 998, 999) for k in (0, 1, 99_999)}
    assert len(episodes) == 12
    data = {seeds.reward_data_seed(s, e, kind, i)
            for s in (0, 999) for e in (0, 8) for kind in (0, 1) for i in (0, 4_999)}  # fmt: skip
    assert len(data) == 16


@pytest.mark.parametrize("seed", [-1, MAX_RUN_SEED, 20_000, 1.5, True, "3"])
def test_a_seed_outside_the_run_seeds_is_refused(seed):
    with pytest.raises(ValueError, match="seed"):
        seeds.check_run_seed(seed)
    with pytest.raises(ValueError, match="seed"):
        seeds.training_episode_seed(seed, 0)
    with pytest.raises(ValueError, match="seed"):
        seeds.reward_data_seed(seed, 0, 0, 0)
    with pytest.raises(ValueError, match="seed"):
        seeds.demonstration_seed(seed)


def test_indices_past_their_block_are_refused():
    with pytest.raises(ValueError, match="training episode"):
        seeds.training_episode_seed(0, EPISODE_SEED_STRIDE)
    with pytest.raises(ValueError, match="episode index"):
        seeds.reward_data_seed(0, 0, 0, seeds.REWARD_DATA_KIND_STRIDE)
    with pytest.raises(ValueError, match="episode kind"):
        seeds.reward_data_seed(0, 0, 2, 0)
    with pytest.raises(ValueError, match="evaluation episode"):
        seeds.evaluation_seed(-1)


def test_run_seeds_are_refused_where_they_are_taken(tmp_path, capsys):
    from lamp_agents.cli import main
    from lamp_agents.experiment import make_grid
    from lamp_rewards.builtin.data import generate

    assert RUN_SEEDS[-1] == MAX_RUN_SEED - 1
    with pytest.raises(SystemExit):
        main(["train", "--env", "LampReachTarget-v0", "--seed", str(MAX_RUN_SEED),
              "--logdir", str(tmp_path / "run")])  # fmt: skip
    assert f"seed {MAX_RUN_SEED} is outside 0..{MAX_RUN_SEED - 1}" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["experiment", "--preset", "tiny", "--seeds", "0", "5000",
              "--logdir", str(tmp_path / "grid")])  # fmt: skip
    assert "seed 5000 is outside" in capsys.readouterr().err
    with pytest.raises(ValueError, match="seed 1000 is outside"):
        make_grid(["scratch"], ["LampReachTarget-v0"], [0, 1000])
    with pytest.raises(ValueError, match="seed 1000 is outside"):
        generate(tmp_path / "data", seed=1000, env_ids=("LampReachTarget-v0",), progress=False)
    assert not list(tmp_path.iterdir())  # refused before anything was written
