"""The experiment figures' bands: bootstrap 95% intervals of the mean over seeds."""

from __future__ import annotations

import numpy as np

from lamp_agents.experiment.plots import BAND, _by_step, bootstrap_band


def test_bootstrap_band_brackets_the_mean_inside_the_values_range():
    mean, low, high = bootstrap_band([0.0, 1.0, 1.0])
    assert mean == 2 / 3 and 0.0 <= low < mean < high <= 1.0
    assert bootstrap_band([0.0, 1.0, 1.0]) == (mean, low, high)  # seeded: the same band again
    assert bootstrap_band([0.4, 0.4]) == (0.4, 0.4, 0.4)


def test_success_bands_over_seeds_stay_in_the_unit_interval():
    curves = {("lamp", "T", s): [(10, v, -5.0 * s), (20, 1.0, 0.0)] for s, v in enumerate([0, 1])}
    steps, mean, low, high = _by_step(curves, "lamp", "T", metric=1)
    assert list(steps) == [10, 20] and np.allclose(mean, [0.5, 1.0])
    assert np.all(low >= 0.0) and np.all(high <= 1.0) and high[1] == low[1] == 1.0
    assert "bootstrap 95%" in BAND  # the legend names the interval
