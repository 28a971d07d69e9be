"""The identification section of one log: D with its 95 % intervals, R^2, bias, the quadratic
term, the held-out fit and the warnings (from ``IdentifyResult.to_dict()``), and the model's
residuals over time and against the airspeed (arrays the caller computed)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, SupportsFloat, TypedDict

import numpy as np
from numpy.typing import NDArray

from quadlog.report import figures

if TYPE_CHECKING:
    from quadlog.report.sections.section import Section, SectionFigure

__all__ = ["Residuals", "identification_section"]


class Residuals(TypedDict):
    """The model's residuals of one log: ``t`` (N,), ``airspeed`` and ``residual`` (N, k) on
    the body axes fitted, and ``used`` (N,), the samples the fit used."""

    t: NDArray[np.float64]
    airspeed: NDArray[np.float64]
    residual: NDArray[np.float64]
    used: NDArray[np.bool_]


def _num(x: SupportsFloat | None, fmt: str = ".4f") -> str:
    return "-" if x is None else format(float(x), fmt)


def identification_section(
    result: Mapping[str, Any] | None,
    reason: str | None = None,
    residuals: Residuals | None = None,
    axes_names: Sequence[str] = ("x", "y"),
) -> Section:
    """The section from identify's JSON dict, or the ``reason`` it was not possible.
    ``residuals`` (optional): ``t`` (N,), ``airspeed`` and ``residual`` (N, k) on the body
    axes ``axes_names``, ``used`` (N,) the samples of the fit."""
    if result is None:
        return {"heading": "Drag identification", "missing": reason or "not possible"}
    rows = []
    r2 = list(result.get("r2") or [])
    fitted = list((result.get("model") or {}).get("axes", ["x", "y", "z"]))
    for i in range(3):
        d = result["d"][i]
        ci = result["d_ci95"][i]
        axis = "xyz"[i]
        rows.append(
            [
                f"d{i + 1} ({axis})",
                _num(d)
                if d is not None
                else "not determined"
                if f"d{i + 1}" in (result.get("not_determined") or {})
                else "not identified",
                "-" if ci is None else f"{ci[0]:.4f} .. {ci[1]:.4f}",
                _num(r2[fitted.index(axis)], ".3f") if axis in fitted and r2 else "-",
            ]
        )
    notes = [
        f"{result.get('n_samples')} samples; model {result['model']['equation']}; "
        f"intervals: {result['uncertainty']['method']}"
    ]
    bias = result.get("bias")
    if bias is not None and not isinstance(bias[0], list):
        notes.append("accelerometer bias (m/s^2): " + ", ".join(_num(b, "+.3f") for b in bias))
    quad = result.get("quadratic")
    if quad:
        notes.append(
            "quadratic drag c_a |u| u_a (1/m): "
            + ", ".join(f"{k} {_num(v, '.3e')}" for k, v in sorted(quad.items()))
        )
    val = result.get("validation") or {}
    if val.get("holdout"):
        ho = val["holdout"]
        notes.append(
            f"held-out fit ({ho['method']}): R^2 "
            + ", ".join(_num(x, ".3f") for x in ho.get("r2") or [])
            + "; RMSE "
            + ", ".join(_num(x, ".3f") for x in ho.get("rmse") or [])
            + " m/s^2"
        )
    for v in val.get("logs") or []:
        notes.append(
            f"held-out {v['source']}: "
            + (v.get("error") or "R^2 " + ", ".join(_num(x, ".3f") for x in v.get("r2") or []))
        )
    notes += [f"warning: {w}" for w in result.get("warnings") or []]
    figs: list[SectionFigure] = []
    if residuals is not None and residuals["t"].shape[0] > 1:
        used = residuals["used"]
        figs.append(
            {
                "svg": figures.to_svg(
                    figures.residual_panels(
                        residuals["t"],
                        residuals["airspeed"],
                        residuals["residual"],
                        used,
                        axes_names,
                    )
                ),
                "caption": "Residual of the identified model per horizontal body axis "
                "(measured minus modelled specific force) over time and against the body "
                f"airspeed; dark: the {int(np.count_nonzero(used))} samples of the fit, light: "
                "the others (not airborne, invalid, held out). A trend against airspeed is "
                "drag the linear model misses.",
            }
        )
    return {
        "heading": "Drag identification",
        "table": {"header": ["coefficient", "D (1/s)", "95 % interval", "R^2"], "rows": rows},
        "notes": notes,
        "figures": figs,
    }
