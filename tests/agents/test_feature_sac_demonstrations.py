"""Feature-SAC's optional demonstrations mode: the expert's episodes in a store of their own, a
fixed share of each batch drawn from it, and refused wherever the LAMP protocol runs."""

import json

import numpy as np
import pytest

import lamp_envs
from lamp_agents.experiment.driver import run_experiment
from lamp_agents.experiment.grid import get_preset
from lamp_agents.feature_sac import train
from lamp_agents.feature_sac.config import get_config
from lamp_agents.feature_sac.demonstrations import expert_env, record_expert
from lamp_agents.feature_sac.features import FEATURES_KEY
from lamp_agents.feature_sac.replay import FeatureReplayBuffer
from tests.agents.test_feature_sac_levers import ACTIONS, SPACE, batch_rows, filled_buffer

TASK = "LampPickUpCup-v0"


def test_the_demonstrations_fill_the_last_share_of_each_batch():
    steps = [(1, False)] * 4
    own = filled_buffer([(steps, False)], demo_fraction=0.25)
    demos = FeatureReplayBuffer(16, SPACE, ACTIONS, "cpu")
    for t in range(8):
        demos.add(
            {"features": np.array([[100 + t]], np.float32)},
            {"features": np.array([[101 + t]], np.float32)},
            np.zeros((1, 1), np.float32), np.array([5.0], np.float32),
            np.array([t == 7]), [{"TimeLimit.truncated": t == 7}],
        )  # fmt: skip
    np.random.seed(0)  # noqa: NPY002 (the generator SB3's buffers draw from)
    assert all(r < 4 for r in batch_rows(own, 16))  # no store yet: the agent's own only
    own.use_demonstrations(demos)
    samples = own.sample(16)
    rows = samples.observations["features"].flatten().int().tolist()
    assert all(r < 4 for r in rows[:12]) and all(100 <= r < 108 for r in rows[12:])
    assert samples.rewards.flatten().tolist() == [1.0] * 12 + [5.0] * 4
    assert samples.next_observations["features"].flatten().int().tolist()[12:] == [
        r + 1 for r in rows[12:]
    ]
    assert len(samples.discounts) == len(samples.dones) == len(samples.actions) == 16


def test_the_success_share_is_of_the_whole_batch_beside_demonstrations():
    steps = [(0, False)] * 4
    own = filled_buffer([(steps, False), (steps, True)], success_fraction=0.25, demo_fraction=0.5)
    own.use_demonstrations(filled_buffer([(steps, False)]))
    np.random.seed(2)  # noqa: NPY002
    rows = batch_rows(own, 64)
    assert all(4 <= r <= 7 for r in rows[:16])  # a quarter of 64 from the successful episode


def test_a_store_is_refused_without_a_share_or_when_empty():
    with pytest.raises(ValueError, match="demo_fraction"):
        filled_buffer([], demo_fraction=1.0)
    steps = [(0, False)] * 2
    with pytest.raises(ValueError, match="demo_fraction > 0"):
        filled_buffer([(steps, False)]).use_demonstrations(filled_buffer([(steps, False)]))
    with pytest.raises(ValueError, match="empty"):
        filled_buffer([(steps, False)], demo_fraction=0.5).use_demonstrations(filled_buffer([]))


@pytest.fixture(scope="module")
def demo_config():
    return get_config("tiny", max_episode_steps=150, demo_episodes=1)


@pytest.fixture(scope="module")
def models(demo_config):
    return train.Models(demo_config)


def test_the_experts_episode_is_stored_as_the_agent_would_store_it(demo_config, models):
    venv = train.make_task_venv(TASK, demo_config, models, seed=1_500_000_000, n_envs=1)
    store, made = record_expert(venv, 1, 150)
    # the same expert on the same layout, step by step, for the rewards it should have stored
    replay = train.make_task_venv(TASK, demo_config, models, seed=1_500_000_000, n_envs=1)
    expert = lamp_envs.make_expert(expert_env(replay))
    obs, rewards, done = replay.reset(), [], False
    first = obs[FEATURES_KEY].copy()
    while not done:
        obs, reward, dones, infos = replay.step(np.asarray([expert()], np.float32))
        rewards.append(float(reward[0]))
        done = bool(dones[0])
    replay.close()
    venv.close()
    assert made.episodes == 1 and made.transitions == len(rewards) == store.size()
    assert made.successes == int(infos[0]["is_success"]) == 1  # the expert lifts the cup
    assert np.allclose(store.rewards[: len(rewards), 0], rewards)
    assert np.allclose(store.observations[FEATURES_KEY][0, 0], first[0])
    assert store.dones[len(rewards) - 1, 0] == 1 and not store.dones[: len(rewards) - 1].any()
    assert np.allclose(
        store.next_observations[FEATURES_KEY][len(rewards) - 1, 0],
        infos[0]["terminal_observation"][FEATURES_KEY],
    )


def test_the_expert_still_succeeds_with_action_repeat(models):
    config = get_config("tiny", max_episode_steps=150, action_repeat=2, demo_episodes=1)
    venv = train.make_task_venv(TASK, config, models, seed=1_500_000_001, n_envs=1)
    store, made = record_expert(venv, 1, 75)  # 75 agent steps of 2 env steps
    venv.close()
    assert made.successes == 1 and made.transitions == store.size() == 75


def test_a_run_with_demonstrations_samples_them_and_the_protocol_refuses_them(
    tmp_path, demo_config
):
    config = get_config("tiny", max_episode_steps=40, demo_episodes=1, learning_starts=20)
    result = train.train_from_scratch(
        TASK, tmp_path / "demo", 60, config, eval_every=60, progress=False
    )
    store = result.agent.replay_buffer.demonstrations
    assert store is not None and store.size() == 40  # one whole 40-step expert episode
    assert result.agent.replay_buffer.demo_fraction == 0.5
    recorded = json.loads((tmp_path / "demo" / train.DEMONSTRATIONS_FILE).read_text())
    assert recorded["episodes"] == 1 and recorded["transitions"] == 40
    with pytest.raises(ValueError, match="LAMP protocol"):
        train.pretrain(lamp_envs.PRETRAIN_ENV_ID, tmp_path / "pre", 10, demo_config)
    with pytest.raises(ValueError, match="no demonstrations"):
        run_experiment(get_preset("tiny"), agent_overrides={"demo_episodes": 2},
                       logdir=tmp_path / "grid", workers=0)  # fmt: skip
    assert not (tmp_path / "pre").exists() and not (tmp_path / "grid").exists()


def test_demonstration_fields_are_checked():
    with pytest.raises(ValueError, match="demo_episodes"):
        get_config(demo_episodes=-1)
    with pytest.raises(ValueError, match="demo_fraction"):
        get_config(demo_episodes=5, demo_fraction=1.0)
    with pytest.raises(ValueError, match="sum"):
        get_config(demo_episodes=5, demo_fraction=0.8, success_fraction=0.25)
    assert get_config().sac_kwargs()["replay_buffer_kwargs"]["demo_fraction"] == 0.0
    assert get_config(demo_episodes=3).sac_kwargs()["replay_buffer_kwargs"]["demo_fraction"] == 0.5
