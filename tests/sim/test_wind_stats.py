"""quadlog.sim.wind_stats: the wind stage's numbers and their identities."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadlog.sim.wind_stats import (
    horizontal_relative_error,
    unsettled_fraction,
    wso_hover_summary,
    wso_time_constants,
)


def test_relative_error_is_zero_for_the_truth_and_scales_with_the_estimate() -> None:
    truth = np.array([[1.5, -0.5, 0.0], [1.4, -0.6, 0.1]])
    assert np.all(horizontal_relative_error(truth, truth) == 0.0)
    for k in (0.0, 0.6, 1.3):  # an estimate k times the truth misses |k - 1| of it
        assert horizontal_relative_error(k * truth, truth) == pytest.approx([abs(k - 1)] * 2)
    # the vertical component is not scored
    off_z = truth + np.array([0.0, 0.0, 5.0])
    assert np.all(horizontal_relative_error(off_z, truth) == 0.0)
    # a horizontal error at right angles: |e| / |truth|
    assert horizontal_relative_error([[1.0, 1.0, 0.0]], [[1.0, 0.0, 0.0]])[0] == 1.0


def test_time_constants_are_one_over_l_times_d() -> None:
    taus = wso_time_constants([0.4, 0.5, 0.4], [0.28, 0.25, 0.0])
    assert taus == [1 / (0.4 * 0.28), 1 / (0.5 * 0.25)]
    assert wso_time_constants([0.4, 0.4, 0.4], [0.28, 0.25, 0.0], axes=(0, 1, 2))[2] is None
    assert wso_time_constants([0.0, 0.4, 0.4], [0.28, 0.25, 0.0]) == [None, 1 / (0.4 * 0.25)]


def test_unsettled_fraction_is_the_slowest_decay_at_the_window_start() -> None:
    taus = [2.0, 8.0]
    frac = unsettled_fraction(taus, duration=30.0)
    assert frac == pytest.approx(math.exp(-25.0 / 8.0))
    # after one slowest time constant, e^-1 of the wind is still missing
    assert unsettled_fraction([None, 4.0], duration=9.0) == pytest.approx(math.exp(-1.0))
    assert unsettled_fraction([None, None], duration=30.0) is None
    assert unsettled_fraction([], duration=30.0) is None
    assert unsettled_fraction([3.0], duration=13.0, window=10.0) == pytest.approx(math.exp(-1.0))


def test_summary_of_hover_runs() -> None:
    est = np.array([[1.0, 0.5, 0.0], [1.2, 0.3, 0.1]])
    tru = np.array([[1.5, 0.0, 0.0], [1.5, 0.0, 0.0]])
    s = wso_hover_summary(est, tru, [0.4, 0.4, 0.4], [0.25, 0.5, 0.0], duration=30.0)
    assert s["estimate_mean_m_s"] == pytest.approx([1.1, 0.4, 0.05])
    assert s["estimate_std_m_s"] == pytest.approx(list(est.std(axis=0, ddof=1)))
    assert s["truth_mean_m_s"] == [1.5, 0.0, 0.0]
    rel = [math.hypot(0.5, 0.5) / 1.5, math.hypot(0.3, 0.3) / 1.5]
    assert s["horizontal_relative_error_mean"] == pytest.approx(sum(rel) / 2)
    assert s["time_constant_s"] == pytest.approx([10.0, 5.0])
    assert s["unsettled_fraction"] == pytest.approx(math.exp(-25.0 / 10.0))
    one = wso_hover_summary(est[:1], tru[:1], [0.4] * 3, [0.25, 0.5, 0.0], duration=30.0)
    assert one["estimate_std_m_s"] is None  # one run: no spread
    # no drag on either horizontal axis: no time constant, no fraction
    none = wso_hover_summary(est, tru, [0.4] * 3, [0.0, 0.0, 0.0], duration=30.0)
    assert none["time_constant_s"] == [None, None] and none["unsettled_fraction"] is None
