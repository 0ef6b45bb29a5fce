"""The experiment figures' bands (bootstrap 95% intervals of the mean over seeds) and the arm
scores' rows."""

from __future__ import annotations

import numpy as np

from lamp_agents.experiment.plots import BAND, _by_step, _pyplot, bootstrap_band, draw_arm_scores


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


def test_arm_scores_draw_each_arms_interval_iqm_and_runs_in_arm_order():
    """The paper's arms first (scratch above lamp), an ablation variant after them; each row's
    bar spans the summary's interval, its tick is the IQM and its dots are the runs' AUCs."""
    arms = {
        "lamp@alpha0.5": {"iqm_success_auc": 0.3, "ci95": [0.2, 0.4]},
        "lamp": {"iqm_success_auc": 0.5, "ci95": [0.1, 0.6]},
        "scratch": {"iqm_success_auc": 0.25, "ci95": [0.125, 0.275]},
    }
    runs = [
        {"arm": a, "success_auc": v}
        for a, vs in [("scratch", [0.1, 0.3]), ("lamp", [0.5]), ("lamp@alpha0.5", [0.2, 0.4])]
        for v in vs
    ]
    fig, ax = _pyplot().subplots()
    draw_arm_scores(ax, {"arms": arms, "runs": runs})
    assert [t.get_text() for t in ax.get_yticklabels()] == ["scratch", "lamp", "lamp@alpha0.5"]
    bar, tick, dots = ax.lines[:3]  # the scratch row
    assert list(bar.get_xdata()) == [0.125, 0.275] and list(bar.get_ydata()) == [0, 0]
    assert list(tick.get_xdata()) == [0.25]
    assert list(dots.get_xdata()) == [0.1, 0.3]
    assert list(ax.lines[6].get_xdata()) == [0.2, 0.4] and list(ax.lines[6].get_ydata()) == [2, 2]
    assert ax.texts[1].get_text() == "0.50 [0.10, 0.60]"
