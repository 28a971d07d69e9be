"""Figures: each draws what it says (axes, lines, bars) and renders to SVG."""

from __future__ import annotations

from xml.etree import ElementTree

import numpy as np
from matplotlib.axes import Axes
from matplotlib.patches import Rectangle

from quadlog.identify import IdentifyOptions, identify
from quadlog.model.flightlog import FlightLog
from quadlog.report import decimate, figures
from quadlog.sim import load_scenario, simulate


def _bar_heights(ax: Axes) -> list[float]:
    heights = []
    for p in ax.patches:
        assert isinstance(p, Rectangle)  # a bar
        heights.append(p.get_height())
    return heights


def _logs() -> dict[str, FlightLog]:
    sc = load_scenario("test3")
    return {m: simulate(sc, m, seed=0, duration=6.0).log for m in sc.methods}


def test_trajectory_topview_one_panel_per_method_desired_and_actual() -> None:
    logs = _logs()
    fig = figures.trajectory_topview(logs, "Test #3")
    axes = fig.get_axes()
    assert len(axes) == 3
    assert [ln.get_label() for ln in axes[0].get_lines()] == ["desired", "actual"]
    x, y = map(np.asarray, axes[0].get_lines()[1].get_data())
    lg = logs["drag_utilization"]
    # east to the right, north up; a short path is drawn from every sample (long ones from
    # their pixel-cell segments: tests/report/test_decimate.py)
    assert len(lg) <= 4 * decimate.PATH_CELLS
    np.testing.assert_array_equal(x, lg["p_true_y"])
    np.testing.assert_array_equal(y, lg["p_true_x"])
    svg = figures.to_svg(fig)
    assert svg.startswith("<svg") and "<?xml" not in svg and "<!DOCTYPE" not in svg
    assert ElementTree.fromstring(svg).tag == "{http://www.w3.org/2000/svg}svg"  # well-formed
    assert figures.svg_note(svg) is None  # nothing decimated, nothing said


def test_magnified_top_view_draws_desired_plus_k_times_the_error() -> None:
    logs = _logs()
    k = figures.error_magnification({"a": 0.0135, "b": 0.011})
    assert k == 10.0  # 0.25 m / 0.0135 m = 18.5: the largest 1-2-5 step not above it
    assert figures.error_magnification({"a": 0.05}) == 5.0  # exactly 0.25 m
    assert figures.error_magnification({"a": 0.1}) == 2.0
    assert figures.error_magnification({"a": 0.3}) == 1.0  # never shrinks the error
    fig = figures.trajectory_topview(logs, magnify=k)
    ax = fig.get_axes()[0]
    desired, actual = ax.get_lines()
    assert actual.get_label() == "desired + 10 x error"
    lg = logs["drag_utilization"]
    pd, p = lg.vec("p_d"), lg.vec("p_true")
    x, y = map(np.asarray, actual.get_data())
    np.testing.assert_allclose(x, pd[:, 1] + k * (p[:, 1] - pd[:, 1]), rtol=0, atol=1e-12)
    np.testing.assert_allclose(y, pd[:, 0] + k * (p[:, 0] - pd[:, 0]), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(np.asarray(desired.get_data()[0]), pd[:, 1])


def test_bars_and_improvement_chart_values() -> None:
    med = {"baseline": 0.05, "drag_utilization": 0.013}
    fig = figures.rmse_bars(med, {"baseline": 0.0972, "drag_utilization": 0.0652})
    bars = _bar_heights(fig.get_axes()[0])
    assert bars == [0.05, 0.013, 0.0972, 0.0652]
    fig = figures.improvement_chart(
        {"Test #1": {"baseline": -73.0}, "Test #2": {"baseline": -61.0}}, "drag_utilization"
    )
    assert _bar_heights(fig.get_axes()[0]) == [-73.0, -61.0]


def test_wind_band_mean_and_spread() -> None:
    t = np.linspace(0, 10, 50)
    runs = np.stack([np.full(50, 3.0), np.full(50, 4.0)])
    fig = figures.wind_band(t, runs, truth=3.6)
    ax = fig.get_axes()[0]
    np.testing.assert_allclose(np.asarray(ax.get_lines()[0].get_ydata()), 3.5)
    assert len(ax.collections) == 1  # the +-1 std band


def test_error_over_time_and_identification_fit() -> None:
    lg = simulate(load_scenario("excitation"), "drag_utilization", seed=0, duration=20.0).log
    assert len(figures.error_over_time(lg).get_axes()[0].get_lines()) == 3
    r = identify([lg], IdentifyOptions(axes="xy", holdout=0.0))
    assert len(figures.identification_fit(r).get_axes()) == 4  # two axes x (series, histogram)
