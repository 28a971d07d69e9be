"""Figures (matplotlib, Agg-safe). Results objects delegate their ``.plot()`` here.

A result is taken by what it holds (:class:`ReplayLike`), so this module imports nothing from
the packages whose results it draws: ``ReplayResult.plot()`` imports it lazily, and the
arrow points one way.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    import numpy as np
    from matplotlib.figure import Figure
    from numpy.typing import NDArray

__all__ = ["ReplayLike", "plot_replay"]


class SummaryLike(Protocol):
    """What is read of a replay's summary (:class:`quadlog.replay.results.ReplaySummary`):
    the estimators by name (the WSO's ``observable.world``) and the D replayed."""

    @property
    def estimators(self) -> Mapping[str, Any]: ...

    @property
    def d(self) -> list[float]: ...


class ReplayLike(Protocol):
    """What :func:`plot_replay` reads of a replay's result
    (:class:`quadlog.replay.ReplayResult`): the time, the per-step columns, the summary."""

    @property
    def t(self) -> NDArray[np.float64]: ...

    @property
    def columns(self) -> Mapping[str, NDArray[np.float64]]: ...

    @property
    def summary(self) -> SummaryLike: ...


def plot_replay(result: ReplayLike) -> Figure:
    """Estimates over time: WSO wind (with the autopilot's when logged, unobservable axes
    left out), adaptive ``d_hat``, and the DO disturbances. One panel per estimator."""
    from matplotlib.figure import Figure

    cols = result.columns
    t = result.t
    est = result.summary.estimators
    panels = [name for name in ("wso", "adaptive", "do", "du_do") if name in est]
    fig = Figure(figsize=(8, 2.4 * max(len(panels), 1)), layout="constrained")
    axes = fig.subplots(max(len(panels), 1), 1, sharex=True, squeeze=False)[:, 0]
    for ax, name in zip(axes, panels, strict=False):
        if name == "wso":
            obs = est["wso"].observable.world
            for j, c in enumerate("xyz"):
                if obs[j]:
                    ax.plot(t, cols[f"v_w_hat_{c}"], label=f"WSO {c}")
            if "px4_wind_x" in cols:
                ax.plot(t, cols["px4_wind_x"], "--", label="autopilot x")
                ax.plot(t, cols["px4_wind_y"], "--", label="autopilot y")
            ax.set_ylabel("wind (m/s, NED)")
        elif name == "adaptive":
            for i in (1, 2, 3):
                ax.plot(t, cols[f"d_hat_{i}"], label=f"d_hat_{i}")
            for i, dv in enumerate(result.summary.d):
                ax.axhline(dv, color=f"C{i}", lw=0.8, ls=":")
            ax.set_ylabel("d (1/s)")
        else:
            for c in "xyz":
                ax.plot(t, cols[f"dist_hat_{name}_{c}"], label=f"{name} {c}")
            ax.set_ylabel(f"disturbance ({est[name].unit})")
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t (s)")
    return fig
