import numpy as np

from lamp_agents.sb3.terminal import map_terminal_observations, next_observations


def batch():
    obs = {"x": np.array([[0.0], [1.0], [2.0]])}
    dones = np.array([False, True, True])
    infos = [{}, {"terminal_observation": {"x": [10.0]}}, {"terminal_observation": {"x": [20.0]}}]
    return obs, dones, infos


def test_next_observations_take_the_terminal_ones_without_touching_obs():
    obs, dones, infos = batch()
    np.testing.assert_array_equal(next_observations(obs, dones, infos)["x"], [[0], [10], [20]])
    np.testing.assert_array_equal(obs["x"], [[0], [1], [2]])
    boxes = np.array([0.0, 1.0])
    got = next_observations(boxes, np.array([True, False]), [{"terminal_observation": 5.0}, {}])
    np.testing.assert_array_equal(got, [5.0, 1.0])


def test_terminal_observations_are_transformed_in_one_call():
    _, dones, infos = batch()
    calls = []

    def double(indices, terminals):
        calls.append(list(indices))
        return [{"x": 2 * np.asarray(t["x"])} for t in terminals]

    map_terminal_observations(dones, infos, double)
    assert calls == [[1, 2]]
    assert [float(i["terminal_observation"]["x"][0]) for i in infos[1:]] == [20.0, 40.0]
    map_terminal_observations(np.zeros(3, bool), infos, double)
    assert calls == [[1, 2]]
