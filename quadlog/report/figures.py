"""The paper's figures and the project's diagnostics, in one consistent matplotlib style.

Every function returns a ``matplotlib.figure.Figure`` (no global pyplot state, safe without a
display); :func:`to_svg` renders one to an SVG string for self-contained HTML.
"""

from __future__ import annotations

import html
import io
import math
import re
import textwrap
import weakref
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray

from quadlog.model.fleet import FleetRow, d_of
from quadlog.report.decimate import (
    BUCKETS,
    CELLS,
    PATH_CELLS,
    Decimation,
    cell_indices,
    describe,
    minmax_indices,
    segment_indices,
)

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from quadlog.identify.run import IdentifyResult
    from quadlog.model.flightlog import FlightLog

__all__ = [
    "STYLE",
    "captioned",
    "decimation_note",
    "error_magnification",
    "error_over_time",
    "fleet_drift",
    "identification_fit",
    "improvement_chart",
    "method_label",
    "residual_panels",
    "rmse_bars",
    "selection_timeline",
    "series_panels",
    "svg_note",
    "to_svg",
    "tracking_error_by_method",
    "trajectory_topview",
    "wind_band",
]

STYLE: dict[str, Any] = {
    "font.size": 9,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "legend.fontsize": 8,
    "svg.fonttype": "none",
    # text is data: a method or scenario name from a log ("wso$\\foo$") is never mathtext
    "text.parse_math": False,
    # ids of clip paths and markers from a fixed salt (not a random one), so that the same
    # figure gives the same SVG in any process: a study's figures are identical wherever drawn
    "svg.hashsalt": "quadlog",
}

METHOD_LABELS = {
    "baseline": "Baseline",
    "compensation": "Compensation",
    "drag_utilization": "Drag-utilization",
    "adaptive": "Adaptive",
    "do": "DO",
    "du_do": "DU + DO",
    "wso": "WSO",
    "faessler": "Faessler et al.",
}


def _figure(w: float, h: float, rows: int = 1, cols: int = 1) -> tuple[Figure, NDArray[np.generic]]:
    from matplotlib import rc_context
    from matplotlib.figure import Figure

    with rc_context(STYLE):  # type: ignore[arg-type]
        fig = Figure(figsize=(w, h), layout="constrained")
        axes = fig.subplots(rows, cols, squeeze=False)
    return fig, axes


def to_svg(fig: Figure) -> str:
    """The figure as an SVG ``<svg>`` element (text), without the XML declaration and DOCTYPE
    matplotlib writes first: it is inlined in HTML, where those are not allowed, and an SVG file
    is valid without them (UTF-8). A figure drawn from decimated series says how in its
    description (``<dc:description>``, read back by :func:`svg_note`)."""
    from matplotlib import rc_context
    from matplotlib.text import Text

    # text is data: every label, title and legend entry, however the figure was built, is
    # drawn as written, never parsed as mathtext (a method named "wso$\\foo$")
    for text in fig.findobj(Text):
        text.set_parse_math(False)
    buf = io.StringIO()
    with rc_context(STYLE):  # type: ignore[arg-type]
        meta: dict[str, str | None] = {"Date": None}
        note = decimation_note(fig)
        if note:
            meta["Description"] = note
        fig.savefig(buf, format="svg", metadata=meta, dpi=SVG_DPI)
    doc = buf.getvalue()
    return doc[doc.find("<svg") :] if "<svg" in doc else doc


_DECIMATED: weakref.WeakKeyDictionary[Figure, list[Decimation]] = weakref.WeakKeyDictionary()


def _record(fig: Figure, kind: str, samples: int, drawn: int, buckets: int) -> None:
    """Note on ``fig`` that one of its curves was drawn from ``drawn`` of ``samples``."""
    _DECIMATED.setdefault(fig, []).append(Decimation(kind, samples, drawn, buckets))


def decimation_note(fig: Figure) -> str | None:
    """The caption sentence for how ``fig``'s curves were decimated (None: every sample drawn)."""
    return describe(_DECIMATED.get(fig, []))


def svg_note(svg: str | None) -> str | None:
    """The decimation sentence :func:`to_svg` wrote into an SVG's description (None: none)."""
    if not svg:
        return None
    m = re.search(r"<dc:description>(.*?)</dc:description>", svg, re.S)
    return None if m is None else html.unescape(m.group(1))


