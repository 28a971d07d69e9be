"""The fleet section: one row per recorded flight (errors as rows), drift flags and the figure
of D per flight; the rows and the drift check are given (``quadlog.pipeline.fleet`` makes
them)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from quadlog.report import figures

__all__ = ["fleet_section"]


def _not_determined(r: dict[str, Any]) -> str:
    why = r.get("not_determined")
    return f"ok; not determined: {why}" if why else "ok"


def fleet_section(
    rows: Sequence[dict[str, Any]], drift: Sequence[dict[str, Any]]
) -> dict[str, Any]:
    """A report section from the fleet table's ``rows`` (one per log, errors included) and the
    ``drift`` check's entries (``log``, ``drift``, ``detail``)."""
    by_log = {d["log"]: d for d in drift}

    def fmt(r: dict[str, Any], k: str) -> str:
        v = r.get(k)
        if v is None:
            return "-"
        lo, hi = r.get(f"{k}_lo"), r.get(f"{k}_hi")
        return f"{v:.4f}" + ("" if lo is None else f" [{lo:.4f}, {hi:.4f}]")

    def wind(r: dict[str, Any]) -> str:
        for pre, what in (("wso_wind", "WSO"), ("wind", "fit")):
            x, y = r.get(f"{pre}_x"), r.get(f"{pre}_y")
            if x is not None and y is not None:
                frac = r.get("wso_unsettled_fraction") if pre == "wso_wind" else None
                late = f", {100 * frac:.0f} % unsettled" if frac is not None and frac > 0.02 else ""
                return f"{x:+.2f}, {y:+.2f} ({what}{late})"
        return "-"

    table_rows = [
        [
            Path(str(r["log"])).name,
            str(r.get("vehicle") or "-"),
            fmt(r, "d1"),
            fmt(r, "d2"),
            wind(r),
            "drift: " + by_log[r["log"]]["detail"]
            if by_log.get(r["log"], {}).get("drift")
            else (r.get("error") or _not_determined(r)),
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
