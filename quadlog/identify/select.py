"""Which samples of a FlightLog an identification may use, and why the others were left out."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from quadlog.conventions import G

__all__ = ["Selection", "select_samples"]


@dataclasses.dataclass(frozen=True)
class Selection:
    mask: NDArray[np.bool_]
    counts: dict[str, int]  # samples removed by each criterion (a sample can fail several)
    notes: list[str]

    def to_dict(self) -> dict[str, object]:
        return {
            "kept": int(self.mask.sum()),
            "total": int(self.mask.size),
            "removed_by": dict(self.counts),
            "notes": list(self.notes),
        }


def select_samples(
    cols: dict[str, NDArray[np.float64]],
    mass: float | None,
    *,
    min_speed: float = 0.0,
    windows: Sequence[tuple[float, float]] = (),
    min_height: float = 0.3,
) -> Selection:
    """Airborne samples (thrust above half the hover thrust, or height above the lowest point
    plus ``min_height``), valid position/velocity where the log has validity flags, ground
    speed at least ``min_speed``, inside ``windows`` (seconds) when given."""
    t = cols["t"]
    n = t.shape[0]
    mask = np.ones(n, dtype=bool)
    counts: dict[str, int] = {}
    notes: list[str] = []

    def apply(name: str, ok: NDArray[np.bool_]) -> None:
        nonlocal mask
        counts[name] = int(np.count_nonzero(mask & ~ok))
        mask &= ok

    if "thrust" in cols and mass is not None:
        apply("not airborne (thrust < 0.5 m g)", cols["thrust"] > 0.5 * mass * G)
    elif "thrust_normalized" in cols:
        thr = cols["thrust_normalized"]
        apply("not airborne (normalised thrust < 40 % of its median)", thr > 0.4 * np.median(thr))
    else:
        z = cols["p_z"]
        ground = float(np.max(z))  # NED: the lowest point has the largest z
        apply(
            f"not airborne (less than {min_height} m above the lowest point)",
            z < ground - min_height,
        )
        notes.append("no thrust: airborne samples chosen by height above the lowest point")
    for flag in ("valid_xy", "valid_v_xy", "valid_z", "valid_v_z"):
        if flag in cols:
            apply(f"flagged invalid by the autopilot ({flag} = 0)", cols[flag] > 0.5)
    if "dead_reckoning" in cols:
        apply("dead reckoning", cols["dead_reckoning"] < 0.5)
    if min_speed > 0:
        speed = np.sqrt(cols["v_x"] ** 2 + cols["v_y"] ** 2 + cols["v_z"] ** 2)
        apply(f"ground speed below {min_speed} m/s", speed >= min_speed)
    if windows:
        inside = np.zeros(n, dtype=bool)
        for a, b in windows:
            inside |= (t >= a) & (t <= b)
        apply("outside the time windows", inside)
    return Selection(mask, counts, notes)