def captioned(svg: str | None, caption: str) -> dict[str, object]:
    """A report figure: the SVG and its caption, with the decimation sentence of the SVG."""
    note = svg_note(svg)
    return {"svg": svg, "caption": f"{caption} {note}".strip() if note else caption}


def _minmax(
    fig: Figure, x: NDArray[np.float64], ys: Sequence[NDArray[np.float64]]
) -> NDArray[np.intp]:
    """The samples that draw the curves ``ys`` over ``x`` (min/max per pixel bucket)."""
    idx = minmax_indices(x, ys, BUCKETS)
    _record(fig, "minmax", int(x.shape[0]), int(idx.shape[0]), BUCKETS)
    return idx


RASTER_DOTS = 500
"""Above this many dots an artist is drawn as an image inside the SVG (at ``SVG_DPI``): each
vector dot is an element, and a ten-minute ULog's residual figure was 1.3 MB of them (as
images: 106 kB, drawn in 0.30 s of CPU instead of 0.46 s)."""

SVG_DPI = 150
"""The resolution of what an SVG holds as an image (rasterized dots); lines stay vectors."""


def _dots(fig: Figure, x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.intp]:
    """The samples that draw the dots ``(x, y)`` (one per occupied pixel cell)."""
    n = int(x.shape[0])
    if n <= 4 * CELLS:
        return np.arange(n, dtype=np.intp)
    idx = cell_indices(x, y, CELLS)
    _record(fig, "cells", n, int(idx.shape[0]), CELLS)
    return idx


