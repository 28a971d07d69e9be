"""The paper's figures and the project's diagnostics, in one consistent matplotlib style.

Every function returns a ``matplotlib.figure.Figure`` (no global pyplot state, safe without a
display); :func:`to_svg` renders one to an SVG string for self-contained HTML.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from quadlog.identify.run import IdentifyResult
    from quadlog.model.flightlog import FlightLog

__all__ = [
    "STYLE",
    "error_over_time",
    "fleet_drift",
    "identification_fit",
    "improvement_chart",
    "rmse_bars",
    "to_svg",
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


def _figure(w: float, h: float, rows: int = 1, cols: int = 1) -> tuple[Figure, NDArray[Any]]:
    from matplotlib import rc_context
    from matplotlib.figure import Figure

    with rc_context(STYLE):  # type: ignore[arg-type]
        fig = Figure(figsize=(w, h), layout="constrained")
        axes = fig.subplots(rows, cols, squeeze=False)
    return fig, axes


def to_svg(fig: Figure) -> str:
    """The figure as an SVG document (text)."""
    from matplotlib import rc_context

    buf = io.StringIO()
    with rc_context(STYLE):  # type: ignore[arg-type]
        fig.savefig(buf, format="svg", metadata={"Date": None})
    return buf.getvalue()


PATH_POINTS = 500
"""Points drawn per path: a 2.6-inch panel shows no more detail, and the SVG stays small (the
numbers in tables always come from every sample)."""


def _thin(x: NDArray[Any], n: int = PATH_POINTS) -> NDArray[Any]:
    """Every k-th row so that at most about ``n`` are left, the last row always kept."""
    k = max(1, -(-x.shape[0] // n))
    if k == 1:
        return x
    idx = np.arange(0, x.shape[0], k)
    if idx[-1] != x.shape[0] - 1:
        idx = np.append(idx, x.shape[0] - 1)
    return x[idx]


def trajectory_topview(logs: Mapping[str, FlightLog], title: str = "") -> Figure:
    """Top view (east right, north up) of desired and actual paths, one panel per method."""
    n = len(logs)
    fig, axes = _figure(2.6 * n, 2.8, 1, max(n, 1))
    for ax, (method, lg) in zip(axes[0], logs.items(), strict=False):
        p = _thin(lg.vec("p_true") if "p_true_x" in lg else lg.p)
        pd = _thin(lg.vec("p_d"))
        ax.plot(pd[:, 1], pd[:, 0], "k--", lw=0.8, label="desired")
        ax.plot(p[:, 1], p[:, 0], lw=1.0, label="actual")
        ax.set_aspect("equal")
        ax.set_title(METHOD_LABELS.get(method, method))
        ax.set_xlabel("east (m)")
    axes[0][0].set_ylabel("north (m)")
    axes[0][0].legend(loc="lower left")
    if title:
        fig.suptitle(title)
    return fig


def rmse_bars(
    median: Mapping[str, float], paper: Mapping[str, float] | None = None, title: str = ""
) -> Figure:
    """RMSE per method (simulated beside the paper's when given)."""
    methods = list(median)
    x = np.arange(len(methods))
    fig, axes = _figure(2.4 + 0.9 * len(methods), 3.2)
    ax = axes[0][0]
    w = 0.38 if paper else 0.6
    ax.bar(x - (w / 2 if paper else 0), [median[m] for m in methods], w, label="simulated")
    if paper:
        ax.bar(x + w / 2, [paper.get(m, np.nan) for m in methods], w, label="paper Table II")
        ax.legend()
    ax.set_xticks(x, [METHOD_LABELS.get(m, m) for m in methods], rotation=20, ha="right")
    ax.set_ylabel("RMSE (m)")
    if title:
        ax.set_title(title)
    return fig


def improvement_chart(improvement: Mapping[str, Mapping[str, float]], proposed: str) -> Figure:
    """Fig. 7: improvement (%) of ``proposed`` over each compared method, per test."""
    tests = list(improvement)
    methods = sorted({m for v in improvement.values() for m in v})
    fig, axes = _figure(3.0 + 1.1 * len(tests), 3.2)
    ax = axes[0][0]
    w = 0.8 / max(len(methods), 1)
    for i, m in enumerate(methods):
        vals = [improvement[t].get(m, np.nan) for t in tests]
        ax.bar(
            np.arange(len(tests)) + (i - (len(methods) - 1) / 2) * w,
            vals,
            w,
            label=f"vs {METHOD_LABELS.get(m, m)}",
        )
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xticks(np.arange(len(tests)), tests)
    ax.set_ylabel(f"{METHOD_LABELS.get(proposed, proposed)} RMSE change (%)")
    ax.legend(ncols=2)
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
    ax.fill_between(t, m - s, m + s, alpha=0.3, label="+-1 std over runs")
    ax.plot(t, m, label=f"{label} estimate (mean of {r.shape[0]})")
    if truth is not None:
        ax.axhline(truth, color="k", ls="--", lw=0.8, label="true (mean)")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("wind (m/s)")
    ax.legend()
    return fig


def error_over_time(log: FlightLog, title: str = "") -> Figure:
    """Position error per axis over time (true position when the log has it)."""
    p = log.vec("p_true") if "p_true_x" in log else log.p
    e = log.vec("p_d") - p
    fig, axes = _figure(5.5, 2.6)
    ax = axes[0][0]
    for j, c in enumerate("xyz"):
        ax.plot(log.t, e[:, j], lw=0.8, label=f"e_{c}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("position error (m)")
    ax.legend(ncols=3)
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


def fleet_drift(rows: Sequence[Mapping[str, Any]]) -> Figure:
    """d1 and d2 with 95 % intervals per flight, in time order, one colour per vehicle."""
    ok = [r for r in rows if r.get("error") is None and r.get("d1") is not None]
    fig, axes = _figure(6.5, 3.0, 1, 2)
    vehicles = sorted({str(r.get("vehicle")) for r in ok})
    for vi, veh in enumerate(vehicles):
        fl = sorted(
            (r for r in ok if str(r.get("vehicle")) == veh),
            key=lambda r: (r.get("start_time_ns") or 0, r["log"]),
        )
        x = np.arange(len(fl))
        for ax, name in zip(axes[0], ("d1", "d2"), strict=True):
            y = np.array([r[name] for r in fl])
            lo = y - np.array([r[f"{name}_lo"] for r in fl])
            hi = np.array([r[f"{name}_hi"] for r in fl]) - y
            ax.errorbar(x + 0.1 * vi, y, yerr=[lo, hi], fmt="o", ms=3, capsize=2, label=veh)
            ax.set_title(name)
            ax.set_xlabel("flight (time order)")
    axes[0][0].set_ylabel("1/s")
    axes[0][1].legend()
    return fig
