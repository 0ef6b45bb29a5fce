"""lamp_agents.common.video: episode frames from any obs -> action policy, and their GIF."""

import gymnasium as gym
import numpy as np
import pytest
from PIL import Image

import lamp_envs  # noqa: F401  (registers the env ids)
from lamp_agents.common.video import record_episode, save_gif


class Countdown(gym.Env):
    """Terminates after ``length`` steps; frames show the step count, so order is checkable."""

    metadata = {"render_modes": ["rgb_array"]}
    observation_space = gym.spaces.Discrete(100)
    action_space = gym.spaces.Discrete(2)

    def __init__(self, length: int = 3) -> None:
        self.render_mode = "rgb_array"
        self.length = length

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.t, {}

    def step(self, action):
        self.t += 1
        return self.t, 0.0, self.t == self.length, False, {}

    def render(self):
        return np.full((4, 6, 3), self.t, dtype=np.uint8)


def test_record_episode_stops_at_termination_and_feeds_the_policy():
    seen = []
    frames = record_episode(Countdown(3), lambda obs: seen.append(obs) or 0, seed=0)
    assert seen == [0, 1, 2]  # each step's policy gets the latest observation
    assert [int(f[0, 0, 0]) for f in frames] == [0, 1, 2, 3]  # the reset frame, then one a step
    assert len(record_episode(Countdown(10), lambda obs: 0, max_steps=4)) == 5


def test_record_episode_of_a_lamp_env_is_seeded_and_needs_rgb_array():
    env = gym.make(
        "LampReachTarget-v0",
        render_mode="rgb_array",
        render_size=48,
        image_size=36,
        max_episode_steps=4,
    )

    def policy(obs):
        assert set(obs) == {"image_front", "image_wrist", "state"}
        return np.array([1.0, 0.0, -1.0, 1.0])

    frames = record_episode(env, policy, seed=3)
    assert len(frames) == 5 and frames[0].shape == (48, 48, 3) and frames[0].dtype == np.uint8
    assert not np.array_equal(frames[0], frames[-1])  # the arm moved
    again = record_episode(env, policy, seed=3)
    assert all(np.array_equal(a, b) for a, b in zip(frames, again, strict=True))
    env.close()
    with pytest.raises(ValueError, match="rgb_array"):
        record_episode(gym.make("LampReachTarget-v0", image_size=36), policy)


def test_save_gif_writes_every_frame_at_the_given_rate(tmp_path):
    frames = [np.full((8, 10, 3), (40 * i, 255 - 40 * i, 0), dtype=np.uint8) for i in range(5)]
    path = save_gif(frames, tmp_path / "videos" / "episode.gif", fps=20)
    assert path == tmp_path / "videos" / "episode.gif"
    assert sorted(p.name for p in path.parent.iterdir()) == ["episode.gif"]  # no temporary left
    with Image.open(path) as gif:
        assert (gif.format, gif.size, gif.n_frames) == ("GIF", (10, 8), 5)
        assert gif.info["duration"] == 50 and gif.info["loop"] == 0
        gif.seek(4)
        assert tuple(np.asarray(gif.convert("RGB"))[0, 0]) == (160, 95, 0)
    with pytest.raises(ValueError, match="no frames"):
        save_gif([], tmp_path / "empty.gif")
