"""The data section of one log: which signals it has (with their source and native rate where
the reader knows them), the aligned time base's rate and gaps, and a timeline of the sample
selection (airborne, valid, used), the masks given by the caller."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from quadlog.model.flightlog import FlightLog
from quadlog.report import figures

if TYPE_CHECKING:
    from quadlog.report.sections.section import Section, SectionFigure

__all__ = ["SIGNALS", "data_section"]

SIGNALS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("position", ("p_x", "p_y", "p_z")),
    ("velocity", ("v_x", "v_y", "v_z")),
    ("attitude", ("q_w", "q_x", "q_y", "q_z")),
    ("angular rate", ("omega_x", "omega_y", "omega_z")),
    ("accelerometer", ("acc_x", "acc_y", "acc_z")),
    ("thrust", ("thrust",)),
    ("thrust (normalised)", ("thrust_normalized",)),
    ("rotor speeds", ("rotor_speed_1",)),
    ("position setpoint", ("p_d_x", "p_d_y", "p_d_z")),
    ("velocity setpoint", ("v_d_x", "v_d_y", "v_d_z")),
    ("acceleration setpoint", ("a_d_x", "a_d_y", "a_d_z")),
    ("autopilot wind estimate", ("px4_wind_x", "px4_wind_y")),
    ("validity flags", ("valid_xy", "valid_v_xy")),
    ("true wind (simulator)", ("wind_x", "wind_y", "wind_z")),
)
"""Signal groups the report lists, each with the columns that make it present."""

GAP_FACTOR = 3.0
"""A step of the aligned time base longer than this many median steps is a gap."""


def _origin(log: FlightLog, cols: tuple[str, ...]) -> tuple[str, str]:
    """(where the signal came from, its native rate) as far as the reader recorded them."""
    extra = log.meta.extra
    ulog_cols = (extra.get("ulog") or {}).get("columns") or {}
    if cols[0] in ulog_cols:
        return str(ulog_cols[cols[0]]).split(".")[0], "-"
    sources = (extra.get("alignment") or {}).get("sources") or {}
    key = {"p": "pose", "q": "pose", "v": "velocity", "omega": "imu", "acc": "imu"}.get(
        cols[0].rsplit("_", 1)[0], cols[0].rsplit("_", 1)[0]
    )
    if cols[0] == "thrust":
        key = "thrust"
    src = sources.get(key)
    if isinstance(src, Mapping):
        rate = src.get("rate_hz")
        return str(src.get("topic", "-")), "-" if rate is None else f"{float(rate):.1f} Hz"
    return "-", "-"


def data_section(
    log: FlightLog, timeline: Mapping[str, NDArray[np.bool_]], notes: list[str] | None = None
) -> Section:
    """The section: signal table, rate and gaps of the aligned log, and the selection timeline
    (``timeline``: stage name -> per-sample mask, in order; empty: no timeline)."""
    rows = []
    missing = []
    for name, cols in SIGNALS:
        if all(c in log for c in cols):
            src, rate = _origin(log, cols)
            rows.append([name, ", ".join(cols) if len(cols) < 4 else f"{cols[0]} ..", src, rate])
        else:
            missing.append(name)
    t = log.t
    dt = np.diff(t)
    med = float(np.median(dt)) if dt.size else float("nan")
    gaps = np.flatnonzero(dt > GAP_FACTOR * med) if dt.size else np.zeros(0, dtype=np.int64)
    out_notes = [
        f"{len(t)} samples over {log.duration:.2f} s; aligned rate {1.0 / med:.1f} Hz "
        f"(median step {1e3 * med:.1f} ms)"
        if dt.size
        else f"{len(t)} sample(s): no rate",
        "gaps (steps longer than "
        f"{GAP_FACTOR:g} x the median): "
        + (
            f"{gaps.size}, the longest {float(dt[gaps].max()):.2f} s at t = "
            f"{float(t[gaps[np.argmax(dt[gaps])]]):.2f} s"
            if gaps.size
            else "none"
        ),
        "not in this log: " + (", ".join(missing) if missing else "nothing of the above"),
        *(notes or []),
    ]
    for k in ("profile", "profile_reason"):
        if log.meta.extra.get(k):
            out_notes.append(f"{k.replace('_', ' ')}: {log.meta.extra[k]}")
    for w in log.meta.extra.get("reader_warnings") or []:
        out_notes.append(f"reader: {w}")
    figs: list[SectionFigure] = []
    if timeline and len(t) > 1:
        figs.append(
            {
                "svg": figures.to_svg(figures.selection_timeline(t, timeline)),
                "caption": "Sample selection over time: "
                + ", ".join(f"{k} {int(np.count_nonzero(m))}" for k, m in timeline.items())
                + f" of {len(t)} samples.",
            }
        )
    return {
        "heading": "Data",
        "table": {"header": ["signal", "columns", "source", "native rate"], "rows": rows},
        "notes": out_notes,
        "figures": figs,
    }
