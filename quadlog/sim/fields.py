"""Reference trajectories and wind fields as compiled functions of time (and position).

Both are parameterised by small arrays built in :mod:`quadlog.sim.scenario`:

- A reference is a sum of sinusoids per channel (x, y, z in NED metres and yaw in radians):
  ``c + sum_k A_k sin(w_k t + phi_k)``. Circles, hover and figure-eights are special cases, and
  every derivative is exact: ``d^n/dt^n sin(w t + phi) = w^n sin(w t + phi + n pi/2)``.
- A wind field is ``f(h) base + sum of fan jets(p) + (sigma_gust + turb |jets(p)|) g(t)``
  (``f(h)`` a power law in the height below a reference height, 1 above it or without one) where
  ``g`` is a unit-variance first-order Gauss-Markov process per axis (the Dryden form for the
  longitudinal component) with the scenario's gust time scale, advanced by the simulator.
  A fan jet is a round free jet: zero behind the
  fan, centre-line speed ``u_max`` up to ``core`` metres in front of it and ``u_max core / xi``
  beyond, with a Gaussian cross-section of 1/e radius ``b0 + spread xi``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from quadlog.core.jit import jit_inline
from quadlog.core.rotations import Vec3

__all__ = [
    "MAX_TERMS",
    "TABLE_COLUMNS",
    "height_factor",
    "reference",
    "reference_table",
    "wind_at",
]

MAX_TERMS = 4
"""Sinusoid terms per reference channel."""

Ref = tuple[Vec3, Vec3, Vec3, Vec3, Vec3, float, float, float]


@jit_inline
def _channel(row: NDArray[np.float64], t: float) -> tuple[float, float, float, float, float]:
    """Value and first four derivatives of ``row = [c, n, A1, w1, phi1, ...]`` at ``t``."""
    y0 = row[0]
    y1 = 0.0
    y2 = 0.0
    y3 = 0.0
    y4 = 0.0
    n = int(row[1])
    for k in range(n):
        a = row[2 + 3 * k]
        w = row[3 + 3 * k]
        th = w * t + row[4 + 3 * k]
        s = math.sin(th)
        c = math.cos(th)
        y0 += a * s
        y1 += a * w * c
        y2 -= a * w * w * s
        y3 -= a * w * w * w * c
        y4 += a * w * w * w * w * s
    return y0, y1, y2, y3, y4


@jit_inline
def reference(traj: NDArray[np.float64], t: float) -> Ref:
    """``(p, v, a, jerk, snap, yaw, yaw_rate, yaw_acc)`` of the reference at time ``t`` (s)."""
    x = _channel(traj[0], t)
    y = _channel(traj[1], t)
    z = _channel(traj[2], t)
    w = _channel(traj[3], t)
    return (
        (x[0], y[0], z[0]),
        (x[1], y[1], z[1]),
        (x[2], y[2], z[2]),
        (x[3], y[3], z[3]),
        (x[4], y[4], z[4]),
        w[0],
        w[1],
        w[2],
    )


TABLE_COLUMNS = 19
"""A sampled reference: rows ``[t, p(3), v(3), a(3), jerk(3), snap(3), yaw, yaw_rate, yaw_acc]``
on a uniform time grid (e.g. the setpoints of a recorded flight)."""


@jit_inline
def reference_table(tab: NDArray[np.float64], t: float) -> Ref:
    """The sampled reference at ``t``, linearly interpolated (held beyond the ends)."""
    n = tab.shape[0]
    t0 = tab[0, 0]
    h = (tab[n - 1, 0] - t0) / (n - 1) if n > 1 else 1.0
    x = (t - t0) / h
    if x <= 0.0:
        i = 0
        u = 0.0
    elif x >= n - 1:
        i = n - 2 if n > 1 else 0
        u = 1.0 if n > 1 else 0.0
    else:
        i = int(x)
        u = x - i
    j = i + 1 if n > 1 else i
    r = tab[i]
    s = tab[j]
    o = np.empty(18)
    for k in range(18):
        o[k] = r[k + 1] + u * (s[k + 1] - r[k + 1])
    return (
        (o[0], o[1], o[2]),
        (o[3], o[4], o[5]),
        (o[6], o[7], o[8]),
        (o[9], o[10], o[11]),
        (o[12], o[13], o[14]),
        o[15],
        o[16],
        o[17],
    )


@jit_inline
def _jets(fans: NDArray[np.float64], p: Vec3) -> Vec3:
    wx = 0.0
    wy = 0.0
    wz = 0.0
    for i in range(fans.shape[0]):
        f = fans[i]
        rx = p[0] - f[0]
        ry = p[1] - f[1]
        rz = p[2] - f[2]
        xi = rx * f[3] + ry * f[4] + rz * f[5]
        if xi <= 0.0:
            continue
        ox = rx - xi * f[3]
        oy = ry - xi * f[4]
        oz = rz - xi * f[5]
        rho2 = ox * ox + oy * oy + oz * oz
        u = f[6] if xi <= f[7] else f[6] * f[7] / xi
        b = f[8] + f[9] * xi
        u *= math.exp(-rho2 / (b * b))
        wx += u * f[3]
        wy += u * f[4]
        wz += u * f[5]
    return (wx, wy, wz)


@jit_inline
def wind_at(
    base: NDArray[np.float64],
    fans: NDArray[np.float64],
    g: Vec3,
    p: Vec3,
) -> Vec3:
    """Wind velocity (m/s, NED world) at position ``p`` given the gust process value ``g``.

    ``base = [wx, wy, wz, sigma_gust, turbulence, exponent, ref_height, ground_z]``;
    ``fans`` is ``(n, 10)`` rows ``[px, py, pz, dx, dy, dz, u_max, core, b0, spread]`` (unit
    direction); ``g`` is the unit-variance gust process (one value per axis) at the current
    time. With ``ref_height > 0`` the constant wind ``(wx, wy, wz)`` grows with the height
    ``h = ground_z - p_z`` as ``(max(h, 0) / ref_height)^exponent`` below ``ref_height`` and
    is constant above (:func:`height_factor`; exponent 0.5 is ArduPilot SITL's square law).
    """
    j = _jets(fans, p) if fans.shape[0] > 0 else (0.0, 0.0, 0.0)
    f = height_factor(base, p[2])
    sig = base[3]
    if base[4] > 0.0:
        sig += base[4] * math.sqrt(j[0] * j[0] + j[1] * j[1] + j[2] * j[2])
    if sig > 0.0:
        return (
            f * base[0] + j[0] + sig * g[0],
            f * base[1] + j[1] + sig * g[1],
            f * base[2] + j[2] + sig * g[2],
        )
    return (f * base[0] + j[0], f * base[1] + j[1], f * base[2] + j[2])


@jit_inline
def height_factor(base: NDArray[np.float64], z: float) -> float:
    """The factor on the constant wind at NED height ``z`` (1 without a height law)."""
    if base.shape[0] < 8 or not base[6] > 0.0:
        return 1.0
    h = base[7] - z
    if h >= base[6]:
        return 1.0
    if h <= 0.0:
        return 0.0
    return float((h / base[6]) ** base[5])
