"""Test #5's numbers from the WSO's hover runs: pure functions on arrays, no I/O.

The wind speed observer's estimate starts at zero and its error decays per body axis as
``exp(-t / tau_i)``, ``tau_i = 1 / (l_wso_i d_i)``. The mean of a run's last ``window``
seconds, which begins ``duration - window`` s in, therefore still misses
``exp(-(duration - window) / max(tau))`` of a constant wind: the unsettled fraction.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "horizontal_relative_error",
    "unsettled_fraction",
    "wso_hover_summary",
    "wso_time_constants",
]


def horizontal_relative_error(estimates: ArrayLike, truth: ArrayLike) -> NDArray[np.float64]:
    """Per run, ``|est_xy - truth_xy| / |truth_xy|`` of (runs, 3) wind estimates and truths."""
    est = np.asarray(estimates)
    tru = np.asarray(truth)
    err: NDArray[np.float64] = np.linalg.norm(est[:, :2] - tru[:, :2], axis=1) / np.linalg.norm(
        tru[:, :2], axis=1
    )
    return err


def wso_time_constants(
    l_wso: ArrayLike, d: ArrayLike, axes: Sequence[int] = (0, 1)
) -> list[float | None]:
    """``1 / (l_wso_i d_i)`` (s) of the WSO's error on each of ``axes``; None where the product
    is not positive (no drag on that axis: the observer does not converge there)."""
    lv = np.asarray(l_wso, dtype=float)
    dv = np.asarray(d, dtype=float)
    return [1.0 / (float(lv[i]) * float(dv[i])) if lv[i] * dv[i] > 0 else None for i in axes]


def unsettled_fraction(
    time_constants: Sequence[float | None], duration: float, window: float = 5.0
) -> float | None:
    """The part of a constant wind the mean over the last ``window`` s of a ``duration`` s run
    still misses (the estimate starts at zero): ``exp(-(duration - window) / slowest tau)``;
    None without a time constant."""
    slow = max((x for x in time_constants if x is not None), default=None)
    return None if slow is None else float(np.exp(-(duration - window) / slow))


def wso_hover_summary(
    estimates: ArrayLike,
    truth: ArrayLike,
    l_wso: ArrayLike,
    d: ArrayLike,
    duration: float,
    window: float = 5.0,
) -> dict[str, object]:
    """Test #5 over runs: the (runs, 3) last-``window`` means of the WSO's estimate and of the
    true wind, with the observer's gains ``l_wso`` and the ``d`` it ran with. Mean and spread
    (None for one run) of the estimate, the truth's mean, the mean horizontal relative error,
    the horizontal time constants and the unsettled fraction."""
    est = np.asarray(estimates)
    tru = np.asarray(truth)
    n = est.shape[0]
    taus = wso_time_constants(l_wso, d)
    return {
        "estimate_mean_m_s": est.mean(axis=0).tolist(),
        "estimate_std_m_s": est.std(axis=0, ddof=1).tolist() if n > 1 else None,
        "truth_mean_m_s": tru.mean(axis=0).tolist(),
        "horizontal_relative_error_mean": float(horizontal_relative_error(est, tru).mean()),
        "time_constant_s": taus,
        "unsettled_fraction": unsettled_fraction(taus, duration, window),
    }
