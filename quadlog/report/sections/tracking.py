"""The tracking section of one log with setpoints: the position error over time and the RMSE
(paper eq. 28)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from quadlog.model.flightlog import FlightLog
from quadlog.report import figures
from quadlog.report.rmse import log_rmse

if TYPE_CHECKING:
    from quadlog.report.sections.section import Section

__all__ = ["tracking_section"]


def tracking_section(log: FlightLog) -> Section:
    """The section, or what is missing: a log without setpoints has no tracking error."""
    if not log.has("p_d"):
        return {
            "heading": "Tracking",
            "missing": "no setpoints (p_d_x, p_d_y, p_d_z) in this log: the tracking error "
            "needs the desired trajectory",
        }
    mu, src, start = log_rmse(log)
    return {
        "heading": "Tracking",
        "table": {
            "header": ["RMSE (m)", "position", "window from (s)"],
            "rows": [[f"{mu:.4f}", src, f"{start:g}"]],
        },
        "notes": [],
        "figures": [
            {
                "svg": figures.to_svg(figures.error_over_time(log)),
                "caption": "Position error p_d - p per axis (NED) over time.",
            }
        ],
    }
