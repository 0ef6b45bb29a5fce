"""Feature-SAC's replay survives a kill: saved beside model.zip at each evaluation as NumPy
arrays (no pickle), read back whole (n-step and success state included), so a resumed run
updates at once instead of refilling its buffer with random actions."""

import numpy as np
import pytest
from gymnasium import spaces

import lamp_agents.sb3.runs as sb3_runs
from lamp_agents.common.runs import CurveLog, read_curve
from lamp_agents.feature_sac import train
from lamp_agents.feature_sac.config import get_config
from lamp_agents.feature_sac.replay import FeatureReplayBuffer
from lamp_agents.sb3.replay_file import REPLAY_FILE, load_replay, save_replay, saved_step
from lamp_envs import PRETRAIN_ENV_ID
from tests.agents.test_feature_sac_levers import ACTIONS, SPACE, batch, filled_buffer

TASK = "LampReachTarget-v0"


class Killed(BaseException):
    """What the first attempt dies of (a BaseException: nothing catches it on the way)."""


CURVE_WRITE = CurveLog.write


def kill_at_evaluation(monkeypatch, step: int) -> None:
    """The run dies as it writes the evaluation of ``step``, after the earlier evaluations'
    checkpoints; ``monkeypatch.setattr(CurveLog, "write", CURVE_WRITE)`` lets the next
    attempt live."""

    def dying(self, at, scores):
        if at == step:
            raise Killed
        return CURVE_WRITE(self, at, scores)

    monkeypatch.setattr(CurveLog, "write", dying)


def add(buffer, t, reward):
    """One transition of an episode that goes on: observation ``t``, next ``t + 1``."""
    buffer.add(
        {"features": np.array([[t]], np.float32)}, {"features": np.array([[t + 1]], np.float32)},
        np.zeros((1, 1), np.float32), np.array([reward], np.float32), np.array([False]), [{}],
    )  # fmt: skip


def arrays(buffer):
    """Copies of every per-transition array and the buffer's position."""
    copied = {f"obs.{k}": v.copy() for k, v in buffer.observations.items()}
    copied |= {f"next.{k}": v.copy() for k, v in buffer.next_observations.items()}
    names = ("actions", "rewards", "dones", "timeouts", "successful", "episode_start")
    copied |= {name: getattr(buffer, name).copy() for name in names}
    return copied | {"pos": buffer.pos, "full": buffer.full}


def assert_same_but_the_cut(saved, loaded):
    """The loaded buffer is the saved one, but for the episodes in progress ending (truncated)
    at the newest transition and starting afresh at the write position."""
    newest = (saved["pos"] - 1) % len(saved["dones"])
    for name in ("dones", "timeouts"):
        expected = saved[name].copy()
        expected[newest] = 1.0
        np.testing.assert_array_equal(loaded[name], expected, err_msg=name)
    assert (loaded["episode_start"] == saved["pos"]).all()
    for name, value in saved.items():
        if name not in ("dones", "timeouts", "episode_start"):
            np.testing.assert_array_equal(loaded[name], value, err_msg=name)


@pytest.mark.parametrize("size", [32, 8])  # the ring not yet full, and wrapped round
def test_a_saved_replay_loads_back_with_its_success_marks_and_n_step_state(tmp_path, size):
    steps = [(1.0, False)] * 3
    kwargs = {"n_steps": 3, "gamma": 0.5, "success_fraction": 0.5}
    episodes = [(steps, False), (steps, True), ([(1.0, False)] * 2 + [(1.0, True)], True)]
    original = filled_buffer(episodes, size=size, **kwargs)
    for t in (20, 21):  # an episode in progress when the run is killed
        add(original, t, reward=1.0)
    assert original.successful.any()
    path = tmp_path / REPLAY_FILE
    save_replay(original, path, num_timesteps=10)
    assert saved_step(path) == 10
    with np.load(path, allow_pickle=False) as saved:  # only the filled rows are written
        assert len(saved["actions"]) == (size if original.full else original.pos)
    loaded = FeatureReplayBuffer(size, SPACE, ACTIONS, "cpu", **kwargs)
    load_replay(loaded, path)
    assert_same_but_the_cut(arrays(original), arrays(loaded))
    np.random.seed(3)  # noqa: NPY002 (the generator SB3's buffers draw from)
    want = original.sample(16).observations["features"]
    np.random.seed(3)  # noqa: NPY002
    assert (loaded.sample(16).observations["features"] == want).all()  # the success share too
    # The resumed run's first transition is of a new episode: no n-step sum reads into it.
    second_last = (loaded.pos - 2) % size
    add(loaded, 50, reward=100.0)
    samples = batch(loaded, [second_last])
    assert samples.rewards.item() == 1.0 + 0.5 * 1.0 and samples.discounts.item() == 0.25
    assert samples.dones.item() == 0.0  # bootstrapped from its own next observation
    assert samples.next_observations["features"].item() == 22.0


