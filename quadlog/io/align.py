"""Alignment: per-topic series at native rates onto one time base, as a FlightLog.

Every step is explicit and recorded in the log's metadata (``extra["alignment"]``):

- **Stamps.** Each source uses its header stamps (``stamps = "header"``, the default) or its
  log (receive) times. Stamps are sorted; out-of-order samples are counted and sorted into
  place; samples with a duplicate stamp are dropped (the first kept) and counted.
- **Time base.** The stamps of the pose source (or a uniform grid at ``rate`` Hz over it),
  cropped to the span every used source covers (an optional source that covers less than
  ``min_coverage`` of the pose span is left out, with a warning, instead of cropping).
- **Interpolation.** Vectors linearly; attitudes by spherical linear interpolation.
- **Gaps.** A time-base sample that falls inside a gap of a source longer than ``max_gap``
  (default: 5 times that source's median period, at least 0.05 s) is dropped and counted;
  nothing is interpolated across a long gap.
- **Derived velocity.** Without a velocity source, velocity is the derivative of position
  (``numpy.gradient`` over the time base) smoothed by a centred moving average of
  ``velocity_window`` seconds, and the columns are marked derived.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "BLOCK",
    "AlignSettings",
    "CleanStamps",
    "by_rows",
    "clean_stamps",
    "derive_velocity",
    "gap_mask",
    "interp_linear",
    "slerp",
]


#: Rows per block of the row-wise steps (bounded temporaries; same values as one pass).
BLOCK = 1 << 16


def by_rows(fn: Callable[..., NDArray[Any]], *arrays: NDArray[Any]) -> NDArray[Any]:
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


@dataclasses.dataclass(frozen=True)
class AlignSettings:
    """Parameters of the alignment (all recorded in the FlightLog's metadata)."""

    stamps: str = "header"  # "header" or "log_time"
    rate: float | None = None  # Hz; None: the pose source's own stamps
    max_gap: float | None = None  # s; None: 5 x the source's median period (>= 0.05 s)
    min_coverage: float = 0.8  # optional sources covering less of the pose span are left out
    velocity_window: float = 0.05  # s, moving average for the derived velocity

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class CleanStamps:
    """Sorted, de-duplicated stamps (s) and the index of each kept sample."""

    t: NDArray[np.float64]
    index: NDArray[np.int64]
    n_out_of_order: int
    n_duplicates: int


def clean_stamps(stamp_ns: NDArray[np.int64], t0_ns: int) -> CleanStamps:
    """Sort by stamp (stable) and drop repeated stamps, keeping the first."""
    s = np.asarray(stamp_ns, dtype=np.int64)
    n_ooo = int(np.count_nonzero(np.diff(s) < 0)) if s.size > 1 else 0
    order = np.argsort(s, kind="stable")
    ss = s[order]
    keep = np.ones(ss.shape[0], dtype=bool)
    if ss.size > 1:
        keep[1:] = np.diff(ss) != 0
    n_dup = int(ss.shape[0] - np.count_nonzero(keep))
    idx = order[keep]
    t = (ss[keep] - t0_ns).astype(np.float64) / 1e9
    return CleanStamps(t, idx.astype(np.int64), n_ooo, n_dup)


def interp_linear(
    t_src: NDArray[np.float64], y: NDArray[np.float64], t: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Linear interpolation of ``(n,)`` or ``(n, k)`` samples onto ``t``."""
    y = np.asarray(y, dtype=np.float64)
    if y.ndim == 1:
        return np.interp(t, t_src, y)
    return np.stack([np.interp(t, t_src, y[:, j]) for j in range(y.shape[1])], axis=1)


def slerp(
    t_src: NDArray[np.float64], q: NDArray[np.float64], t: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Spherical linear interpolation of ``(n, 4)`` unit quaternions (scalar first) onto ``t``.

    Consecutive source quaternions are first made sign-continuous (``q`` and ``-q`` are the
    same attitude), so interpolation follows the short arc. The result has ``w >= 0``.
    """
    qq = by_rows(_unit, np.asarray(q, dtype=np.float64))
    flip = np.cumsum(np.r_[0, (np.sum(qq[1:] * qq[:-1], axis=1) < 0).astype(np.int64)]) % 2
    qq = by_rows(_flipped, qq, flip)
    return by_rows(lambda tt: _slerp_at(t_src, qq, tt), t)


def _unit(q: NDArray[np.float64]) -> NDArray[np.float64]:
    out: NDArray[np.float64] = q / np.linalg.norm(q, axis=1, keepdims=True)
    return out


def _flipped(q: NDArray[np.float64], flip: NDArray[np.int64]) -> NDArray[np.float64]:
    return np.where(flip[:, None] == 1, -q, q)


def _slerp_at(
    t_src: NDArray[np.float64], qq: NDArray[np.float64], t: NDArray[np.float64]
) -> NDArray[np.float64]:
    n = qq.shape[0]
    if n == 1:
        out = np.repeat(qq, t.shape[0], axis=0)
    else:
        i = np.clip(np.searchsorted(t_src, t, side="right") - 1, 0, n - 2)
        h = t_src[i + 1] - t_src[i]
        u = np.clip((t - t_src[i]) / np.where(h > 0, h, 1.0), 0.0, 1.0)
        a = qq[i]
        b = qq[i + 1]
        cos = np.clip(np.sum(a * b, axis=1), -1.0, 1.0)
        ang = np.arccos(cos)
        small = ang < 1e-9
        sin = np.where(small, 1.0, np.sin(ang))
        wa = np.where(small, 1.0 - u, np.sin((1.0 - u) * ang) / sin)
        wb = np.where(small, u, np.sin(u * ang) / sin)
        out = wa[:, None] * a + wb[:, None] * b
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    return np.where(out[:, :1] < 0.0, -out, out)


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
    inside = (t >= t_src[0]) & (t <= t_src[-1])
    i = np.clip(np.searchsorted(t_src, t, side="right") - 1, 0, t_src.shape[0] - 2)
    ok = inside & (dt[i] <= thr)
    # a sample on a source stamp is never in a gap (t_src is sorted: a search finds it)
    j = np.minimum(np.searchsorted(t_src, t), t_src.shape[0] - 1)
    exact = t_src[j] == t
    return ok | (exact & inside), thr


def derive_velocity(
    t: NDArray[np.float64], p: NDArray[np.float64], window: float
) -> NDArray[np.float64]:
    """Velocity from position: ``numpy.gradient`` then a centred moving average of ``window`` s."""
    v = np.stack([np.gradient(p[:, j], t) for j in range(3)], axis=1)
    if t.shape[0] < 3 or window <= 0:
        return v
    period = float(np.median(np.diff(t)))
    k = max(1, round(window / period))
    if k % 2 == 0:
        k += 1
    if k == 1:
        return v
    kernel = np.ones(k) / k
    pad = k // 2
    out = np.empty_like(v)
    for j in range(3):
        padded = np.pad(v[:, j], pad, mode="edge")
        out[:, j] = np.convolve(padded, kernel, mode="valid")
    return out
