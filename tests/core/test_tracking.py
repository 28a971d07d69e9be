"""Eq. (28) in one place: the metric on known errors, its window convention (seconds from the
first sample) and its three callers giving the one figure."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadlog.core.tracking import metric_window, tracking_rmse
from quadlog.model.flightlog import FlightLog
from quadlog.replay import gains_from_vehicle, replay, what_if
from quadlog.report.rmse import log_rmse
from quadlog.sim import load_scenario, rmse, simulate


def test_the_rms_of_the_error_norm_on_known_errors() -> None:
    t = np.array([0.0, 0.1, 0.2, 0.3])
    p_d = np.zeros((4, 3))
    p = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 0.0], [1.0, 2.0, 2.0], [0.0, 0.0, -2.0]])
    # squared norms 25, 0, 9, 4: mean 9.5
    assert tracking_rmse(t, p, p_d) == math.sqrt(9.5)
    assert tracking_rmse(t, p, p_d, 0.15) == math.sqrt(6.5)  # the last two samples
    assert tracking_rmse(t, p_d, p) == math.sqrt(9.5)  # the sign of the error is immaterial
    assert tracking_rmse(t, p, p_d, 0.31) is None  # an empty window is the caller's to name


def test_the_window_counts_from_the_first_sample() -> None:
    t = np.array([10.0, 10.5, 11.0, 11.5])
    assert metric_window(t, 1.0).tolist() == [False, False, True, True]
    assert metric_window(t, 0.0).all()
    assert metric_window(np.zeros(0), 0.0).shape == (0,)
    rng = np.random.default_rng(3)
    p, p_d = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
    shifted = tracking_rmse(t, p, p_d, 1.0)
    assert shifted == tracking_rmse(t - 10.0, p, p_d, 1.0)
    assert shifted == pytest.approx(math.sqrt(np.mean(np.sum((p - p_d)[2:] ** 2, axis=1))))


def test_the_three_callers_give_one_figure() -> None:
    """The simulator's RMSE, the RMSE table's and the what-if's logged RMSE are one function:
    on the same log and window they agree bit for bit, also on a log whose time base does not
    start at zero."""
    run = simulate(load_scenario("test1"), "baseline", seed=0, duration=36.0)
    lg = run.log
    start = run.metric_start
    truth = tracking_rmse(lg.t, lg.vec("p_true"), lg.vec("p_d"), start)
    assert run.rmse == truth == rmse(lg, start) == log_rmse(lg)[0]
    logged = tracking_rmse(lg.t, lg.p, lg.vec("p_d"), start)
    assert logged != truth and rmse(lg, start, truth=False) == logged
    cols = {c: lg[c] for c in lg.columns if not c.startswith("p_true")}
    cols["t"] = lg.t + 2.5  # a recorded log whose first aligned sample is at 2.5 s
    late = FlightLog(cols, lg.meta, "late")
    assert log_rmse(late, start)[0] == logged == rmse(late, start)
    d = load_scenario("test1").vehicle.drag_d
    wso = replay(late, d, gains_from_vehicle("6inch"), estimators=["wso"], methods=[]).summary.wso
    check = what_if(late, d, "6inch", mass=None, wind=wso, methods=[], seeds=(0,)).check
    assert start == 10.0  # the what-if's window: min(10 s, 0.3 x the 36 s log)
    assert check.logged_rmse_m == logged
