import numpy as np
import pytest
import torch

from lamp_rewards import RunningMeanStd


def test_one_sample_at_a_time_is_welford():
    values = np.random.default_rng(0).normal(3.0, 2.0, 1000)
    stats = RunningMeanStd()
    for value in values:
        stats.update(float(value))
    assert stats.count == 1000
    assert stats.mean == pytest.approx(values.mean(), rel=1e-12)
    assert stats.std == pytest.approx(values.std(), rel=1e-12)


def test_batches_of_any_split_give_the_whole_streams_statistics():
    data = np.random.default_rng(1).normal(1.0, 3.0, (150, 2))
    stats = RunningMeanStd((2,))
    for batch in np.split(data, [7, 8, 60, 149]):
        stats.update(torch.from_numpy(batch))  # tensors are accepted too
    np.testing.assert_allclose(stats.mean, data.mean(0), rtol=1e-12)
    np.testing.assert_allclose(stats.var, data.var(0), rtol=1e-12)


def test_before_any_sample_dividing_by_std_is_a_no_op():
    stats = RunningMeanStd((3,))
    stats.update(np.zeros((0, 3)))
    assert stats.count == 0
    np.testing.assert_array_equal(stats.std, np.ones(3))


def test_state_round_trips_through_a_weights_only_checkpoint(tmp_path):
    stats = RunningMeanStd((2,))
    stats.update(np.arange(10.0).reshape(5, 2))
    torch.save(stats.state_dict(), tmp_path / "stats.pt")
    loaded = RunningMeanStd((2,))
    loaded.load_state_dict(torch.load(tmp_path / "stats.pt", weights_only=True))
    np.testing.assert_array_equal(loaded.mean, stats.mean)
    np.testing.assert_array_equal(loaded.var, stats.var)
    assert loaded.count == 5
    with pytest.raises(ValueError, match="shape"):
        RunningMeanStd((3,)).load_state_dict(stats.state_dict())


def test_a_prior_count_weighs_mean_zero_variance_one():
    stats = RunningMeanStd(prior_count=1.0)
    stats.update(np.array([3.0]))  # as if two samples: the prior's 0 (variance 1) and 3
    assert stats.mean == pytest.approx(1.5)
    assert stats.var == pytest.approx((1.0 + 0.0) / 2 + 1.5**2)
    with pytest.raises(ValueError, match="prior_count"):
        RunningMeanStd(prior_count=-1.0)
