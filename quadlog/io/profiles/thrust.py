"""Thrust as a log declares it (``[units] thrust``), into the FlightLog's thrust columns.

Shared by the two profiles that take a declared unit: ROS logs through a topic map
(:mod:`.ros`) and lab tables through a column map (:mod:`.columns`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from quadlog.conventions import G
from quadlog.io.errors import LogReadError

__all__ = ["THRUST_UNITS", "thrust_columns"]

#: ``[units] thrust``: newtons, newtons per kilogram (m/s^2), or a 0..1 normalised command.
THRUST_UNITS = ("newton", "mass_normalized", "normalized")


def thrust_columns(
    f_src: NDArray[np.float64],
    units: str,
    mass: float | None,
    path: str,
    topic: str,
    cols: dict[str, NDArray[np.float64]],
    report: dict[str, Any],
) -> dict[str, NDArray[np.float64]]:
    """Thrust in newtons (or normalised) with a hover-balance check of the declared units."""
    med = float(np.median(f_src))
    if units == "normalized":
        if not 0.0 <= med <= 1.0:
            raise LogReadError(
                path,
                f"thrust on {topic!r} declared normalized (0..1) but its median is "
                f"{med:.3g}; set [units] thrust to newton or mass_normalized",
            )
        return {"thrust_normalized": f_src}
    if units == "mass_normalized":
        if mass is None:
            raise LogReadError(
                path,
                f"thrust on {topic!r} is mass-normalised; give the vehicle mass "
                "(--mass KG or [vehicle] mass in the map)",
            )
        if not 0.3 * G <= med <= 3.0 * G:
            raise LogReadError(
                path,
                f"thrust on {topic!r} declared mass_normalized (m/s^2) but its median "
                f"is {med:.3g}, far from g = {G:.2f}: check [units] thrust",
            )
        return {"thrust": f_src * mass}
    # newton: the hover balance says whether the number is plausible
    if mass is not None:
        hover = mass * G
        ratio = med / hover
        report["thrust_hover_ratio"] = ratio
        if 0.0 <= med <= 1.0 and hover > 2.0:
            raise LogReadError(
                path,
                f"thrust on {topic!r} declared newton but its median is {med:.3g}, "
                f"while hovering {mass:g} kg needs {hover:.3g} N: it looks normalised "
                '(0..1); set [units] thrust = "normalized"',
            )
        if abs(med - G) < 0.3 * G and abs(ratio - 1.0) > 0.3:
            raise LogReadError(
                path,
                f"thrust on {topic!r} declared newton but its median is {med:.3g} "
                f"≈ g, while hovering {mass:g} kg needs {hover:.3g} N: it looks "
                'mass-normalised; set [units] thrust = "mass_normalized"',
            )
        if not 0.3 <= ratio <= 3.0:
            report["warnings"].append(
                f"thrust on {topic}: median {med:.3g} N is {ratio:.2f} x the hover thrust "
                f"of {mass:g} kg"
            )
    return {"thrust": f_src}
