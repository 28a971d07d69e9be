"""RMSE tables: the paper's eq. (28) per log, medians over repeats, and Fig. 7's improvement.

``mu = sqrt(mean ||p - p_d||^2)`` over the metric window (the true position when a simulated
log carries it, else the logged one), per log; per group (scenario by default) and method the
median over repeats (as the paper keeps the median of three runs); and the improvement of the
proposed method over each compared one, ``(mu_proposed - mu_compared) / mu_compared * 100 %``
(negative = better).

A simulated run that diverged (its log's metadata says when and why) has no tracking RMSE: its
row keeps ``rmse_m`` null with the reason and the figure up to the divergence under
``raw_rmse_m``; the medians leave it out and each group counts such runs per method
(``diverged``). A method whose every run diverged has a null median.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from quadlog.errors import InvalidValueError
from quadlog.model.flightlog import FlightLog

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["RmseError", "RmseTable", "log_rmse", "log_row", "rmse_table", "table_from_rows"]

_PROPOSED_ORDER = ("wso", "drag_utilization")


class RmseError(InvalidValueError):
    """Bad input to rmse: names the value or file and the reason."""


def log_rmse(log: FlightLog, start: float | None = None) -> tuple[float, str, float]:
    """``(rmse, position source, window start)`` for one log."""
    if not log.has("p_d"):
        raise RmseError(
            log.source or "log",
            "no setpoints (p_d_x, p_d_y, p_d_z): RMSE needs the desired trajectory",
        )
    s = start if start is not None else float(log.meta.extra.get("metric_start", 0.0) or 0.0)
    sel = log.t >= s
    if not sel.any():
        raise RmseError(
            log.source or "log", f"no samples at or after t = {s} s (it ends at {log.t[-1]:.2f} s)"
        )
    truth = "p_true_x" in log
    p = log.vec("p_true") if truth else log.p
    e = p[sel] - log.vec("p_d")[sel]
    return float(np.sqrt(np.mean(np.sum(e * e, axis=1)))), ("true" if truth else "logged"), s


@dataclasses.dataclass
class RmseTable:
    rows: list[dict[str, Any]]  # one per log
    groups: list[dict[str, Any]]  # one per group: medians per method and improvements

    def to_dict(self) -> dict[str, Any]:
        return {
            "logs": self.rows,
            "groups": self.groups,
            "definition": "eq. (28): sqrt(mean ||p - p_d||^2) over the metric window; "
            "median over repeats; improvement (mu_pro - mu_com)/mu_com x 100",
        }

    def to_frame(self) -> pd.DataFrame:
        import pandas as pd

        return pd.DataFrame(self.rows)


def log_row(log: FlightLog, start: float | None = None) -> dict[str, Any]:
    """The table's row for one log (a per-run metric: computed where the log is)."""
    ex = log.meta.extra
    if ex.get("diverged"):
        at = ex.get("diverged_at_s")
        when = f" at t = {float(at):.2f} s" if isinstance(at, int | float) else ""
        s = start if start is not None else float(ex.get("metric_start", 0.0) or 0.0)
        mu_raw: float | None = None
        src = "true" if "p_true_x" in log else "logged"
        if log.has("p_d") and bool(np.any(log.t >= s)):
            mu_raw = log_rmse(log, start)[0]  # up to the divergence: not a tracking figure
        return {
            "log": log.source,
            "scenario": log.meta.scenario,
            "vehicle": log.meta.vehicle,
            "method": log.meta.method or "logged",
            "seed": log.meta.seed,
            "rmse_m": None,
            "position": src,
            "window_start_s": s,
            "duration_s": log.duration,
            "diverged": True,
            "diverged_at_s": at,
            "divergence_cause": ex.get("divergence_cause"),
            "rmse_reason": f"the run diverged{when} ({ex.get('divergence_cause')})",
            "raw_rmse_m": mu_raw,
        }
    mu, src, s = log_rmse(log, start)
    return {
        "log": log.source,
        "scenario": log.meta.scenario,
        "vehicle": log.meta.vehicle,
        "method": log.meta.method or "logged",
        "seed": log.meta.seed,
        "rmse_m": mu,
        "position": src,
        "window_start_s": s,
        "duration_s": log.duration,
        "diverged": False,
    }


def rmse_table(
    logs: Sequence[FlightLog],
    group_by: str = "scenario",
    proposed: str | None = None,
    start: float | None = None,
) -> RmseTable:
    """RMSE of each log, and per group the median per method and the improvements."""
    _check_group_by(group_by)  # before any log is measured
    return table_from_rows([log_row(lg, start) for lg in logs], group_by, proposed)


def _check_group_by(group_by: str) -> None:
    if group_by not in ("scenario", "vehicle", "none"):
        raise RmseError("--group-by", f"must be scenario, vehicle or none, got {group_by!r}")


def table_from_rows(
    rows: Sequence[dict[str, Any]], group_by: str = "scenario", proposed: str | None = None
) -> RmseTable:
    """The table from per-log rows (``log_row``), wherever they were computed."""
    _check_group_by(group_by)
    rows = list(rows)
    if proposed is not None:
        have = sorted({str(r["method"]) for r in rows})
        if proposed not in have:
            raise RmseError(
                "--proposed",
                f"{proposed!r} is not a method of these logs (they have: {', '.join(have)})",
            )

    def keyf(r: dict[str, Any]) -> str:
        return "all" if group_by == "none" else str(r[group_by] or "unknown")

    groups = []
    for key in sorted({keyf(r) for r in rows}):
        members = [r for r in rows if keyf(r) == key]
        by_method: dict[str, list[float]] = {}
        n_div: dict[str, int] = {}
        for r in members:
            runs = by_method.setdefault(r["method"], [])
            n_div.setdefault(r["method"], 0)
            if r.get("diverged") or r["rmse_m"] is None:
                n_div[r["method"]] += 1
            else:
                runs.append(r["rmse_m"])
        med = {m: float(np.median(v)) for m, v in by_method.items() if v}
        pro = proposed if proposed in med else next((m for m in _PROPOSED_ORDER if m in med), None)
        impr = None
        if pro is not None and len(med) > 1:
            impr = {m: 100.0 * (med[pro] - v) / v for m, v in med.items() if m != pro and v > 0}
        groups.append(
            {
                "group": key,
                "median_rmse_m": med,
                "runs": {m: len(v) for m, v in by_method.items()},
                "diverged": n_div,
                "proposed": pro,
                "improvement_percent": impr,
            }
        )
    return RmseTable(rows, groups)
