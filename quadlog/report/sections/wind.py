"""Wind sections: Test #5's WSO estimate over repeated hover runs (paper Fig. 6b), and one
log's wind estimates (fitted, WSO, autopilot) over time."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, SupportsFloat

import numpy as np
from numpy.typing import NDArray

from quadlog.report import figures

if TYPE_CHECKING:
    from quadlog.report.sections.section import Section, SectionFigure

__all__ = ["wind_band_section", "wind_estimates_section"]


def wind_band_section(wind: Mapping[str, Any], svg: str | None) -> Section:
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


def _h(x: float) -> str:
    return f"{x if abs(x) >= 0.05 else 0.0:.1f}"


def height_band_notes(prof: Mapping[str, object]) -> list[str]:
    """identify's wind per height band as the report's sentences: one per band (heights,
    samples, wind and 95 % intervals, or why not determined), the verdict, the power law."""
    bands = prof.get("bands")
    if not isinstance(bands, list):
        return [f"wind by height: not determined: {prof.get('not_determined')}"]
    out = []
    for b in bands:
        where = f"wind at {_h(b['lo'])}-{_h(b['hi'])} m ({b['n']} samples)"
        if b.get("speed") is None:
            why = next((x for x in b.get("not_determined") or [] if x is not None), "")
            out.append(f"{where}: not determined: {why}")
            continue
        comps = [
            f"{c} {w:+.2f} [{ci[0]:+.2f}, {ci[1]:+.2f}]"
            for c, w, ci in zip("xyz", b["wind"], b["ci95"], strict=True)
            if w is not None and ci is not None
        ]
        out.append(f"{where} (NED, m/s, 95 %): " + ", ".join(comps))
    if prof.get("verdict"):
        out.append(str(prof["verdict"]))
    pr = prof.get("profile")
    if isinstance(pr, Mapping) and pr.get("alpha") is not None:
        lo, hi = pr["alpha_ci95"]
        out.append(
            f"power law: |w| = {pr['speed_ref']:.2f} m/s (h / {pr['h_ref']:.1f} m)^alpha, "
            f"alpha {pr['alpha']:.3f} ({lo:.3f} .. {hi:.3f})"
        )
    return out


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


def _vec(x: Sequence[SupportsFloat | None] | None) -> str:
    return "[" + ", ".join("-" if v is None else f"{float(v):+.2f}" for v in (x or [])) + "]"


def wind_estimates_section(
    t: NDArray[np.float64],
    identified: Mapping[str, Any] | None,
    wso: NDArray[np.float64] | None,
    wso_summary: Mapping[str, Any] | None,
    autopilot: NDArray[np.float64] | None,
    reasons: Sequence[str] = (),
) -> Section:
    """One log's wind: the constant wind fitted with D (from identify's dict: ``wind``,
    ``wind_ci95`` and whatever verdict keys it carries), the WSO's estimate over time (N, 3)
    with its summary (observability, gain condition, comparison with the autopilot), and the
    autopilot's own estimate (N, 2: north, east). ``reasons``: why an estimate is missing."""
    notes: list[str] = list(reasons)
    const: dict[str, float] = {}
    if identified is not None:
        w = identified.get("wind")
        if w is not None and not isinstance(w[0], list):
            ci = identified.get("wind_ci95") or [None, None, None]
            notes.append(
                "fitted with D (constant over the log, NED, m/s): "
                + ", ".join(
                    f"{c} {'-' if v is None else f'{v:+.2f}'}"
                    + ("" if ci[i] is None else f" [{ci[i][0]:+.2f}, {ci[i][1]:+.2f}]")
                    for i, (c, v) in enumerate(zip("xyz", w, strict=True))
                )
            )
            for i, c in enumerate("xy"):
                if w[i] is not None:
                    const[f"fitted {c}"] = float(w[i])
        elif "wind" in identified:
            notes.append("fitted wind: not determined by this log (identify gives null)")
        by_height = identified.get("wind_by_height")
        for prof in by_height if isinstance(by_height, list) else [by_height]:
            if isinstance(prof, Mapping):
                notes += height_band_notes(prof)
        notes += [
            f"identify: {x}" for x in identified.get("warnings") or [] if "wind" in str(x).lower()
        ]
    if wso_summary is not None:
        notes.append(
            "WSO mean of the last 5 s (NED, m/s): " + _vec(wso_summary.get("v_w_hat_mean_last5s"))
        )
        notes += [f"WSO: {n}" for n in (wso_summary.get("observable") or {}).get("notes", [])]
        gc = wso_summary.get("gain_condition") or {}
        if gc:
            notes.append(
                "WSO Theorem 1 gain condition: "
                + ("holds" if gc.get("holds") else str(gc.get("reason") or "fails"))
            )
        ap = wso_summary.get("autopilot_wind")
        if ap:
            notes.append(
                f"WSO against the autopilot ({ap['window']}): autopilot mean "
                f"{_vec(ap['autopilot_mean'])}, WSO mean {_vec(ap['wso_mean'])}, "
                f"RMS difference {_vec(ap['rms_difference'])} m/s"
            )
    panels: list[tuple[str, Mapping[str, NDArray[np.float64] | float]]] = []
    for i, c in enumerate(("north", "east")):
        curves: dict[str, NDArray[np.float64] | float] = {}
        shown = (wso_summary or {}).get("v_w_hat_mean_last5s") or [None, None, None]
        if wso is not None and shown[i] is not None:  # a wind the gates refuse is not plotted
            curves["WSO"] = wso[:, i]
        elif wso is not None:
            why = ((wso_summary or {}).get("not_determined") or {}).get(f"wind_{'xy'[i]}")
            notes.append(f"WSO {c}: not plotted ({why or 'not observable on this flight'})")
        if autopilot is not None:
            curves["autopilot"] = autopilot[:, i]
        if f"fitted {'xy'[i]}" in const:
            curves["fitted (constant)"] = const[f"fitted {'xy'[i]}"]
        if curves:
            panels.append((f"wind {c} (m/s)", curves))
    if not panels and not const and len(notes) == len(reasons):
        return {"heading": "Wind", "missing": "; ".join(reasons) or "no wind estimate possible"}
    figs: list[SectionFigure] = []
    if panels:
        figs.append(
            {
                "svg": figures.to_svg(figures.series_panels(t, panels)),
                "caption": "Wind (NED, horizontal): the WSO's estimate over time, the "
                "autopilot's onboard estimate, and the constant wind fitted with D.",
            }
        )
    return {"heading": "Wind", "notes": notes, "figures": figs}