def test_a_replay_that_does_not_fit_the_buffer_is_refused(tmp_path):
    path = tmp_path / REPLAY_FILE
    save_replay(filled_buffer([([(1.0, True)] * 20, False)], size=16), path, num_timesteps=20)
    with pytest.raises(ValueError, match="does not fit this replay buffer"):
        load_replay(FeatureReplayBuffer(8, SPACE, ACTIONS, "cpu"), path)  # 16 rows into 8
    wider = spaces.Dict({"features": spaces.Box(-np.inf, np.inf, (2,), np.float32)})
    with pytest.raises(ValueError, match=r"observations.features is \(16, 1, 1\)"):
        load_replay(FeatureReplayBuffer(16, wider, ACTIONS, "cpu"), path)
    with np.load(path) as saved:
        pickled = {**saved, "actions": np.array([print] * 16, object)}
    np.savez(path, **pickled)
    with pytest.raises(ValueError, match="Object arrays cannot be loaded"):  # never unpickled
        load_replay(FeatureReplayBuffer(16, SPACE, ACTIONS, "cpu"), path)
    path.write_bytes(b"not a zip")
    assert saved_step(path) is None
    with pytest.raises(ValueError, match="not a readable replay file"):
        load_replay(FeatureReplayBuffer(16, SPACE, ACTIONS, "cpu"), path)


def test_a_killed_run_resumes_with_its_replay_and_no_random_refill(tmp_path, monkeypatch):
    config = get_config("tiny", max_episode_steps=10, learning_starts=10)
    logdir, steps, every = tmp_path / "run", 60, 20
    saves, loads = [], []
    save, load = sb3_runs.save_replay, sb3_runs.load_replay

    def saving(buffer, path, num_timesteps):
        saves.append((num_timesteps, arrays(buffer)))
        save(buffer, path, num_timesteps)

    def loading(buffer, path):
        load(buffer, path)
        loads.append(arrays(buffer))

    monkeypatch.setattr(sb3_runs, "save_replay", saving)
    monkeypatch.setattr(sb3_runs, "load_replay", loading)
    kill_at_evaluation(monkeypatch, 2 * every)  # after the first's checkpoint and replay
    with pytest.raises(Killed):
        train.train_from_scratch(TASK, logdir, steps, config, eval_every=every, progress=False)
    assert [step for step, _ in saves] == [every] and saved_step(logdir / REPLAY_FILE) == every
    monkeypatch.setattr(CurveLog, "write", CURVE_WRITE)

    result = train.train_from_scratch(TASK, logdir, steps, config, eval_every=every,
                                      progress=False)  # fmt: skip
    assert len(loads) == 1
    (_, killed), (resumed,) = saves[0], loads
    assert killed["pos"] == every - 1  # the step that saved it is stored after its callback
    assert_same_but_the_cut(killed, resumed)
    agent = result.agent
    assert agent.learning_starts == config.learning_starts  # no refill of random actions
    assert agent._n_updates == steps - every  # one update per resumed step, from the first
    assert [int(row["step"]) for row in read_curve(logdir)] == [20, 40, 60]
    assert saved_step(logdir / REPLAY_FILE) == steps


def test_a_replay_of_another_step_than_the_model_is_refilled(tmp_path, monkeypatch):
    """A kill between model.zip and replay.npz leaves them of two steps: the buffer starts
    empty and is refilled, as for a run saved without its replay."""
    config = get_config("tiny", max_episode_steps=10, learning_starts=10)
    logdir = tmp_path / "run"
    kill_at_evaluation(monkeypatch, 40)
    with pytest.raises(Killed):
        train.train_from_scratch(TASK, logdir, 60, config, eval_every=20, progress=False)
    monkeypatch.undo()
    buffer = FeatureReplayBuffer(16, SPACE, ACTIONS, "cpu")
    save_replay(buffer, logdir / REPLAY_FILE, num_timesteps=7)
    agent = train.train_from_scratch(TASK, logdir, 60, config, eval_every=20,
                                     progress=False).agent  # fmt: skip
    assert agent.learning_starts == config.learning_starts + 20
    assert agent.replay_buffer.pos == 60 - 20


