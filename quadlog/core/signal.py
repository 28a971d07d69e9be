"""Signal helpers on sampled series: linear and spherical (attitude) interpolation, gap masks,
smoothed derivatives, band RMS.

Pure functions on arrays (no I/O), used by the aligner of :mod:`quadlog.io.align` and by the
offline tools of :mod:`quadlog.replay` alike. They build on :mod:`quadlog.core.rotations` and
:mod:`quadlog.conventions`, which import nothing from here.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from quadlog.conventions import G
from quadlog.core.rotations import quat_to_rot

__all__ = [
    "BLOCK",
    "band_rms",
    "by_rows",
    "derive_specific_force",
    "derive_velocity",
    "gap_mask",
    "interp_linear",
    "same_times",
    "slerp",
    "smoothed_derivative",
]

#: The element type a row-wise step returns.
ScalarT = TypeVar("ScalarT", bound=np.generic)

#: Rows per block of the row-wise steps (bounded temporaries; same values as one pass).
BLOCK = 1 << 16


def by_rows(fn: Callable[..., NDArray[ScalarT]], *arrays: NDArray[np.generic]) -> NDArray[ScalarT]:
    """``fn(*arrays)`` for a row-wise ``fn``, computed in blocks of :data:`BLOCK` rows.

    Every output row depends only on the same rows of the inputs, so the result is the one
    of a single call, while the temporaries of ``fn`` stay the size of one block.
    """
    n = arrays[0].shape[0]
    if n <= BLOCK:
        return fn(*arrays)
    first = fn(*(a[:BLOCK] for a in arrays))
    out = np.empty((n, *first.shape[1:]), dtype=first.dtype)
    out[:BLOCK] = first
    for s in range(BLOCK, n, BLOCK):
        out[s : s + BLOCK] = fn(*(a[s : s + BLOCK] for a in arrays))
    return out


def same_times(t_src: NDArray[np.float64], t: NDArray[np.float64]) -> bool:
    """True when ``t`` is ``t_src`` itself, element for element (a source sampled on the time
    base: interpolating it is the identity, which the callers then skip)."""
    return t is t_src or (t.shape == t_src.shape and bool(np.array_equal(t, t_src)))


def interp_linear(
    t_src: NDArray[np.float64], y: NDArray[np.float64], t: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Linear interpolation of ``(n,)`` or ``(n, k)`` samples onto ``t``.

    At the source's own times the result is the samples themselves, bitwise (so a source on
    the time base is copied, not searched).
    """
    y = np.asarray(y, dtype=np.float64)
    if same_times(t_src, t):
        return y.copy()
    if y.ndim == 1:
        return np.interp(t, t_src, y)
    return np.stack([np.interp(t, t_src, y[:, j]) for j in range(y.shape[1])], axis=1)


