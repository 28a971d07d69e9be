"""The fleet section: one row per recorded flight (errors as rows), drift flags and the figure
of D per flight; the rows and the drift check are given (``quadlog.pipeline.fleet`` makes
them)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from quadlog.model.fleet import DriftFlag, FleetRow, d_of
from quadlog.report import figures

if TYPE_CHECKING:
    from quadlog.report.sections.section import Section

__all__ = ["fleet_section"]


def _not_determined(r: FleetRow) -> str:
    why = r.get("not_determined")
    return f"ok; not determined: {why}" if why else "ok"


def fleet_section(rows: Sequence[FleetRow], drift: Sequence[DriftFlag]) -> Section:
    """A report section from the fleet table's ``rows`` (one per log, errors included) and the
    drift check's verdicts."""
    by_log = {d.log: d for d in drift}

    def fmt(r: FleetRow, k: Literal["d1", "d2"]) -> str:
        v, lo, hi = d_of(r, k)
        if v is None:
            return "-"
        return f"{v:.4f}" + ("" if lo is None or hi is None else f" [{lo:.4f}, {hi:.4f}]")

    def wind(r: FleetRow) -> str:
        frac = r.get("wso_unsettled_fraction")
        x, y = r.get("wso_wind_x"), r.get("wso_wind_y")
        if x is not None and y is not None:
            late = f", {100 * frac:.0f} % unsettled" if frac is not None and frac > 0.02 else ""
            return f"{x:+.2f}, {y:+.2f} (WSO{late})"
        x, y = r.get("wind_x"), r.get("wind_y")
        if x is not None and y is not None:
            return f"{x:+.2f}, {y:+.2f} (fit)"
        return "-"

    def status(r: FleetRow) -> str:
        flag = by_log.get(r["log"])
        if flag is not None and flag.drift:
            return "drift: " + flag.detail
        return r.get("error") or _not_determined(r)

    table_rows = [
        [
            Path(str(r["log"])).name,
            str(r.get("vehicle") or "-"),
            fmt(r, "d1"),
            fmt(r, "d2"),
            wind(r),
            status(r),
        ]
        for r in rows
    ]
    return {
        "heading": f"Fleet: {len(rows)} logs, {sum(r.get('error') is not None for r in rows)} "
        "with errors",
        "table": {
            "header": [
                "log",
                "vehicle",
                "d1 (1/s) [95 %]",
                "d2 (1/s) [95 %]",
                "wind x, y (m/s, NED)",
                "status",
            ],
            "rows": table_rows,
        },
        "svg": figures.to_svg(figures.fleet_drift(rows)),
        "caption": "D per flight with 95 % intervals, per vehicle in time order. Wind: the "
        "WSO replayed with the flight's own D (mean of the last 5 s; 'unsettled': the part of "
        "a constant wind its start-up transient still hides there), else the constant wind "
        "fitted with D.",
    }
