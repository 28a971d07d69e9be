"""A reference trajectory through knots: quintic Hermite segments, sampled on a uniform grid.

A knot is one row ``[t, p_x, p_y, p_z, v_x, v_y, v_z, a_x, a_y, a_z, yaw, yaw_rate]`` (s, m,
m/s, m/s^2 in NED; rad, rad/s). Between two knots every position channel is the quintic that
meets both knots' position, velocity and acceleration, and yaw the quintic that meets both
knots' yaw and yaw rate with zero yaw acceleration at the knots. A quintic reproduces every
polynomial up to degree 5, so a straight constant-velocity leg (consistent positions, equal
velocities, zero accelerations) is flown exactly straight; a change of velocity ``dv`` over
``T`` seconds with zero end accelerations (and the displacement ``(v0 + v1) T / 2``) has the
velocity ``v0 + dv (3 s^2 - 2 s^3)``, ``s = t / T``, and the peak acceleration ``ACCEL_PEAK
|dv| / T``; a move of ``L`` from rest to rest peaks at ``REST_SPEED L / T`` and ``REST_ACCEL L /
T^2``. Every derivative up to the snap is
exact (no numerical differentiation).

The samples are rows of :data:`quadlog.sim.fields.TABLE_COLUMNS` (``[t, p(3), v(3), a(3),
jerk(3), snap(3), yaw, yaw_rate, yaw_acc]``), the simulator's sampled-reference format, so a
planned flight (:mod:`quadlog.plan`) and its simulation (``[trajectory] kind = "knots"``) fly
the same reference.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "ACCEL_PEAK",
    "KNOT_COLUMNS",
    "REST_ACCEL",
    "REST_SPEED",
    "check_knots",
    "sample_knots",
]

KNOT_COLUMNS = 12
ACCEL_PEAK = 1.5  # peak |a| of a change of velocity dv over T: 1.5 |dv| / T
REST_SPEED = 1.875  # peak speed of a rest-to-rest move of L in T: 1.875 L / T
REST_ACCEL = 5.773502691896258  # its peak |a|: 10 / sqrt(3) L / T^2


def check_knots(knots: NDArray[np.float64]) -> str | None:
    """Why ``knots`` cannot be sampled (shape, finiteness, time order), or None."""
    k = np.asarray(knots)
    if k.ndim != 2 or k.shape[1] != KNOT_COLUMNS:
        return f"knots must be rows of {KNOT_COLUMNS} numbers, got shape {list(k.shape)}"
    if k.shape[0] < 2:
        return f"at least 2 knots are needed, got {k.shape[0]}"
    if not np.all(np.isfinite(k)):
        return "knots must be finite numbers"
    if not np.all(np.diff(k[:, 0]) > 0):
        i = int(np.argmin(np.diff(k[:, 0])))
        return f"knot times must increase (knot {i + 1} at {k[i + 1, 0]:g} s after {k[i, 0]:g} s)"
    return None


def _coefficients(
    y0: NDArray[np.float64],
    v0: NDArray[np.float64],
    a0: NDArray[np.float64],
    y1: NDArray[np.float64],
    v1: NDArray[np.float64],
    a1: NDArray[np.float64],
    h: NDArray[np.float64],
) -> NDArray[np.float64]:
    """``(n_seg, 6)`` coefficients ``c_0 .. c_5`` of ``sum c_k tau^k`` on ``[0, h]``."""
    dp = y1 - y0
    c3 = (20 * dp - (8 * v1 + 12 * v0) * h - (3 * a0 - a1) * h**2) / (2 * h**3)
    c4 = (-30 * dp + (14 * v1 + 16 * v0) * h + (3 * a0 - 2 * a1) * h**2) / (2 * h**4)
    c5 = (12 * dp - 6 * (v1 + v0) * h + (a1 - a0) * h**2) / (2 * h**5)
    return np.stack([y0, v0, a0 / 2.0, c3, c4, c5], axis=1)


def _derivatives(c: NDArray[np.float64], tau: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(5, n)``: value and derivatives 1 to 4 of the quintics ``c`` (n, 6) at ``tau`` (n,)."""
    out = np.zeros((5, tau.shape[0]))
    for d in range(5):
        acc = np.zeros(tau.shape[0])
        for k in range(5, d - 1, -1):
            fac = 1.0
            for j in range(d):
                fac *= k - j
            acc = acc * tau + fac * c[:, k]
        out[d] = acc
    return out


def sample_knots(knots: NDArray[np.float64], rate: float) -> NDArray[np.float64]:
    """The reference through ``knots`` sampled at ``rate`` Hz on a uniform grid from the first
    knot's time (the last sample the last grid point at or before the last knot): ``(n, 19)``
    rows as the module docstring says. Raises ValueError on knots :func:`check_knots` refuses
    or a rate that is not positive."""
    k = np.asarray(knots, dtype=np.float64)
    why = check_knots(k)
    if why is not None:
        raise ValueError(why)
    if not rate > 0:
        msg = f"rate must be positive, got {rate}"
        raise ValueError(msg)
    t0, t1 = float(k[0, 0]), float(k[-1, 0])
    n = int(np.floor((t1 - t0) * rate + 1e-9)) + 1
    t = t0 + np.arange(n) / rate
    seg = np.clip(np.searchsorted(k[:, 0], t, side="right") - 1, 0, k.shape[0] - 2)
    tau = t - k[seg, 0]
    h = np.diff(k[:, 0])
    out = np.zeros((n, 19))
    out[:, 0] = t
    for ax in range(3):
        c = _coefficients(
            k[:-1, 1 + ax],
            k[:-1, 4 + ax],
            k[:-1, 7 + ax],
            k[1:, 1 + ax],
            k[1:, 4 + ax],
            k[1:, 7 + ax],
            h,
        )
        der = _derivatives(c[seg], tau)
        for d in range(5):
            out[:, 1 + 3 * d + ax] = der[d]
    zero = np.zeros(h.shape[0])
    cy = _coefficients(k[:-1, 10], k[:-1, 11], zero, k[1:, 10], k[1:, 11], zero, h)
    dy = _derivatives(cy[seg], tau)
    out[:, 16], out[:, 17], out[:, 18] = dy[0], dy[1], dy[2]
    return out
