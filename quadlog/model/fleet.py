"""The fleet table's types: one row per recorded flight (errors as rows) and the drift check's
verdicts. A row is a table row (it goes to ``fleet.parquet`` and back), so it is a TypedDict:
every key is checked by the type checker wherever a row is read or written, and a renamed key
breaks loudly, not silently. ``quadlog.pipeline.fleet`` makes them; the report reads them."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import TYPE_CHECKING, Literal, TypedDict

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["DriftFlag", "FleetRow", "d_of", "drift_check", "fleet_frame"]


class FleetRow(TypedDict, total=False):
    """One log of a fleet: who flew and when, D (or the calibrated model) with intervals, the
    wind, fit quality, warnings; only ``log``, ``vehicle``, ``start_time_ns`` and ``error``
    are always there (a log that failed has little else). None where not determined."""

    log: str
    vehicle: str | None
    vehicle_source: str | None
    start_time_ns: int | None
    start_time_source: str | None
    error: str | None
    warnings: str
    kind: str  # drag, calibration or model_wind
    model_form: str | None
    d1: float | None
    d2: float | None
    d3: float | None
    d1_lo: float | None
    d1_hi: float | None
    d2_lo: float | None
    d2_hi: float | None
    d3_lo: float | None
    d3_hi: float | None
    raw_d1: float | None
    raw_d2: float | None
    raw_d3: float | None
    c1: float | None
    c2: float | None
    wind_x: float | None
    wind_y: float | None
    wind_z: float | None
    raw_wind_x: float | None
    raw_wind_y: float | None
    raw_wind_z: float | None
    not_determined: str
    known_wind: str | None
    axes: str
    r2_x: float | None
    r2_y: float | None
    n_samples: int
    wso_wind_x: float | None
    wso_wind_y: float | None
    wso_wind_z: float | None
    raw_wso_wind_x: float | None
    raw_wso_wind_y: float | None
    raw_wso_wind_z: float | None
    wso_not_determined: str
    wso_unsettled_fraction: float | None
    replay_error: str | None
    replay_thrust_source: str | None
    replay_warnings: str


def d_of(
    row: FleetRow, axis: Literal["d1", "d2"]
) -> tuple[float | None, float | None, float | None]:
    """``(value, lo, hi)`` of one drag coefficient of a row (its 95 % interval)."""
    if axis == "d1":
        return row.get("d1"), row.get("d1_lo"), row.get("d1_hi")
    return row.get("d2"), row.get("d2_lo"), row.get("d2_hi")


@dataclasses.dataclass(frozen=True)
class DriftFlag:
    """The drift check's verdict on one flight of one vehicle."""

    vehicle: str
    log: str
    drift: bool
    detail: str

    def to_dict(self) -> dict[str, object]:
        return dataclasses.asdict(self)


def fleet_frame(rows: list[FleetRow]) -> pd.DataFrame:
    """The rows as a DataFrame (``log`` first, then the columns in name order)."""
    import pandas as pd

    cols = sorted({k for r in rows for k in r}, key=lambda k: (k != "log", k))
    return pd.DataFrame([{c: r.get(c) for c in cols} for r in rows], columns=cols)


def drift_check(rows: Sequence[FleetRow], z: float = 3.0) -> list[DriftFlag]:
    """Per vehicle, in time order: a flight whose d1 or d2 leaves the interval of the vehicle's
    pooled estimate from the earlier flights by more than ``z`` combined standard errors.

    Only flights of one known vehicle are compared (a row without a vehicle joins none), and
    only flights with a start time (the log's own clock), in that order: "earlier" needs a
    clock. A vehicle's flights without one are listed, not checked."""
    import numpy as np

    out: list[DriftFlag] = []
    ok = [
        r
        for r in rows
        if r.get("error") is None
        and r.get("vehicle") is not None
        and (r.get("d1") is not None or r.get("d2") is not None)
    ]
    for veh in sorted({str(r.get("vehicle")) for r in ok}):
        mine = [r for r in ok if str(r.get("vehicle")) == veh]
        for r in mine:
            if not r.get("start_time_ns"):
                out.append(
                    DriftFlag(
                        veh, r["log"], False, "not checked: the log has no start time, so no order"
                    )
                )
        flights = sorted(
            (r for r in mine if r.get("start_time_ns")),
            key=lambda r: (int(r.get("start_time_ns") or 0), r["log"]),
        )
        for k in range(1, len(flights)):
            cur = flights[k]
            prev = flights[:k]
            flags = []
            for name in ("d1", "d2"):
                v, lo, hi = d_of(cur, name)
                prev_n = [d_of(p, name) for p in prev if d_of(p, name)[0] is not None]
                if v is None or lo is None or hi is None or not prev_n:
                    continue  # not determined on this flight or on every earlier one
                sd = [(float(ph or 0.0) - float(pl or 0.0)) / 3.92 for _, pl, ph in prev_n]
                w = np.array([1 / max(x, 1e-9) ** 2 for x in sd])
                pooled = float(np.sum(w * np.array([pv for pv, _, _ in prev_n])) / w.sum())
                se_pool = float(1 / np.sqrt(w.sum()))
                se_cur = (hi - lo) / 3.92
                score = (v - pooled) / float(np.hypot(se_pool, se_cur))
                if abs(score) > z:
                    flags.append(f"{name} {v:.3f} vs {pooled:.3f} before (z = {score:+.1f})")
            out.append(DriftFlag(veh, cur["log"], bool(flags), "; ".join(flags)))
    return out
