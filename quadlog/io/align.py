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
from typing import Any

import numpy as np
from numpy.typing import NDArray

from quadlog.core.signal import (
    BLOCK,
    by_rows,
    derive_velocity,
    gap_mask,
    interp_linear,
    slerp,
)
from quadlog.errors import InvalidValueError

__all__ = [
    "BLOCK",
    "MAX_RATE_HZ",
    "AlignSettings",
    "CleanStamps",
    "by_rows",
    "clean_stamps",
    "derive_velocity",
    "gap_mask",
    "gaps",
    "interp_linear",
    "previous_sample",
    "slerp",
    "window_mean",
]


MAX_RATE_HZ = 10_000.0
"""The highest resampling rate a map may ask for (a one-hour log at it is 36 M samples)."""


@dataclasses.dataclass(frozen=True)
class AlignSettings:
    """Parameters of the alignment (all recorded in the FlightLog's metadata)."""

    stamps: str = "header"  # "header" or "log_time"
    rate: float | None = None  # Hz; None: the pose source's own stamps
    max_gap: float | None = None  # s; None: 5 x the source's median period (>= 0.05 s)
    min_coverage: float = 0.8  # optional sources covering less of the pose span are left out
    velocity_window: float = 0.05  # s, moving average for the derived velocity
    frame_check: bool = True  # refuse a log whose frames physics contradicts (see open_log)

    def __post_init__(self) -> None:
        """Types and ranges, checked where the settings come in (a map's ``[align]`` table)."""

        def num(key: str, lo: float, hi: float, unit: str) -> None:
            v = getattr(self, key)
            ok = isinstance(v, int | float) and not isinstance(v, bool) and lo < v <= hi
            if not ok:
                raise InvalidValueError(
                    f"[align] {key}", f"must be a number in ({lo:g}, {hi:g}] {unit}, got {v!r}"
                )

        if self.stamps not in ("header", "log_time"):
            raise InvalidValueError(
                "[align] stamps", f"must be header or log_time, got {self.stamps!r}"
            )
        if self.rate is not None:
            num("rate", 0.0, MAX_RATE_HZ, "Hz")
        if self.max_gap is not None:
            num("max_gap", 0.0, 3600.0, "s")
        num("min_coverage", 0.0, 1.0, "(a fraction)")
        if not isinstance(self.frame_check, bool):
            raise InvalidValueError(
                "[align] frame_check", f"must be true or false, got {self.frame_check!r}"
            )
        v = self.velocity_window
        if isinstance(v, bool) or not isinstance(v, int | float) or not 0.0 <= v <= 10.0:
            raise InvalidValueError(
                "[align] velocity_window", f"must be a number in [0, 10] s, got {v!r}"
            )

    @classmethod
    def from_table(cls, table: dict[str, Any]) -> AlignSettings:
        """From a map's ``[align]`` table: unknown keys are refused, naming the known ones."""
        known = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(table) - set(known))
        if unknown:
            raise InvalidValueError(
                f"[align] {unknown[0]}", f"unknown key; known: {', '.join(known)}"
            )
        return cls(**table)

    def to_dict(self) -> dict[str, object]:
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


def window_mean(
    ts: NDArray[np.float64], y: NDArray[np.float64], t: NDArray[np.float64], half: float
) -> NDArray[np.float64]:
    """Mean of the ``(n, k)`` samples in ``[t - half, t + half)``: a source much faster than the
    time base, averaged instead of picked; linear interpolation where a window holds none."""
    lo = np.searchsorted(ts, t - half, side="left")
    hi = np.searchsorted(ts, t + half, side="left")
    cs = np.concatenate([np.zeros((1, y.shape[1])), np.cumsum(y, axis=0)])
    count = (hi - lo)[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = (cs[hi] - cs[lo]) / count
    lin = interp_linear(ts, y, t)
    out: NDArray[np.float64] = np.where(count > 0, mean, lin)
    return out


def previous_sample(
    ts: NDArray[np.float64], t: NDArray[np.float64], stale_after: float
) -> tuple[NDArray[np.intp], NDArray[np.bool_]]:
    """Zero-order hold: per time ``t`` the index of the latest sample at or before it, and
    whether there is one no older than ``stale_after`` seconds (else "not published")."""
    i = np.searchsorted(ts, t, side="right") - 1
    have = i >= 0
    ic = np.clip(i, 0, None)
    fresh = have & ((t - ts[ic]) <= stale_after)
    return ic, fresh


def gaps(t: NDArray[np.float64], factor: float = 5.0) -> list[dict[str, float]]:
    """The intervals of ``t`` longer than ``factor`` times its median interval."""
    if t.shape[0] < 3:
        return []
    dt = np.diff(t)
    limit = factor * float(np.median(dt))
    return [
        {"t_start": float(t[k]), "t_end": float(t[k + 1]), "duration_s": float(dt[k])}
        for k in np.flatnonzero(dt > limit)
    ]
