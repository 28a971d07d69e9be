"""The paper's tracking metric, its eq. (28), in one place.

``mu = sqrt((1/n) sum_i ||p_i - p_d,i||^2)``: the root mean square of the 3-D position error
norm over the ``n`` samples of the metric window.

The window convention, the one every caller uses (the simulator's ``SimRun.rmse``, the RMSE
tables of :mod:`quadlog.report.rmse`, the what-if of :mod:`quadlog.replay.whatif`): the window
holds the samples with ``t - t[0] >= start``, i.e. ``start`` is counted in seconds **from the
log's first sample** (DESIGN.md section 1: an aligned log's time is seconds from its first
sample). A simulated log starts at ``t = 0`` exactly, so there this is ``t >= start``; a recorded
log whose first aligned sample follows its time origin (the aligner crops to the span every
source covers) is measured from that first sample, the same way its re-flight is.

Which position (the simulator's true one or the logged one) is the caller's choice: the
function takes the arrays it is given.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["metric_window", "tracking_rmse"]


def metric_window(t: NDArray[np.float64], start: float) -> NDArray[np.bool_]:
    """The samples of the metric window: ``t - t[0] >= start`` (``start`` in seconds from the
    first sample). All false for an empty series."""
    if t.size == 0:
        return np.zeros(0, dtype=bool)
    out: NDArray[np.bool_] = t - t[0] >= start
    return out


def tracking_rmse(
    t: NDArray[np.float64],
    p: NDArray[np.float64],
    p_d: NDArray[np.float64],
    start: float = 0.0,
) -> float | None:
    """Eq. (28): the RMS of ``||p - p_d||`` (``(N, 3)`` arrays, m) over :func:`metric_window`;
    None when the window holds no sample (the caller names the error its own way)."""
    sel = metric_window(t, start)
    if not sel.any():
        return None
    e = p[sel] - p_d[sel]
    return float(np.sqrt(np.mean(np.sum(e * e, axis=1))))