def test_a_resumed_finetuning_does_not_warm_its_critics_up_again(tmp_path, monkeypatch):
    config = get_config("tiny", max_episode_steps=10, learning_starts=10)
    pretrained, logdir, steps, every, warmup = tmp_path / "pre", tmp_path / "run", 60, 20, 7
    train.pretrain(PRETRAIN_ENV_ID, pretrained, 20, config, eval_every=20, progress=False)
    kill_at_evaluation(monkeypatch, 2 * every)
    settings = {"eval_every": every, "progress": False, "critic_warmup": warmup}
    with pytest.raises(Killed):
        train.finetune(TASK, logdir, steps, pretrained, **settings)
    monkeypatch.setattr(CurveLog, "write", CURVE_WRITE)
    agent = train.finetune(TASK, logdir, steps, pretrained, **settings).agent
    assert agent._n_updates == steps - every  # this attempt's: one per step, no second warm-up


def _copied(state):
    """A nested state dict with its tensors cloned (the wrappers' own arrays change on)."""
    if isinstance(state, dict):
        return {key: _copied(value) for key, value in state.items()}
    return state.clone() if hasattr(state, "clone") else state


def _assert_same(a, b, where=""):
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for key in a:
            _assert_same(a[key], b[key], f"{where}.{key}")
    elif hasattr(a, "shape"):
        assert a.shape == b.shape and (a == b).all(), where
    else:
        assert a == b, where


@pytest.mark.parametrize("novelty", ["p2e", "rnd"])
def test_a_killed_pretraining_resumes_with_its_novelty_model(tmp_path, monkeypatch, novelty):
    """The novelty model lives in the env's wrappers, not in model.zip: it is saved beside it
    and loaded back, so new transitions are scored by the model that scored the replay."""
    from lamp_agents.sb3.env_state import ENV_STATE_FILE, stateful_wrappers

    config = get_config("tiny", max_episode_steps=10, learning_starts=10, novelty=novelty)
    logdir, every = tmp_path / "pre", 20
    saved, loaded = {}, []
    save, load = sb3_runs.save_env_state, sb3_runs.load_env_state

    def saving(venv, path, step):
        saved[step] = [_copied(w.state_dict()) for w in stateful_wrappers(venv)]
        save(venv, path, step)

    def loading(venv, path, step):
        assert load(venv, path, step)
        loaded.append((step, [_copied(w.state_dict()) for w in stateful_wrappers(venv)]))

    monkeypatch.setattr(sb3_runs, "save_env_state", saving)
    monkeypatch.setattr(sb3_runs, "load_env_state", loading)
    kill_at_evaluation(monkeypatch, 2 * every)
    with pytest.raises(Killed):
        train.pretrain(PRETRAIN_ENV_ID, logdir, 60, config, eval_every=every, progress=False)
    assert list(saved) == [every] and (logdir / ENV_STATE_FILE).is_file()
    monkeypatch.setattr(CurveLog, "write", CURVE_WRITE)
    train.pretrain(PRETRAIN_ENV_ID, logdir, 60, config, eval_every=every, progress=False)
    ((step, states),) = loaded
    assert step == every and len(states) == 1
    _assert_same(saved[every][0], states[0])
    assert states[0]["steps"] == every  # the wrapper's own count goes on from the checkpoint


def test_an_env_state_of_another_step_is_not_loaded(tmp_path, caplog):
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv, VecEnvWrapper, VecMonitor

    from lamp_agents.sb3.env_state import load_env_state, save_env_state, stateful_wrappers

    class Learns(VecEnvWrapper):
        def __init__(self, venv, value):
            super().__init__(venv)
            self.value = value

        def reset(self):
            return self.venv.reset()

        def step_wait(self):
            return self.venv.step_wait()

        def state_dict(self):
            return {"value": self.value}

        def load_state_dict(self, state):
            self.value = state["value"]

    def chain(value):  # a learning wrapper under a plain one: found through it, once
        return VecMonitor(Learns(DummyVecEnv([lambda: gym.make("CartPole-v1")]), value))

    path = tmp_path / "env_state.pt"
    save_env_state(chain(3), path, step=20)
    assert len(stateful_wrappers(chain(0))) == 1
    resumed = chain(0)
    assert load_env_state(resumed, path, step=20) and stateful_wrappers(resumed)[0].value == 3
    other = chain(0)
    assert not load_env_state(other, path, step=40) and stateful_wrappers(other)[0].value == 0
    assert "restart untrained" in caplog.text
    save_env_state(DummyVecEnv([lambda: gym.make("CartPole-v1")]), tmp_path / "none.pt", step=1)
    assert not (tmp_path / "none.pt").exists()  # nothing learns: no file
