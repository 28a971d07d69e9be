"""Which identified numbers a user may act on: the verdicts applied to every reported fit.

A number is reported only when the data determine it; otherwise it is ``None`` with the
reason, and the raw figure is kept apart (the caller puts it under ``raw``; a wind's reason
does not repeat the raw wind, so that no console line shows it as if it were one). Two
verdicts:

- an **axis the model does not fit**: a negative drag coefficient (no physical drag is), or an
  accelerometer offset beyond what an accelerometer can have (``max_offset``, m/s^2). Its
  coefficients and offsets are not reported and enter no export.
- a **wind component not determined**: its 95 % interval is wider than ``+-max_wind_ci``
  (m/s), the horizontal wind is faster than ``max_wind_horizontal`` or the vertical one than
  ``max_wind_vertical`` (physical bounds, m/s), it is unobservable (the axes it comes from are
  not fitted or do not fit), or the flight's airspeed extrapolates more than ``extrapolation``
  beyond a calibrated airspeed range (once a calibrated model provides one).

Numerics only: plain numbers in, reasons out (no I/O).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

__all__ = ["Plausibility", "axis_misfit", "wind_undetermined"]


@dataclasses.dataclass(frozen=True)
class Plausibility:
    """Bounds of what is reported (SI units)."""

    max_wind_ci: float = 5.0  # m/s: half-width of the 95 % interval
    max_wind_horizontal: float = 25.0  # m/s: horizontal wind speed
    max_wind_vertical: float = 5.0  # m/s: |vertical wind|
    max_offset: float = 1.5  # m/s^2: accelerometer offset per axis
    extrapolation: float = 0.25  # beyond the calibrated airspeed range (fraction)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                msg = f"{f.name} must be a positive number, got {v!r}"
                raise ValueError(msg)


def axis_misfit(
    axis: int,
    d: float | None,
    c: float | None,
    offsets: Sequence[float | None],
    bounds: Plausibility,
    d_ci95: Sequence[float] | None = None,
) -> str | None:
    """Why the model does not fit body axis ``axis`` (0, 1, 2), or None when it may.

    ``d`` the linear coefficient (1/s) with its 95 % interval ``d_ci95``, ``c`` the quadratic
    one (1/m, None without it), ``offsets`` the fitted accelerometer offset of this axis in
    each log (m/s^2)."""
    name = "xyz"[axis]
    if d is not None and d < 0:
        if d_ci95 is not None and d_ci95[1] >= 0:
            return (
                f"the model does not fit axis {name}: d{axis + 1} = {d:.3g} 1/s is below "
                f"zero (its 95 % interval {d_ci95[0]:.3g} .. {d_ci95[1]:.3g} reaches zero): "
                "no drag measurable on this axis"
            )
        return (
            f"the model does not fit axis {name}: d{axis + 1} = {d:.3g} 1/s is negative, "
            "which no drag is (thrust lag, unmodelled forces or wrong frames)"
        )
    if c is not None and c < 0:
        return (
            f"the model does not fit axis {name}: c{axis + 1} = {c:.3g} 1/m is negative, "
            "which no drag is"
        )
    for k, b in enumerate(offsets):
        if b is not None and abs(b) > bounds.max_offset:
            where = f" in log {k}" if len(offsets) > 1 else ""
            return (
                f"the model does not fit axis {name}: its accelerometer offset{where} "
                f"({b:+.2f} m/s^2) is beyond what an accelerometer can have "
                f"(+-{bounds.max_offset:g} m/s^2)"
            )
    return None


def wind_undetermined(
    wind: Sequence[float | None],
    ci95: Sequence[Sequence[float] | None],
    unobservable: Sequence[str | None],
    bounds: Plausibility,
    airspeed_max: float | None = None,
    calibrated_airspeed: tuple[float, float] | None = None,
) -> list[str | None]:
    """Per world component (x, y, z: NED, m/s) why the wind is not determined, or None.

    ``unobservable`` gives, per component, a reason it cannot be estimated (None: it can).
    ``airspeed_max`` (m/s) and ``calibrated_airspeed`` (the ``(low, high)`` airspeed range a
    calibrated drag model was fitted over) add the extrapolation verdict when both are known.
    """
    out: list[str | None] = [None, None, None]
    for j in range(3):
        if unobservable[j] is not None:
            out[j] = f"unobservable: {unobservable[j]}"
        elif wind[j] is None:
            out[j] = "not estimated"
    for j in range(3):
        ci = ci95[j]
        if out[j] is None and ci is not None:
            half = 0.5 * (ci[1] - ci[0])
            if not math.isfinite(half) or half > bounds.max_wind_ci:
                out[j] = (
                    f"its 95 % interval is +-{half:.1f} m/s, wider than "
                    f"+-{bounds.max_wind_ci:g} m/s"
                )
    wx, wy, wz = wind
    if wx is not None and wy is not None:
        speed = math.hypot(wx, wy)
        if not speed <= bounds.max_wind_horizontal:
            why = (
                "the fitted horizontal wind is faster than the physical bound "
                f"({bounds.max_wind_horizontal:g} m/s)"
            )
            out[0] = out[0] or why
            out[1] = out[1] or why
    if wz is not None and out[2] is None and not abs(wz) <= bounds.max_wind_vertical:
        out[2] = (
            "the fitted vertical wind is beyond the physical bound "
            f"(+-{bounds.max_wind_vertical:g} m/s)"
        )
    if airspeed_max is not None and calibrated_airspeed is not None:
        hi = calibrated_airspeed[1]
        if airspeed_max > (1.0 + bounds.extrapolation) * hi:
            why = (
                f"the flight's airspeed (up to {airspeed_max:.1f} m/s) extrapolates more than "
                f"{bounds.extrapolation:.0%} beyond the calibrated range (up to {hi:.1f} m/s)"
            )
            out = [o or why for o in out]
    return out
