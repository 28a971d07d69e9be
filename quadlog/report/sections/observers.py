"""The observers section of one log: the adaptive law's d_hat and the disturbance observers'
estimates over time, from a replay's per-step columns and summary (given by the caller)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from quadlog.report import figures

if TYPE_CHECKING:
    from quadlog.report.sections.section import Section

__all__ = ["observers_section"]


def observers_section(
    t: NDArray[np.float64] | None,
    columns: Mapping[str, NDArray[np.float64]] | None,
    notes: Sequence[str] = (),
    reason: str | None = None,
) -> Section:
    """The section from a replay's ``t`` and ``columns`` (``d_hat_*``, ``dist_hat_do_*``,
    ``dist_hat_du_do_*``), or the ``reason`` there is none."""
    if t is None or columns is None:
        return {"heading": "Observers", "missing": reason or "not possible"}
    panels: list[tuple[str, Mapping[str, NDArray[np.float64] | float]]] = []
    if "d_hat_1" in columns:
        panels.append(
            ("adaptive d_hat (1/s)", {f"d_hat_{i}": columns[f"d_hat_{i}"] for i in (1, 2, 3)})
        )
    for key, label in (("do", "DO"), ("du_do", "DU + DO")):
        if f"dist_hat_{key}_x" in columns:
            panels.append(
                (
                    f"{label} disturbance",
                    {f"{c} (NED)": columns[f"dist_hat_{key}_{c}"] for c in "xyz"},
                )
            )
    if not panels:
        return {"heading": "Observers", "missing": reason or "no observer could run"}
    missing = [] if "d_hat_1" in columns else ["adaptive d_hat: needs setpoints (p_d, v_d, a_d)"]
    return {
        "heading": "Observers",
        "notes": [*notes, *(f"not shown: {m}" for m in missing)],
        "figures": [
            {
                "svg": figures.to_svg(figures.series_panels(t, panels)),
                "caption": "Replayed over the recorded states (open loop): the adaptive law's "
                "d_hat and the lumped disturbance observers' estimates (N, or N per kg "
                "without a mass).",
            }
        ],
    }
