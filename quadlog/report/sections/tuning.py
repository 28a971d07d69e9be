"""The autopilot tuning section of one log: the drag-fusion parameters current -> recommended
(``quadlog tune``'s rows, with their 95 % intervals and reasons) and the wind over time: the
autopilot's logged estimate, the replica of its drag fusion with the current parameters, the
replica with the recommended ones, and the WSO. The fit and the replicas are
:mod:`quadlog.replay.dragfusion`'s; the caller passes their summary and columns in."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, SupportsFloat

import numpy as np
from numpy.typing import NDArray

from quadlog.report import figures

if TYPE_CHECKING:
    from quadlog.report.sections.section import Section, SectionFigure, SectionTable

__all__ = ["tuning_section", "tuning_table_rows"]

HEADING = "Autopilot tuning"


def _fmt(x: SupportsFloat | None) -> str:
    return "-" if x is None else f"{float(x):.4g}"


def tuning_table_rows(recommendation: Sequence[Mapping[str, Any]]) -> list[list[str]]:
    """The table rows of tune's rows (``name, unit, current, recommended, ci95, action,
    reason``): parameter, unit, current, recommended, 95 % interval, action, reason."""
    rows = []
    for r in recommendation:
        ci = r.get("ci95")
        rows.append(
            [
                str(r["name"]),
                str(r["unit"]),
                _fmt(r.get("current")),
                _fmt(r.get("recommended")),
                "" if ci is None else f"{_fmt(ci[0])} .. {_fmt(ci[1])}",
                str(r["action"]),
                str(r["reason"]),
            ]
        )
    return rows


def _compare_note(what: str, est: Mapping[str, Any]) -> list[str]:
    out = []
    for key, other, mean in (
        ("autopilot_wind", "the logged autopilot wind", "logged"),
        ("wso_wind", "the WSO", "WSO"),
    ):
        c = est.get(key)
        if not c:
            continue
        theirs = c["autopilot_mean" if key == "autopilot_wind" else "wso_mean"]
        out.append(
            f"{what} against {other} ({c['window']}): replica mean "
            + ", ".join(f"{x:+.2f}" for x in c["replica_mean"])
            + f", {mean} mean "
            + ", ".join(f"{x:+.2f}" for x in theirs)
            + ", RMS difference "
            + ", ".join(f"{x:.2f}" for x in c["rms_difference"])
            + " m/s (N, E)"
        )
    return out


def tuning_section(
    summary: Mapping[str, Any] | None,
    t: NDArray[np.float64] | None = None,
    columns: Mapping[str, NDArray[np.float64]] | None = None,
    *,
    name: str = "px4_drag",
    autopilot: NDArray[np.float64] | None = None,
    wso: NDArray[np.float64] | None = None,
    notes: Sequence[str] = (),
    reason: str | None = None,
) -> Section:
    """The section from a replica's summary (``DragFusionEstimate.to_dict()`` of ``name``, with
    its ``recommended`` run) and columns (``v_w_hat_<name>_{x,y}``,
    ``v_w_hat_<name>_recommended_{x,y}``), the autopilot's logged wind and the WSO's (N, 2;
    north, east), or the ``reason`` there is none."""
    if summary is None or t is None or columns is None:
        return {"heading": HEADING, "missing": reason or "not possible"}
    rec = summary.get("recommended")
    out_notes = list(notes)
    out_notes.append(
        f"replica of the autopilot's drag fusion: {summary['model']} at "
        f"{summary.get('air_density_kg_m3', 1.225):g} kg/m^3"
    )
    table: SectionTable | None = None
    if rec is not None:
        table = {
            "header": [
                "parameter",
                "unit",
                "current",
                "recommended",
                "95 % interval",
                "action",
                "reason",
            ],
            "rows": tuning_table_rows(rec["recommendation"]),
        }
        out_notes.append(
            "the recommended run uses what each row says: a set value, 0 where disabled, the "
            "current value where kept"
        )
        out_notes += [f"recommended run: {n}" for n in rec["notes"]]
    else:
        out_notes.append(str(summary.get("recommended_why") or "no recommended run"))
    out_notes += _compare_note("replica, current parameters", summary)
    if rec is not None:
        out_notes += _compare_note("replica, recommended parameters", rec["estimate"])
    for what, est in (("current", summary), ("recommended", (rec or {}).get("estimate"))):
        b = (est or {}).get("accel_bias_used_last5s")
        if b is not None:
            out_notes.append(
                f"accelerometer bias the replica subtracts ({what} parameters; the EKF's logged "
                "bias, last 5 s, body x, y): " + ", ".join(f"{x:+.3f}" for x in b) + " m/s^2"
            )
        e_ = est or {}
        why = e_.get("refused") or e_.get("untrusted_why")
        if why:
            out_notes.append(f"replica, {what} parameters: {why}")
    panels: list[tuple[str, Mapping[str, NDArray[np.float64] | float]]] = []
    for i, (c, axis) in enumerate((("x", "north"), ("y", "east"))):
        curves: dict[str, NDArray[np.float64] | float] = {}
        if autopilot is not None:
            curves["logged (onboard)"] = autopilot[:, i]
        if f"v_w_hat_{name}_{c}" in columns:
            curves["replica, current"] = columns[f"v_w_hat_{name}_{c}"]
        if f"v_w_hat_{name}_recommended_{c}" in columns:
            curves["replica, recommended"] = columns[f"v_w_hat_{name}_recommended_{c}"]
        if wso is not None:
            curves["WSO"] = wso[:, i]
        panels.append((f"wind {axis} (m/s)", curves))
    if autopilot is None and not any("autopilot's logged wind" in n for n in out_notes):
        out_notes.append("no autopilot wind estimate in this log")
    if wso is None:
        out_notes.append("no WSO wind (see the wind section for why)")
    fig: SectionFigure = {
        "svg": figures.to_svg(figures.series_panels(t, panels)),
        "caption": "Wind (NED, horizontal) over time: the autopilot's logged estimate, the "
        "offline replica of its drag fusion with the log's parameters and with the "
        "recommended ones, and the WSO.",
    }
    sec: Section = {"heading": HEADING, "notes": out_notes, "figures": [fig]}
    if table is not None:
        sec["table"] = table
    return sec