def slerp(
    t_src: NDArray[np.float64],
    q_src: NDArray[np.float64],
    t: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Spherical linear interpolation of unit quaternions (scalar first) at the times ``t``.

    ``t_src`` must be strictly increasing, ``q_src`` has shape ``(n, 4)``; ``q`` and ``-q``
    are the same rotation, and each interval takes the shorter arc. Times outside the span hold
    the end attitude. The result is normalised and has ``w >= 0`` (as in
    :mod:`quadlog.conventions`). Evaluated in blocks of ``t`` (each row depends only on its own
    time), so its temporaries stay small on an hour-long log.
    """
    ts = np.asarray(t_src, dtype=np.float64)
    qs = np.asarray(q_src, dtype=np.float64)
    tq = np.atleast_1d(np.asarray(t, dtype=np.float64))
    if qs.ndim != 2 or qs.shape[1] != 4 or ts.shape != (qs.shape[0],) or qs.shape[0] < 1:
        msg = f"need t_src (n,) and q_src (n, 4) with n >= 1, got {ts.shape} and {qs.shape}"
        raise ValueError(msg)
    qs = qs / np.linalg.norm(qs, axis=1, keepdims=True)
    # at the knots: the samples themselves, as the general evaluation gives them there (up to
    # the sign of zeros, and of the whole quaternion where w is exactly 0 at the last knot:
    # q and -q, the same rotation)
    if same_times(ts, tq):
        on: NDArray[np.float64] = by_rows(_normalised_w_positive, qs)
        return on
    out: NDArray[np.float64] = by_rows(lambda tb: _slerp_block(ts, qs, tb), tq)
    return out


def _normalised_w_positive(q: NDArray[np.float64]) -> NDArray[np.float64]:
    out = q / np.linalg.norm(q, axis=1, keepdims=True)
    result: NDArray[np.float64] = np.where(out[:, :1] < 0.0, -out, out)
    return result


def _slerp_block(
    ts: NDArray[np.float64], qs: NDArray[np.float64], tq: NDArray[np.float64]
) -> NDArray[np.float64]:
    if qs.shape[0] == 1:
        out = np.repeat(qs, tq.shape[0], axis=0)
    else:
        i = np.clip(np.searchsorted(ts, tq, side="right") - 1, 0, ts.shape[0] - 2)
        u = np.clip((tq - ts[i]) / (ts[i + 1] - ts[i]), 0.0, 1.0)[:, None]
        q0 = qs[i]
        q1 = qs[i + 1]
        dot = np.sum(q0 * q1, axis=1, keepdims=True)
        q1 = np.where(dot < 0.0, -q1, q1)
        dot = np.abs(dot)
        # angle between q0 and q1 from atan2 (accurate for tiny angles, unlike arccos)
        theta = np.arctan2(np.linalg.norm(q1 - dot * q0, axis=1, keepdims=True), dot)
        sin_t = np.sin(theta)
        small = sin_t < 1e-12
        safe = np.where(small, 1.0, sin_t)
        w0 = np.where(small, 1.0 - u, np.sin((1.0 - u) * theta) / safe)
        w1 = np.where(small, u, np.sin(u * theta) / safe)
        out = w0 * q0 + w1 * q1
    return _normalised_w_positive(out)


def gap_mask(
    t_src: NDArray[np.float64], t: NDArray[np.float64], max_gap: float | None
) -> tuple[NDArray[np.bool_], float]:
    """True where ``t`` lies inside the source's span and not inside a gap over ``max_gap``.

    Returns the mask and the gap threshold used (s).
    """
    if t_src.shape[0] < 2:
        return np.zeros(t.shape[0], dtype=bool), 0.0
    dt = np.diff(t_src)
    thr = max_gap if max_gap is not None else max(5.0 * float(np.median(dt)), 0.05)
    if same_times(t_src, t):  # every sample on a source stamp: none in a gap
        return np.ones(t.shape[0], dtype=bool), thr
    inside = (t >= t_src[0]) & (t <= t_src[-1])
    i = np.clip(np.searchsorted(t_src, t, side="right") - 1, 0, t_src.shape[0] - 2)
    ok = inside & (dt[i] <= thr)
    # a sample on a source stamp is never in a gap (t_src is sorted: a search finds it)
    j = np.minimum(np.searchsorted(t_src, t), t_src.shape[0] - 1)
    exact = t_src[j] == t
    return ok | (exact & inside), thr


def smoothed_derivative(
    t: NDArray[np.float64], y: NDArray[np.float64], window: float
) -> NDArray[np.float64]:
    """d/dt of ``(n, k)`` samples: ``numpy.gradient`` (second-order central differences,
    one-sided at the ends) per column, then a centred moving average over the odd number of
    samples nearest ``window`` seconds (edges padded with the end values). ``window <= 0``
    or fewer than 3 samples: the gradient alone.

    The average is a boxcar of ``k`` samples: a sinusoid of frequency ``f`` is scaled by
    ``sin(pi f k dt) / (k sin(pi f dt))`` (a 0.125 Hz figure-eight through a 0.1 s window at
    50 Hz: 1 - 1.3e-4), and white noise of the differences by ``1 / sqrt(k)``.
    """
    d = np.stack([np.gradient(y[:, j], t) for j in range(y.shape[1])], axis=1)
    if t.shape[0] < 3 or window <= 0:
        return d
    period = float(np.median(np.diff(t)))
    k = max(1, round(window / period))
    if k % 2 == 0:
        k += 1
    if k == 1:
        return d
    kernel = np.ones(k) / k
    pad = k // 2
    out = np.empty_like(d)
    for j in range(d.shape[1]):
        padded = np.pad(d[:, j], pad, mode="edge")
        out[:, j] = np.convolve(padded, kernel, mode="valid")
    return out


def derive_velocity(
    t: NDArray[np.float64], p: NDArray[np.float64], window: float
) -> NDArray[np.float64]:
    """Velocity from position: :func:`smoothed_derivative` (``numpy.gradient`` then a centred
    moving average of ``window`` s)."""
    return smoothed_derivative(t, p, window)


def derive_specific_force(
    t: NDArray[np.float64], v: NDArray[np.float64], q: NDArray[np.float64], window: float
) -> NDArray[np.float64]:
    """What an accelerometer would read, from world velocity and attitude (NED/FRD):
    ``f = R^T (dv/dt - g e3)``, the derivative by :func:`smoothed_derivative` over ``window``
    seconds. For a log without an IMU (motion capture only); it carries the smoothing's lag
    and attenuation and none of an accelerometer's own offset."""
    a = smoothed_derivative(t, v, window)
    a[:, 2] -= G
    out: NDArray[np.float64] = np.einsum("nji,nj->ni", quat_to_rot(q), a)
    return out


def band_rms(
    t: NDArray[np.float64],
    e: NDArray[np.float64],
    bands: Sequence[tuple[float, float]],
    rate: float = 100.0,
) -> list[float | None]:
    """The RMS (units of ``e``) of the ``(n, k)`` series ``e`` in each frequency band (Hz).

    ``e`` is resampled onto a uniform ``rate`` grid over ``[t[0], t[-1]]``, its one-sided power
    spectral density summed over the ``k`` components is estimated by Welch's method (Hann
    windows of up to 2048 samples, half overlap, no detrending: the mean error is in the
    lowest band), and each band's RMS is the square root of the PSD integrated over
    ``[lo, hi)``. Summed over bands covering ``[0, rate / 2]`` the squares give the mean square
    of ``e`` up to the window's leakage. A band above the series' own Nyquist frequency (half
    its median sample rate) or narrower than the frequency resolution is None.
    """
    from scipy.signal import welch

    if t.shape[0] < 16:
        return [None for _ in bands]
    grid = np.arange(t[0], t[-1], 1.0 / rate)
    y = interp_linear(t, e, grid).reshape(grid.shape[0], -1)
    nper = min(2048, grid.shape[0])
    f, pxx = welch(y, fs=rate, window="hann", nperseg=nper, detrend=False, axis=0)
    psd = pxx.sum(axis=1)
    df = float(f[1] - f[0])
    nyq = 0.5 / float(np.median(np.diff(t)))
    out: list[float | None] = []
    for lo, hi in bands:
        sel = (f >= lo) & (f < hi)
        if hi > nyq * 1.001 or hi - lo < df or not sel.any():
            out.append(None)
            continue
        out.append(float(np.sqrt(np.sum(psd[sel]) * df)))
    return out
