"""Figures drawn from decimated series: the decimation keeps, per pixel bucket, exactly the
extremes a brute-force pass over every sample finds; each decimated figure's caption says so;
and a report's numbers (RMSE, D, winds, every table and note) are those of an undecimated run."""

from __future__ import annotations

import dataclasses
import itertools
import re
from pathlib import Path

import numpy as np
import pytest

from quadlog.model.flightlog import FlightLog
from quadlog.report import decimate, figures
from quadlog.sim import load_scenario, simulate
from quadlog.workflows.analyse import analyse_log
from quadlog.workflows.report import report
from quadlog.workflows.requests import IdentifyRequest


def _signal(n: int, seed: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """Uneven time with a gap, noise with one-sample spikes, a NaN run, a constant curve."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, n))
    t[n // 3 :] += 5.0  # a gap of several buckets: empty buckets draw nothing
    a = np.sin(t * 7.0) + 0.1 * rng.standard_normal(n)
    spikes = rng.choice(n, 25, replace=False)
    a[spikes] += rng.choice([-5.0, 5.0], 25)
    b = rng.standard_normal(n).cumsum()
    b[1000:1300] = np.nan
    c = np.full(n, 2.5)
    return t, [a, b, c]


def _buckets_brute(t: np.ndarray, buckets: int) -> list[np.ndarray]:
    """Sample indices of each bucket of equal width in t, by a loop over the samples."""
    x0, x1 = float(t[0]), float(t[-1])
    out: dict[int, list[int]] = {}
    for i, x in enumerate(t.tolist()):
        k = min(int(np.floor((x - x0) * (buckets / (x1 - x0)))), buckets - 1)
        out.setdefault(k, []).append(i)
    return [np.array(out[k]) for k in sorted(out)]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_minmax_keeps_every_buckets_extremes_exactly(seed: int) -> None:
    t, ys = _signal(60_000, seed)
    buckets = 400
    idx = decimate.minmax_indices(t, ys, buckets)
    assert np.all(np.diff(idx) > 0) and idx[0] == 0 and idx[-1] == t.size - 1
    kept = set(idx.tolist())
    per = _buckets_brute(t, buckets)
    assert len(per) < buckets  # the gap left buckets empty
    for members in per:
        mine = np.array(sorted(kept.intersection(members.tolist())))
        # the first and the last sample of every bucket, and nothing outside the buckets
        assert mine[0] == members[0] and mine[-1] == members[-1]
        assert mine.size <= 2 + 3 * len(ys)
        for y in ys:
            full, drawn = y[members], y[mine]
            if np.all(np.isnan(full)):
                assert np.all(np.isnan(drawn))
                continue
            # the drawn samples reach exactly the bucket's minimum and maximum
            assert np.nanmin(drawn) == np.nanmin(full) and np.nanmax(drawn) == np.nanmax(full)
            # the first sample at each extreme, and a NaN where the bucket has one
            assert members[np.nanargmin(full)] in kept and members[np.nanargmax(full)] in kept
            if np.isnan(full).any():
                assert np.isnan(drawn).any()
    assert sum(len(m) for m in per) == t.size


def test_a_stride_misses_the_spikes_minmax_draws() -> None:
    """The case the decimation is for: a one-sample spike between the stride's samples."""
    t, (a, _, _) = _signal(60_000, 0)
    idx = decimate.minmax_indices(t, [a], 400)
    stride = np.arange(0, t.size, -(-t.size // 500))
    assert a[idx].max() == a.max() and a[idx].min() == a.min()
    assert a[stride].max() < a.max() - 2.0 and a[stride].min() > a.min() + 2.0


def test_short_series_are_drawn_whole() -> None:
    t = np.linspace(0.0, 1.0, 4 * decimate.BUCKETS)
    np.testing.assert_array_equal(decimate.minmax_indices(t, [t]), np.arange(t.size))


def test_cells_draw_one_dot_in_every_occupied_cell() -> None:
    rng = np.random.default_rng(3)
    x = rng.standard_normal(50_000)
    y = x**2 + 0.3 * rng.standard_normal(50_000)
    y[7] = np.nan
    cells = 80
    idx = decimate.cell_indices(x, y, cells)

    ok = np.isfinite(x) & np.isfinite(y)
    spans = [(float(v[ok].min()), float(v[ok].max())) for v in (x, y)]

    def cell(i: int) -> tuple[int, int]:
        c = [
            min(int(np.floor((float(v[i]) - lo) / ((hi - lo) / cells))), cells - 1)
            for v, (lo, hi) in zip((x, y), spans, strict=True)
        ]
        return c[0], c[1]

    first: dict[tuple[int, int], int] = {}
    for i in range(x.size):
        if np.isfinite(x[i]) and np.isfinite(y[i]):
            first.setdefault(cell(i), i)
    assert sorted(first.values()) == idx.tolist()
    # the extremes of the cloud are among the dots
    for v in (x, y):
        assert np.nanmax(v[idx]) == np.nanmax(v) and np.nanmin(v[idx]) == np.nanmin(v)


def test_segments_are_the_paths_cell_steps_once() -> None:
    """An hour-like path: 40 laps of one noisy circle. Each segment joins the first samples of
    two consecutive runs of samples in one cell, each pair of cells once, every visited cell
    drawn, in the order the path first takes them."""
    rng = np.random.default_rng(4)
    s = np.linspace(0.0, 40 * 2 * np.pi, 40_000)
    x = np.cos(s) + 0.004 * rng.standard_normal(s.size)
    y = 2 * np.sin(s) + 0.004 * rng.standard_normal(s.size)
    cells = 60
    seg = decimate.segment_indices(x, y, cells)
    w = max(np.ptp(x), np.ptp(y)) / cells
    key = [
        (min(int((x[i] - x.min()) // w), cells - 1), min(int((y[i] - y.min()) // w), cells - 1))
        for i in range(s.size)
    ]
    starts = [0] + [i for i in range(1, s.size) if key[i] != key[i - 1]]
    seen: dict[frozenset[tuple[int, int]], tuple[int, int]] = {}
    for a, b in itertools.pairwise(starts):
        seen.setdefault(frozenset((key[a], key[b])), (a, b))
    if starts[-1] != s.size - 1:
        seen.setdefault(frozenset((key[starts[-1]],)), (starts[-1], s.size - 1))
    assert sorted(seen.values()) == [tuple(r) for r in seg.tolist()]
    assert {key[i] for i in seg.ravel()} == set(key)
    assert seg.shape[0] < s.size // 10  # 40 laps drawn about as one


def _long_run(seconds: float = 60.0) -> FlightLog:
    return simulate(load_scenario("test1"), "drag_utilization", seed=0, duration=seconds).log


def test_figures_say_in_their_caption_that_they_were_decimated() -> None:
    lg = _long_run()
    n = len(lg)
    assert n > 4 * decimate.BUCKETS
    fig = figures.tracking_error_by_method({"drag_utilization": lg})
    line = fig.get_axes()[0].get_lines()[0]
    err = np.linalg.norm(lg.vec("p_d") - lg.vec("p_true"), axis=1)
    idx = decimate.minmax_indices(lg.t, [err, _radial(lg)])
    np.testing.assert_array_equal(np.asarray(line.get_ydata()), err[idx])
    svg = figures.to_svg(fig)
    note = figures.svg_note(svg)
    assert note == figures.decimation_note(fig)
    assert note is not None and f"each curve of {n:,} samples" in note
    assert f"drawn from {idx.size:,} of them" in note and "min/max" in note
    cap = figures.captioned(svg, "Tracking error.")["caption"]
    assert cap == f"Tracking error. {note}"
    short = simulate(load_scenario("test1"), "drag_utilization", seed=0, duration=5.0).log
    assert figures.svg_note(figures.to_svg(figures.error_over_time(short))) is None


def _radial(lg: FlightLog) -> np.ndarray:
    p, pd = lg.vec("p_true"), lg.vec("p_d")
    c = pd[:, :2].mean(axis=0)
    r: np.ndarray = np.hypot(*(p[:, :2] - c).T) - np.hypot(*(pd[:, :2] - c).T)
    return r


def _text(html: str) -> str:
    """The report without its figures, decimation sentences and time of generation."""
    html = re.sub(r"<svg.*?</svg>", "", html, flags=re.S)
    html = re.sub(r" ?Decimated for drawing: [^<]*?Every number uses all samples\.", "", html)
    return re.sub(r"generated \d{4}-\d\d-\d\d \d\d:\d\d UTC", "", html)


def test_report_numbers_equal_an_undecimated_runs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A simulated run (RMSE table) and the same flight as a recorded one (D, the winds, the
    observers, the tuning, the tracking RMSE): the HTML but for its figures, and the
    analysis JSON, are the same drawn from decimated series and from every sample."""
    run = _long_run()
    rec = FlightLog(
        run.to_dict(),
        dataclasses.replace(run.meta, method=None, true_d=None, extra={}),
        source=str(tmp_path / "recorded"),
    )
    req = IdentifyRequest(wind=True)

    def both() -> tuple[str, str]:
        html = report([run, rec], wind=True)
        an = analyse_log(rec, identify=req).to_dict()
        return html, repr(an)

    decimated, an_dec = both()
    for name in ("BUCKETS", "CELLS", "PATH_CELLS"):
        monkeypatch.setattr(figures, name, 10**9)
    full, an_full = both()
    assert decimated.count("Decimated for drawing") >= 4  # tracking, wind, observers, ...
    assert "Decimated for drawing" not in full
    assert _text(decimated) == _text(full)
    assert an_dec == an_full
    # the numbers are in what was compared
    for key in ("Drag-utilization", "d1 (x)", "WSO", "RMSE (m)"):
        assert key in _text(full)
