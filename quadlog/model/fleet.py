"""The fleet table's types: one row per recorded flight (errors as rows) and the drift check's
verdicts. A row is a table row (it goes to ``fleet.parquet`` and back), so it is a TypedDict:
every key is checked by the type checker wherever a row is read or written, and a renamed key
breaks loudly, not silently. ``quadlog.pipeline.fleet`` makes them; the report reads them."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, Literal, TypedDict

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["DriftFlag", "FleetRow", "d_of", "fleet_frame"]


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

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def fleet_frame(rows: list[FleetRow]) -> pd.DataFrame:
    """The rows as a DataFrame (``log`` first, then the columns in name order)."""
    import pandas as pd

    cols = sorted({k for r in rows for k in r}, key=lambda k: (k != "log", k))
    return pd.DataFrame([{c: r.get(c) for c in cols} for r in rows], columns=cols)
