"""Test #5: the WSO's wind estimate over repeated hover runs (paper Fig. 6b) and its caption."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["wind_band_section"]


def wind_band_section(wind: Mapping[str, Any], svg: str) -> dict[str, Any]:
    """A section from the wind results (``runs``, ``estimate_std_m_s``,
    ``horizontal_relative_error_mean``, ``time_constant_s``, ``unsettled_fraction``, as a
    pipeline's ``tables/test5.json`` holds them) and the band figure's SVG."""
    return {
        "heading": "Test #5: wind estimate over repeated runs (paper Fig. 6b)",
        "svg": svg,
        "caption": f"WSO estimate (x) over {wind['runs']} hover runs: mean and "
        + (
            f"+-1 std; final spread {wind['estimate_std_m_s'][0]:.2f} m/s, "
            if wind["estimate_std_m_s"] is not None
            else "(one run: no spread); "
        )
        + f"error {100 * wind['horizontal_relative_error_mean']:.0f} %. "
        "Paper: spread below 0.3 m/s, error about 40 %." + _transient_note(wind),
    }


def _transient_note(wind: Mapping[str, Any]) -> str:
    taus = [x for x in wind.get("time_constant_s") or [] if x is not None]
    frac = wind.get("unsettled_fraction")
    if not taus or frac is None:
        return ""
    return (
        f" The observer's time constant 1 / (l_wso d) is {max(taus):.1f} s and its estimate "
        f"starts at zero, so the last-5 s mean of these runs still misses up to "
        f"{100 * frac:.0f} % of a constant wind: a start-up transient, not a bias."
    )