def _path(
    fig: Figure, x: NDArray[np.float64], y: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The path ``(x, y)`` to draw: in full when short, else its segments on a pixel grid
    (:func:`~quadlog.report.decimate.segment_indices`) chained into polylines, NaN between."""
    n = int(x.shape[0])
    if n <= 4 * CELLS:
        return x, y
    seg = segment_indices(x, y, PATH_CELLS)
    _record(fig, "segments", n, int(seg.shape[0]), PATH_CELLS)
    if seg.shape[0] == 0:
        return x[:0], y[:0]
    # a segment that starts where the previous one ended continues its polyline; another
    # starts a new one, after a NaN (-1): rows (break, start, end), -2 where there is none
    new = np.concatenate(([True], seg[1:, 0] != seg[:-1, 1]))
    rows = np.full((seg.shape[0], 3), -2, dtype=np.intp)
    rows[new, 0] = -1
    rows[0, 0] = -2
    rows[new, 1] = seg[new, 0]
    rows[:, 2] = seg[:, 1]
    idx = rows.ravel()
    idx = idx[idx != -2]
    xs = np.where(idx >= 0, x[idx], np.nan)
    ys = np.where(idx >= 0, y[idx], np.nan)
    return xs, ys


def error_magnification(median_rmse_m: Mapping[str, float], target_m: float = 0.25) -> float:
    """The factor ``k`` a magnified top view draws the error with: the largest of 1, 2, 5 x
    10^n that shows the largest median RMSE as at most ``target_m`` (at least 1)."""
    worst = max((float(v) for v in median_rmse_m.values() if v is not None), default=0.0)
    if not worst > 0 or not math.isfinite(worst):
        return 1.0
    raw = target_m / worst
    if raw <= 1.0:
        return 1.0
    e = math.floor(math.log10(raw))
    return max(m * 10.0**e for m in (1.0, 2.0, 5.0) if m * 10.0**e <= raw * (1 + 1e-12))


def trajectory_topview(
    logs: Mapping[str, FlightLog], title: str = "", magnify: float = 1.0
) -> Figure:
    """Top view (east right, north up) of desired and actual paths, one panel per method. With
    ``magnify = k`` the actual path is drawn as ``p_d + k (p - p_d)``: the error k times
    larger, so that cm errors on a metre-scale path can be seen (the caller states k)."""
    n = len(logs)
    fig, axes = _figure(2.6 * n, 2.8, 1, max(n, 1))
    label = "actual" if magnify == 1.0 else f"desired + {magnify:g} x error"
    for ax, (method, lg) in zip(axes[0], logs.items(), strict=False):
        p = lg.vec("p_true") if "p_true_x" in lg else lg.p
        pd = lg.vec("p_d")
        if magnify != 1.0:
            p = pd + magnify * (p - pd)
        ax.plot(*_path(fig, pd[:, 1], pd[:, 0]), "k--", lw=0.8, label="desired")
        ax.plot(*_path(fig, p[:, 1], p[:, 0]), lw=1.0, label=label)
        ax.set_aspect("equal")
        ax.set_title(method_label(method))
        ax.set_xlabel("east (m)")
    axes[0][0].set_ylabel("north (m)")
    _legend_outside(axes[0][-1])
    if title:
        fig.suptitle(title)
    return fig


def method_label(method: str) -> str:
    """The one display name of a method id, in tables and figures alike."""
    return METHOD_LABELS.get(method, method)


def _yerr(
    values: Sequence[float], ci: Sequence[Sequence[float] | None]
) -> NDArray[np.float64] | None:
    """Asymmetric error bars (2, n) from 95 % intervals; NaN where there is none."""
    if not any(c is not None for c in ci):
        return None
    lo = [v - c[0] if c is not None else np.nan for v, c in zip(values, ci, strict=True)]
    hi = [c[1] - v if c is not None else np.nan for v, c in zip(values, ci, strict=True)]
    return np.array([lo, hi], dtype=np.float64)


def _legend_outside(ax: Axes) -> None:
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)


def tracking_error_by_method(logs: Mapping[str, FlightLog], title: str = "") -> Figure:
    """Per method (one line each): the 3-D position error ``|p_d - p|`` and the radial error
    (distance from the desired path's centre, actual minus desired; positive: outside the
    circle) over time, the metric window's errors at a scale a reader can see (a top view of
    cm errors on a 1.8 m circle cannot tell the paths apart)."""
    fig, axes = _figure(7.0, 4.2, 2, 1)
    for k, (method, lg) in enumerate(logs.items()):
        p = lg.vec("p_true") if "p_true_x" in lg else lg.p
        pd = lg.vec("p_d")
        centre = pd[:, :2].mean(axis=0)
        radial = np.hypot(*(p[:, :2] - centre).T) - np.hypot(*(pd[:, :2] - centre).T)
        err = np.linalg.norm(pd - p, axis=1)
        idx = _minmax(fig, lg.t, [err, radial])
        t = lg.t[idx]
        axes[0][0].plot(t, err[idx], lw=0.9, color=f"C{k}", label=method_label(method))
        axes[1][0].plot(t, radial[idx], lw=0.9, color=f"C{k}")
    axes[0][0].set_ylabel("|p_d - p| (m)")
    axes[1][0].set_ylabel("radial error (m)")
    axes[1][0].axhline(0, color="k", lw=0.6)
    axes[1][0].set_xlabel("t (s)")
    _legend_outside(axes[0][0])
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def rmse_bars(
    median: Mapping[str, float],
    paper: Mapping[str, float] | None = None,
    title: str = "",
    ci95: Mapping[str, Sequence[float] | None] | None = None,
) -> Figure:
    """Median RMSE per method with its 95 % bootstrap interval as an error bar (simulated
    beside the paper's Table II when given); the legend outside the bars."""
    methods = list(median)
    x = np.arange(len(methods))
    fig, axes = _figure(3.6 + 0.9 * len(methods), 3.2)
    ax = axes[0][0]
    w = 0.38 if paper else 0.6
    vals = [median[m] for m in methods]
    err = _yerr(vals, [(ci95 or {}).get(m) for m in methods])
    ax.bar(
        x - (w / 2 if paper else 0),
        vals,
        w,
        yerr=err,
        capsize=3,
        error_kw={"lw": 0.8},
        label="simulated, median" + (" (95 % CI)" if err is not None else ""),
    )
    if paper:
        ax.bar(x + w / 2, [paper.get(m, np.nan) for m in methods], w, label="paper Table II")
    _legend_outside(ax)
    ax.set_xticks(x, [method_label(m) for m in methods], rotation=20, ha="right")
    ax.set_ylabel("RMSE (m)")
    if title:
        ax.set_title(title)
    return fig


def improvement_chart(
    improvement: Mapping[str, Mapping[str, float]],
    proposed: str,
    ci95: Mapping[str, Mapping[str, Sequence[float] | None]] | None = None,
    title: str = "",
) -> Figure:
    """Fig. 7: improvement (%) of ``proposed`` over each compared method, per test, with the
    95 % bootstrap intervals as error bars; titled with the proposed method, the legend
    outside the bars (one chart per test, so that each names its own proposed method)."""
    tests = list(improvement)
    methods = sorted({m for v in improvement.values() for m in v})
    fig, axes = _figure(4.2 + 0.5 * len(methods) * len(tests), 3.2)
    ax = axes[0][0]
    w = 0.8 / max(len(methods), 1)
    for i, m in enumerate(methods):
        vals = [improvement[t].get(m, np.nan) for t in tests]
        err = _yerr(vals, [((ci95 or {}).get(t) or {}).get(m) for t in tests])
        ax.bar(
            np.arange(len(tests)) + (i - (len(methods) - 1) / 2) * w,
            vals,
            w,
            yerr=err,
            capsize=3,
            error_kw={"lw": 0.8},
            label=f"vs {method_label(m)}",
        )
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xticks(np.arange(len(tests)), tests)
    ax.set_ylabel(f"{method_label(proposed)} RMSE change (%)")
    head = textwrap.fill(title, 70) + "\n" if title else ""
    fig.suptitle(f"{head}{method_label(proposed)} against the others", fontsize=10)
    _legend_outside(ax)
    return fig


def wind_band(
    t: NDArray[np.float64],
    runs: NDArray[np.float64],
    truth: float | None = None,
    label: str = "v_w,x",
) -> Figure:
    """Fig. 6b: the WSO's wind estimate over repeated runs, mean with a band of +-1 std."""
    r = np.asarray(runs, dtype=np.float64)
    m = r.mean(axis=0)
    s = r.std(axis=0, ddof=1) if r.shape[0] > 1 else np.zeros_like(m)
    fig, axes = _figure(5.0, 2.8)
    ax = axes[0][0]
    idx = _minmax(fig, t, [m - s, m + s, m])
    t, m, s = t[idx], m[idx], s[idx]
    ax.fill_between(t, m - s, m + s, alpha=0.3, label="+-1 std over runs")
    ax.plot(t, m, label=f"{label} estimate (mean of {r.shape[0]})")
    if truth is not None:
        ax.axhline(truth, color="k", ls="--", lw=0.8, label="true (mean)")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("wind (m/s)")
    _legend_outside(ax)
    return fig


def error_over_time(log: FlightLog, title: str = "") -> Figure:
    """Position error per axis over time (true position when the log has it)."""
    p = log.vec("p_true") if "p_true_x" in log else log.p
    e = log.vec("p_d") - p
    fig, axes = _figure(5.5, 2.6)
    ax = axes[0][0]
    idx = _minmax(fig, log.t, list(e.T))
    for j, c in enumerate("xyz"):
        ax.plot(log.t[idx], e[idx, j], lw=0.8, label=f"e_{c}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("position error (m)")
    _legend_outside(ax)
    if title:
        ax.set_title(title)
    return fig


def identification_fit(result: IdentifyResult, max_points: int = 4000) -> Figure:
    """Residuals of the drag fit over sample index, and their histogram, per fitted axis."""
    res = result.fit.residuals
    nax = res.shape[1]
    fig, axes = _figure(6.5, 1.9 * nax, nax, 2)
    step = max(1, res.shape[0] // max_points)
    for i, a in enumerate(result.fit.axes):
        ax, hx = axes[i]
        ax.plot(np.arange(res.shape[0])[::step], res[::step, i], lw=0.5)
        ax.set_ylabel(f"residual {'xyz'[a]} (m/s^2)")
        hx.hist(res[:, i], bins=60)
        hx.set_xlabel("m/s^2")
    axes[-1][0].set_xlabel("sample")
    return fig


def fleet_drift(rows: Sequence[FleetRow]) -> Figure:
    """d1 and d2 with 95 % intervals per flight, in time order, one colour per vehicle (a
    coefficient the data do not determine is left out)."""
    ok = [r for r in rows if r.get("error") is None]
    fig, axes = _figure(6.5, 3.0, 1, 2)
    vehicles = sorted({str(r.get("vehicle")) for r in ok})
    for vi, veh in enumerate(vehicles):
        fl = sorted(
            (r for r in ok if str(r.get("vehicle")) == veh),
            key=lambda r: (r.get("start_time_ns") or 0, r["log"]),
        )
        names: tuple[Literal["d1", "d2"], ...] = ("d1", "d2")
        for ax, name in zip(axes[0], names, strict=True):
            pts = [(i, d_of(r, name)) for i, r in enumerate(fl)]
            full = [(i, v, lo, hi) for i, (v, lo, hi) in pts if None not in (v, lo, hi)]
            if not full:
                continue
            y = np.array([float(v or 0.0) for _, v, _, _ in full])
            lo = y - np.array([float(a or 0.0) for _, _, a, _ in full])
            hi = np.array([float(b or 0.0) for _, _, _, b in full]) - y
            x = np.array([i for i, _, _, _ in full], dtype=np.float64)
            ax.errorbar(x + 0.1 * vi, y, yerr=[lo, hi], fmt="o", ms=3, capsize=2, label=veh)
            ax.set_title(name)
            ax.set_xlabel("flight (time order)")
    axes[0][0].set_ylabel("1/s")
    _legend_outside(axes[0][1])
    return fig


def selection_timeline(t: NDArray[np.float64], rows: Mapping[str, NDArray[np.bool_]]) -> Figure:
    """Which samples pass each stage of the selection, as bars over time (one row per stage,
    top to bottom in the given order)."""
    fig, axes = _figure(6.5, 0.5 + 0.35 * max(len(rows), 1))
    ax = axes[0][0]
    dt = np.diff(t, append=t[-1] + (t[-1] - t[-2] if t.shape[0] > 1 else 0.01))
    for i, mask in enumerate(rows.values()):
        y = len(rows) - 1 - i
        on = np.flatnonzero(np.diff(np.concatenate(([0], mask.astype(np.int8), [0]))))
        spans = [
            (t[a], t[b - 1] + dt[b - 1] - t[a]) for a, b in zip(on[::2], on[1::2], strict=True)
        ]
        ax.broken_barh(spans, (y - 0.35, 0.7), color=f"C{i}")
    ax.set_yticks(np.arange(len(rows)), list(reversed(list(rows))))
    ax.set_xlabel("t (s)")
    ax.grid(False)
    ax.set_xlim(float(t[0]), float(t[-1]))
    return fig


def series_panels(
    t: NDArray[np.float64],
    panels: Sequence[tuple[str, Mapping[str, NDArray[np.float64] | float]]],
    title: str = "",
) -> Figure:
    """Time series in stacked panels: each ``(y label, {legend label: values})``; a float is a
    constant (a fitted value) drawn as a dashed line. Legends sit outside the data, right."""
    n = max(len(panels), 1)
    fig, axes = _figure(7.0, 0.6 + 1.7 * n, n, 1)
    for ax, (ylabel, curves) in zip(axes[:, 0], panels, strict=False):
        arrays = [np.asarray(y) for y in curves.values() if not isinstance(y, float)]
        idx = _minmax(fig, t, arrays)
        tt = t[idx]
        for k, (label, y) in enumerate(curves.items()):
            if isinstance(y, float):
                ax.axhline(y, color=f"C{k}", ls="--", lw=1.0, label=label)
            else:
                ax.plot(tt, np.asarray(y)[idx], color=f"C{k}", lw=0.9, label=label)
        ax.set_ylabel(ylabel)
        _legend_outside(ax)
    axes[-1][0].set_xlabel("t (s)")
    if title:
        fig.suptitle(title)
    return fig


def residual_panels(
    t: NDArray[np.float64],
    airspeed: NDArray[np.float64],
    residual: NDArray[np.float64],
    used: NDArray[np.bool_],
    axes_names: Sequence[str],
) -> Figure:
    """The drag model's residual per axis over time and against the body-axis airspeed: used
    samples dark, the others (not airborne, invalid, held out) light."""
    nax = len(axes_names)
    fig, axes = _figure(7.0, 0.5 + 1.9 * nax, nax, 2)
    for i, name in enumerate(axes_names):
        ax, sx = axes[i]
        for sel, kw in ((~used, {"color": "0.75"}), (used, {"color": "C0"})):
            ts, rs, us = t[sel], residual[sel, i], airspeed[sel, i]
            k = _dots(fig, ts, rs)
            ax.plot(ts[k], rs[k], ".", ms=1.5, rasterized=k.size > RASTER_DOTS, **kw)
            k = _dots(fig, us, rs)
            sx.plot(us[k], rs[k], ".", ms=1.5, rasterized=k.size > RASTER_DOTS, **kw)
        ax.axhline(0, color="k", lw=0.6)
        sx.axhline(0, color="k", lw=0.6)
        ax.set_ylabel(f"residual {name} (m/s^2)")
        sx.set_xlabel(f"body airspeed {name} (m/s)")
    axes[-1][0].set_xlabel("t (s)")
    return fig
