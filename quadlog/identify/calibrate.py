"""``identify`` with the drag-model family: calibration on flights of known wind, and the wind
of a new flight with a calibrated model held (:mod:`quadlog.identify.models` does the numbers).

- :func:`calibrate`: ``identify LOG... --known-wind X,Y,Z [--model F|auto] -o vehicle.toml``.
- :func:`wind_with_model`: ``identify LOG --drag vehicle.toml --wind [--wind-window S]``.

A wind is given only when the data determine it; otherwise ``null`` with the reason, the raw
figure apart under ``raw``: an interval wider than +-``WIND_CI_MAX``, a speed beyond the
physical bounds, or an airspeed more than ``EXTRAPOLATION`` beyond the calibrated range.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from quadlog.identify.excitation import log_autopilot
from quadlog.identify.fit import Z95
from quadlog.identify.models import (
    FORMS,
    MIN_FOLDS,
    ROTOR_FORMS,
    SELECT_TOLERANCE,
    THRUST_MAPS,
    DragModel,
    FormsWind,
    ModelData,
    ModelSelection,
    WindFit,
    fit_model,
    fit_wind_forms,
    fold_winds,
    heldout_wind_rms,
    loo_folds,
    model_equation,
    rotor_from_commands,
    rotor_kind,
    select_model,
)
from quadlog.identify.plausible import Plausibility
from quadlog.identify.run import (
    MIN_SAMPLES,
    IdentifyError,
    IdentifyOptions,
    data_of,
    derived_sensor_warnings,
    toml_string,
)
from quadlog.identify.select import select_samples
from quadlog.model.flightlog import FlightLog, implausible

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "DEFAULT_GROUP",
    "EXTRAPOLATION",
    "OFFSET_MODES",
    "ROTOR_INPUTS",
    "WIND_CI_MAX",
    "WIND_MAX_HORIZONTAL",
    "WIND_MAX_VERTICAL",
    "Calibration",
    "ModelWind",
    "calibrate",
    "model_to_toml",
    "offset_groups",
    "rotor_sum",
    "wind_with_model",
]

# the bounds are identify's (one place: quadlog.identify.plausible.Plausibility's defaults)
_BOUNDS = Plausibility()
WIND_CI_MAX = _BOUNDS.max_wind_ci  # m/s: a wind whose 95 % half-interval is wider
WIND_MAX_HORIZONTAL = _BOUNDS.max_wind_horizontal  # m/s
WIND_MAX_VERTICAL = _BOUNDS.max_wind_vertical  # m/s
EXTRAPOLATION = _BOUNDS.extrapolation  # airspeed (p95) more than this above the calibrated max


def _thrust_input(log: FlightLog, use_z: bool, mass: float | None, source: str) -> str | None:
    """Which column the z axis's thrust comes from (the rule of ``run.data_of``)."""
    if not use_z:
        return None
    rotors = "rotor_speed_1" in log
    if rotors and source in ("auto", "rotor_speeds"):
        return "rotor_speeds"
    if "thrust" in log and mass is not None and source != "rotor_speeds":
        return "thrust"
    if "thrust_normalized" in log and source != "rotor_speeds":
        return "thrust_normalized"
    return None


def _numbered(log: FlightLog, prefix: str) -> list[str]:
    cols: list[str] = []
    while f"{prefix}{len(cols) + 1}" in log:
        cols.append(f"{prefix}{len(cols) + 1}")
    return cols


ROTOR_INPUTS = ("rotor_speeds", "motor_commands", "thrust")
THRUST_COLUMNS = ("thrust", "thrust_normalized")


def rotor_sum(
    log: FlightLog,
    factor: float = 0.0,
    rotor_input: str | None = None,
    thrust_column: str | None = None,
) -> tuple[NDArray[np.float64] | None, str | None, str | None]:
    """The rotor form's input, what it came from (said in the outputs) and, for the thrust,
    its column: measured rotor speeds (``rotor_speed_*``, rad/s) first, else motor commands
    (``motor_command_*``, 0..1) through :func:`~quadlog.identify.models.rotor_from_commands`
    with the thrust model factor ``factor``, else the collective thrust (``thrust`` or
    ``thrust_normalized``): a rotor's thrust is ``k w^2``, so ``w ~ sqrt(T / T_hover)``
    (the constant cancels against ``rotor_ref``, the calibration's median). ``rotor_input``
    (a calibrated model's, one of :data:`ROTOR_INPUTS`) forces one, ``thrust_column`` the
    thrust's column."""
    speeds = _numbered(log, "rotor_speed_")
    cmds = _numbered(log, "motor_command_")
    if speeds and rotor_input in (None, "rotor_speeds"):
        out: NDArray[np.float64] = np.sum([log[c] for c in speeds], axis=0)
        return out, "rotor speeds", None
    if cmds and rotor_input in (None, "motor_commands"):
        rot = rotor_from_commands(np.stack([log[c] for c in cmds]), factor)
        return (
            rot,
            (
                f"motor commands via sqrt((1 - f) x + f x^2) per motor, f = {factor:g} "
                f"({len(cmds)} motors; f is PX4's THR_MDL_FAC, 0 for actuator_motors)"
            ),
            None,
        )
    if rotor_input in (None, "thrust"):
        cols = [thrust_column] if thrust_column is not None else list(THRUST_COLUMNS)
        col = next((c for c in cols if c in log), None)
        if col is not None:
            thr = np.sqrt(np.clip(np.asarray(log[col], dtype=np.float64), 0.0, None))
            return (
                thr,
                f"thrust ({col}) via omega ~ sqrt(T / T_hover), T_hover the calibration "
                "flights' median: no rotor speeds or motor commands in the log, so the "
                "rotors' lag and a thrust the map misses enter the scale",
                col,
            )
    return None, None, None


def _model_data(
    log: FlightLog,
    opt: IdentifyOptions,
    use_z: bool,
    mass: float | None,
    source: str,
    rotor_input: str | None = None,
    thrust_column: str | None = None,
) -> ModelData:
    why = implausible(log, mass)
    if why is not None:
        raise IdentifyError(log.source or "log", f"refused before the fit: {why}")
    sel = select_samples(log.to_dict(), mass, min_speed=opt.min_speed, windows=opt.windows)
    n_kept = int(sel.mask.sum())
    if n_kept < MIN_SAMPLES:
        raise IdentifyError(
            log.source or "log",
            f"only {n_kept} usable samples of {len(log)}; need at least {MIN_SAMPLES}",
        )
    d = data_of(log, sel.mask, use_z, mass, source)
    if use_z and d.thrust is None:
        raise IdentifyError(log.source or "log", "the model's z axis needs a thrust input")
    rot, rot_src, _ = rotor_sum(log, opt.thrust_model_factor, rotor_input, thrust_column)
    return ModelData(
        d.t,
        d.acc,
        d.v,
        d.r,
        d.thrust,
        d.thrust_scale,
        None if rot is None else rot[sel.mask],
        log.source,
        rot_src,
    )


DEFAULT_GROUP = "default"
OFFSET_MODES = ("group", "per-flight")


def offset_groups(opt: IdentifyOptions, n_logs: int) -> list[str] | None:
    """Each log's offset group (``opt.offset_group`` once for all logs or once per log; none
    given: one group, :data:`DEFAULT_GROUP`), or None for ``--offsets per-flight``."""
    if opt.offsets not in OFFSET_MODES:
        raise IdentifyError(
            "--offsets", f"must be {' or '.join(OFFSET_MODES)}, got {opt.offsets!r}"
        )
    given = list(opt.offset_group)
    if opt.offsets == "per-flight":
        if given:
            raise IdentifyError(
                "--offset-group",
                "names a configuration's shared offset: not with --offsets "
                "per-flight (each flight its own)",
            )
        return None
    if not given:
        return [DEFAULT_GROUP] * n_logs
    if len(given) == 1:
        return given * n_logs
    if len(given) != n_logs:
        raise IdentifyError(
            "--offset-group",
            f"given {len(given)} times for {n_logs} logs: give it once for all logs or once "
            "per log, in order",
        )
    return given


def _tie_warnings(
    sel: ModelSelection, sources: Sequence[str], winds: NDArray[np.float64]
) -> list[str]:
    """What the user is told when forms tie on the selection's score: that they tie, and
    where their held-out winds differ beyond both intervals, every tied form's wind."""
    tied = sel.tied()
    if len(tied) < 2:
        return []
    unit = "m/s" if sel.score == "wind" else "m/s^2"
    what = "mean held-out wind error" if sel.score == "wind" else "mean held-out RMS"
    figs = ", ".join(f"{f} {sel.mean_score(f):.4f}" for f in tied)
    out = []
    if sel.chosen != "linear" or len(tied) > 2:  # a richer form tied with another one
        out.append(
            f"--model auto: {' and '.join(tied)} score alike ({what} {figs} {unit}, within "
            f"{sel.margin():.3g} {unit} of the best): these flights do not tell them apart; "
            f"{sel.chosen} is taken as the simplest"
        )
    apart = sel.disagreements(tied)
    if apart:
        folds = sorted({k for _, _, k, _ in apart})
        for k in folds:
            i = sel.folds.index(k)
            txt = "; ".join(
                f"{f} [{', '.join(f'{x:.2f}' for x in sel.wind_estimate[f][i][:2])}]" for f in tied
            )
            out.append(
                f"--model auto: the tied forms' winds differ beyond their 95 % intervals on "
                f"{sources[k]} (held out; known "
                f"{', '.join(f'{x:g}' for x in winds[k][:2])}): {txt} m/s: the "
                "choice of form moves the wind; compare every tied form's (selection."
                "tied_winds in the JSON)"
            )
    return out


def _heldout(
    data: Sequence[ModelData],
    form: str,
    winds: NDArray[np.float64],
    axes: tuple[int, ...],
    thrust_map: str,
    groups: list[str] | None,
    selection: ModelSelection | None,
) -> NDArray[np.float64] | None:
    """The RMS of the left-out flights' wind errors with ``form`` (the selection's folds
    when ``--model auto`` ran them), or None with fewer than ``MIN_FOLDS`` folds."""
    if selection is not None and form in selection.wind_estimate:
        folds = list(selection.folds)
        est, ci = selection.wind_estimate[form], selection.wind_ci95[form]
    else:
        if len(loo_folds(len(data), groups)) < MIN_FOLDS:
            return None
        folds, _, est, ci = fold_winds(data, form, winds, axes, thrust_map, groups)
    return heldout_wind_rms(folds, est, ci, winds)


def _can_z(log: FlightLog, mass: float | None) -> bool:
    return (
        ("thrust" in log and mass is not None)
        or "thrust_normalized" in log
        or "rotor_speed_1" in log
    )


@dataclasses.dataclass
class Calibration:
    """A model calibrated on flights of known wind (``identify --known-wind``)."""

    model: DragModel
    selection: ModelSelection | None
    thrust_input: str | None
    mass: float | None
    vehicle: str | None
    sources: list[str]
    warnings: list[str]
    rotor_source: str | None = None

    def to_dict(self) -> dict[str, Any]:
        m = self.model
        sd = {n: math.sqrt(max(float(m.cov[i, i]), 0.0)) for i, n in enumerate(m.theta_names)}
        d = [float(m.d[a]) if a in m.axes else None for a in range(3)]
        ci: list[list[float] | None] = []
        for a, x in enumerate(d):
            h = 1.959963984540054 * sd.get(f"d{a + 1}", 0.0)
            ci.append(None if x is None else [x - h, x + h])
        # the z offset is absorbed by a fitted thrust map: not an estimate of its own
        grouped = m.group_offsets is not None
        g0 = f"[{m.offset_groups[0]}]" if grouped else ""
        held = [f"offset_{'xyz'[a]}{g0}" in sd for a in range(3)]
        single = not grouped or len(m.offset_groups) == 1
        off = [float(m.offset[a]) if held[a] and single else None for a in range(3)]
        groups: dict[str, Any] | None = None
        if m.group_offsets is not None:
            groups = {
                g: {
                    "offset": [float(m.group_offsets[i, a]) if held[a] else None for a in range(3)],
                    "std": [sd.get(f"offset_{'xyz'[a]}[{g}]") for a in range(3)],
                    "flights": [
                        src
                        for src, fg in zip(self.sources, m.flight_groups, strict=True)
                        if fg == g
                    ],
                }
                for i, g in enumerate(m.offset_groups)
            }
        scatter = (
            None
            if m.offset_scatter is None
            else [
                float(x) if held[a] and math.isfinite(x) else None
                for a, x in enumerate(m.offset_scatter)
            ]
        )
        out: dict[str, Any] = {
            "d": d,
            "d_ci95": ci,
            "c": [float(m.c[a]) if f"c{a + 1}" in sd else None for a in range(3)],
            "lift": float(m.lift) if "lift" in sd else None,
            "thrust_scale": m.thrust_scale,
            "thrust_input": self.thrust_input,
            "rotor_ref": m.rotor_ref,
            "rotor_input": self.rotor_source,
            "thrust_map": _thrust_map_dict(m),
            "offset": off,
            "offset_mode": m.offset_mode,
            "offset_groups": groups,
            "offset_scatter": scatter,
            "heldout_wind_rms": None
            if m.heldout_wind_rms is None
            else [float(x) if math.isfinite(x) else None for x in m.heldout_wind_rms],
            "offsets": m.offsets.tolist(),
            "bias": m.offsets.tolist() if len(m.offsets) > 1 else m.offsets[0].tolist(),
            "wind": None
            if m.winds is None
            else (m.winds.tolist() if len(m.winds) > 1 else m.winds[0].tolist()),
            "r2": list(m.r2),
            "std": sd,
            "airspeed_range": list(m.airspeed_range),
            "known_wind": None if m.winds is None else m.winds.tolist(),
            "wind_note": "held at --known-wind, not fitted",
            "rmse": list(m.rmse),
            "n_samples": m.n_samples,
            "model": {
                "kind": m.form,
                "form": m.form,
                "equation": model_equation(m.form, m.thrust_map),
                "axes": ["xyz"[a] for a in m.axes],
                "rotor_input": m.rotor_input,
                "offsets": m.offset_mode,
                # written with the model (vehicle.toml [model.tied.FORM]): a new flight's
                # wind is fitted with each too and its interval widened to cover theirs
                "tied_forms": [t.form for t in m.tied],
                "wind": "held at the known values",
                "units": {
                    "d": "1/s",
                    "c": "1/m",
                    "lift": "1/m",
                    "offset": "m/s^2",
                    "wind": "m/s NED",
                },
            },
            "uncertainty": {
                "method": "Newey-West HAC (Bartlett), Andrews AR(1) bandwidth of the scores; "
                + (
                    "one offset per group fitted jointly with the coefficients: the HAC on "
                    "the residuals within each flight plus the flight-to-flight scatter of "
                    "the offset (the residual flight means), which also widens each held "
                    "group offset for a new flight"
                    if grouped
                    else "each flight its own offset; the held offset (their mean) has the "
                    "spread between flights in its variance"
                )
                + "; a new flight's wind variance is at least the square of the "
                "leave-one-flight-out wind error (heldout_wind_rms, from 3 left-out flights "
                "on)",
                "level": 0.95,
            },
            "selection": None,
            "mass": self.mass,
            "vehicle": self.vehicle,
            "warnings": self.warnings,
            "sources": self.sources,
        }
        if self.selection is not None:
            s = self.selection
            tied = s.tied()
            apart = s.disagreements(tied)
            out["selection"] = {
                "method": "leave one flight out: fit on the others with their known winds, "
                "hold the left-out flight's offset (its group's; per flight, the others' "
                "mean) and estimate its wind with the held model; ranked by "
                + (
                    "the mean error of that wind against the known one"
                    if s.score == "wind"
                    else "the held-out specific-force RMS (with the known wind)"
                )
                + f"; the simplest form within {100 * SELECT_TOLERANCE:.0f} % of the best"
                + (
                    " or within the standard error of a mean held-out wind error"
                    if s.score == "wind"
                    else ""
                ),
                "tie_margin": s.margin(),
                "score": s.score,
                "score_note": s.score_note,
                "chosen": s.chosen,
                "folds": [self.sources[k] for k in s.folds],
                "heldout_rms": s.heldout_rms,
                "mean_heldout_rms": {f: s.mean_rms(f) for f in s.forms},
                "wind_error_m_s": s.wind_error,
                "mean_wind_error_m_s": {f: s.mean_wind_error(f) for f in s.forms},
                "wind_estimate": s.wind_estimate,
                "wind_ci95": s.wind_ci95,
                "tied": tied,
                "tied_winds_differ": bool(apart),
                "tied_winds": {
                    f: [
                        {
                            "flight": self.sources[k],
                            "known_wind": m.winds[k].tolist() if m.winds is not None else None,
                            "wind": s.wind_estimate[f][i],
                            "wind_ci95": s.wind_ci95[f][i],
                        }
                        for i, k in enumerate(s.folds)
                    ]
                    for f in tied
                }
                if apart
                else None,
                "skipped": s.skipped,
            }
        return out

    def to_toml(self) -> str:
        return model_to_toml(self.model, self.thrust_input, self.mass, self.vehicle)

    def __repr__(self) -> str:
        d = self.to_dict()
        dd = ", ".join("-" if x is None else f"{x:.4f}" for x in d["d"])
        return (
            f"Calibration({d['model']['form']} model on {len(self.sources)} log(s), "
            f"{d['n_samples']} samples)\n  d (1/s): [{dd}]; airspeed range "
            f"{d['airspeed_range'][0]:.1f}-{d['airspeed_range'][1]:.1f} m/s"
        )

    def to_frame(self) -> pd.DataFrame:
        """One row per model parameter: ``parameter``, ``value``, ``std``."""
        import pandas as pd

        m = self.model
        sd = self.to_dict()["std"]
        names = list(m.theta_names)
        return pd.DataFrame(
            {
                "parameter": names,
                "value": [float(v) for v in m.theta()],
                "std": [sd[n] for n in names],
            }
        )


def _thrust_map_dict(m: DragModel) -> dict[str, object] | None:
    """The z axis's thrust map: ``k_T`` and, for the airspeed map, ``k_Tu`` and ``k_u = k_Tu /
    k_T`` with its 95 % interval (delta method)."""
    if m.thrust_scale is None:
        return None
    out: dict[str, Any] = {"kind": m.thrust_map, "k_T": m.thrust_scale}
    rel = m.thrust_airspeed_relative()
    if rel is not None:
        ku, sd = rel
        h = 1.959963984540054 * sd
        out |= {
            "k_Tu": m.thrust_airspeed,
            "k_u": ku,
            "k_u_ci95": [ku - h, ku + h],
            "units": {"k_u": "1/(m/s): the map is k_T (1 + k_u |u|) T"},
        }
    return out


def _fmt(x: float) -> str:
    return repr(float(x))


def _vec(xs: Sequence[float] | NDArray[np.float64]) -> str:
    return "[" + ", ".join(_fmt(x) for x in xs) + "]"


def model_to_toml(
    m: DragModel, thrust_input: str | None, mass: float | None, vehicle: str | None
) -> str:
    """``vehicle.toml``: an extended ``drag.toml`` (its ``[drag] d`` is the linear part, so
    readers of the old file still read it), with the model in ``[model]`` and each form
    that tied with it in ``--model auto``'s selection in ``[model.tied.FORM]``."""
    lin = [max(float(x), 0.0) if a in m.axes else 0.0 for a, x in enumerate(m.d)]
    lines = [
        "# Vehicle drag model calibrated by quadlog identify --known-wind.",
        "# [drag] d is the linear part (mass-normalised D, 1/s; negative values written as 0).",
        "[drag]",
        f"d = {_vec(lin)}",
        f'model = "{m.form}"',
        "",
        "[model]",
        *_model_lines(m, thrust_input),
    ]
    for t in m.tied:
        lines += [
            "",
            "# a form that scored alike in the selection: a new flight's wind is fitted with it",
            "# too and the interval widened to cover its (identify --drag --wind)",
            f"[model.tied.{t.form}]",
            *_model_lines(t, thrust_input),
        ]
    lines += [
        "",
        "[calibration]",
        "flights = [" + ", ".join(toml_string(s) for s in m.flights) + "]",
        "known_wind = ["
        + ", ".join(_vec(w) for w in (m.winds if m.winds is not None else []))
        + "]",
        "",
        "[vehicle]",
    ]
    if vehicle:
        lines.append(f"name = {toml_string(vehicle)}")
    if mass is not None:
        lines.append(f"mass = {_fmt(mass)}")
    return "\n".join(lines) + "\n"


def _model_lines(m: DragModel, thrust_input: str | None) -> list[str]:
    """The keys of one model's table in ``vehicle.toml``."""
    lines = [
        f'form = "{m.form}"',
        "axes = [" + ", ".join(f'"{"xyz"[a]}"' for a in m.axes) + "]",
        f"d = {_vec(m.d)}",
    ]
    if m.form in ("quadratic", "aero"):
        lines.append(f"c = {_vec(m.c)}")
    if m.form == "aero":
        lines.append(f"lift = {_fmt(m.lift)}")
    if m.thrust_scale is not None:
        lines.append(f"thrust_scale = {_fmt(m.thrust_scale)}")
        lines.append(f"thrust_scale_fitted = {'true' if m.thrust_scale_fitted else 'false'}")
    if m.thrust_scale is not None:
        lines.append(f'thrust_map = "{m.thrust_map}"')
    if m.thrust_map == "airspeed":
        lines.append(f"thrust_airspeed = {_fmt(m.thrust_airspeed)}")
    if thrust_input is not None:
        lines.append(f'thrust_input = "{thrust_input}"')
    if m.rotor_ref is not None:
        lines.append(f"rotor_ref = {_fmt(m.rotor_ref)}")
    if m.rotor_input is not None:
        lines.append(f'rotor_input = "{m.rotor_input}"')
    if m.rotor_input == "motor_commands":
        lines.append(f"thrust_model_factor = {_fmt(m.command_factor)}")
    if m.rotor_input == "thrust" and m.rotor_thrust is not None:
        lines.append(f'rotor_thrust = "{m.rotor_thrust}"')
    lines += [
        f"offset = {_vec(m.offset)}",
        "offsets = [" + ", ".join(_vec(o) for o in m.offsets) + "]",
        f'offset_mode = "{m.offset_mode}"',
    ]
    if m.group_offsets is not None:
        assert m.offset_scatter is not None
        lines += [
            "# one accelerometer offset per vehicle configuration (--offset-group), held for"
            " its new flights",
            "offset_groups = [" + ", ".join(toml_string(g) for g in m.offset_groups) + "]",
            "group_offsets = [" + ", ".join(_vec(o) for o in m.group_offsets) + "]",
            "flight_groups = [" + ", ".join(toml_string(g) for g in m.flight_groups) + "]",
            "# m/s^2: sd of a flight's own offset about its group's (nan: not estimated)",
            "offset_scatter = [" + ", ".join(_fmt(x) for x in m.offset_scatter) + "]",
        ]
    if m.heldout_wind_rms is not None:
        lines += [
            "# m/s: RMS of the calibration's leave-one-flight-out wind errors (x, y, z; nan:",
            "# not estimated): a new flight's wind variance is at least its square",
            "heldout_wind_rms = [" + ", ".join(_fmt(x) for x in m.heldout_wind_rms) + "]",
            f"heldout_folds = {m.heldout_folds}",
        ]
    if m.offset_dof is not None:
        lines += [
            "# degrees of freedom of a new flight's own offset variance (x, y, z; nan: none):",
            "# a new flight's interval is Student's t with the Satterthwaite degrees of freedom",
            "offset_dof = [" + ", ".join(_fmt(x) for x in m.offset_dof) + "]",
        ]
    if m.rmse:
        lines += [
            "# m/s^2: in-sample RMS of the specific-force residual per fitted axis (as axes)",
            "rmse = [" + ", ".join(_fmt(x) for x in m.rmse) + "]",
        ]
    if m.heldout_rms is not None:
        lines += [
            "# m/s^2: mean held-out RMS of the specific force over the left-out flights",
            "# (--model auto's leave-one-flight-out selection, over the fitted axes)",
            f"heldout_rms = {_fmt(m.heldout_rms)}",
        ]
    lines += [
        f"airspeed_range = {_vec(m.airspeed_range)}",
        "covariance_names = [" + ", ".join(toml_string(n) for n in m.theta_names) + "]",
        "covariance = [" + ", ".join(_vec(row) for row in m.cov) + "]",
        f"n_samples = {m.n_samples}",
    ]
    return lines


def calibrate(
    logs: Sequence[FlightLog],
    opt: IdentifyOptions,
    known_winds: Sequence[Sequence[float]],
) -> Calibration:
    """Fit ``opt.model`` (a form or ``auto``) on ``logs`` with the winds held at
    ``known_winds`` (one for all logs, or one per log in order)."""
    if not logs:
        raise IdentifyError("identify", "no logs given")
    kw = [tuple(float(x) for x in w) for w in known_winds]
    if len(kw) == 1:
        kw = kw * len(logs)
    if len(kw) != len(logs):
        raise IdentifyError(
            "--known-wind",
            f"given {len(known_winds)} times for {len(logs)} logs: give it once for all "
            "logs or once per log, in order",
        )
    if opt.model not in (*FORMS, "auto"):
        raise IdentifyError("--model", f"must be {', '.join(FORMS)} or auto, got {opt.model!r}")
    if opt.wind:
        raise IdentifyError("--wind", "with --known-wind the wind is held, not fitted")
    if opt.thrust_map not in THRUST_MAPS:
        raise IdentifyError(
            "--thrust-map", f"must be {' or '.join(THRUST_MAPS)}, got {opt.thrust_map!r}"
        )
    if not 0.0 <= opt.thrust_model_factor <= 1.0:
        raise IdentifyError(
            "--thrust-model-factor", f"must be from 0 to 1, got {opt.thrust_model_factor}"
        )
    groups = offset_groups(opt, len(logs))
    masses = [opt.mass if opt.mass is not None else lg.meta.mass for lg in logs]
    can_z = all(_can_z(lg, m) for lg, m in zip(logs, masses, strict=True))
    if opt.axes == "auto":
        axes = (0, 1, 2) if can_z else (0, 1)
    elif opt.axes in ("xy", "xyz"):
        axes = (0, 1) if opt.axes == "xy" else (0, 1, 2)
        if 2 in axes and not can_z:
            raise IdentifyError("--axes xyz", "the z axis needs thrust in every log")
    else:
        raise IdentifyError("--axes", f"must be xy, xyz or auto, got {opt.axes!r}")
    data = [
        _model_data(lg, opt, 2 in axes, m, opt.thrust_source)
        for lg, m in zip(logs, masses, strict=True)
    ]
    inputs = {
        _thrust_input(lg, 2 in axes, m, opt.thrust_source)
        for lg, m in zip(logs, masses, strict=True)
    }
    if len(inputs) > 1:
        raise IdentifyError(
            "identify", f"the logs' thrust inputs differ ({sorted(map(str, inputs))}): one map"
        )
    if opt.thrust_map == "airspeed" and 2 not in axes:
        raise IdentifyError(
            "--thrust-map airspeed", "the map is on the z axis: needs --axes xyz and a thrust"
        )
    warnings: list[str] = derived_sensor_warnings(logs)
    winds = np.asarray(kw, dtype=np.float64)
    if opt.model in (*ROTOR_FORMS, "auto"):
        no_rot = [lg.source or "log" for lg, d in zip(logs, data, strict=True) if d.rotor is None]
        if no_rot and opt.model in ROTOR_FORMS:
            raise IdentifyError(
                no_rot[0],
                f"--model {opt.model} needs rotor speeds (rotor_speed_*), motor commands "
                "(motor_command_*) or a thrust (thrust, thrust_normalized); the log has none",
            )
        kinds = {rotor_kind(d.rotor_source) for d in data if d.rotor is not None}
        cols = {d.rotor_source for d in data if rotor_kind(d.rotor_source) == "thrust"}
        if len(kinds) > 1 or len(cols) > 1:
            raise IdentifyError(
                f"--model {opt.model}",
                "the logs' rotor inputs differ (" + ", ".join(sorted(kinds)) + "): one "
                "rotor_ref needs one input in every log",
            )
    selection = None
    form = opt.model
    if form == "auto":
        if len(data) < 2:
            raise IdentifyError(
                "--model auto", "needs at least two flights (it selects by held-out error)"
            )
        try:
            selection = select_model(data, winds, axes, thrust_map=opt.thrust_map, groups=groups)
        except ValueError as err:
            raise IdentifyError("--model auto", str(err)) from None
        form = selection.chosen
        for f, why in selection.skipped.items():
            warnings.append(f"--model auto: {f} not tried: {why}")
        warnings += _tie_warnings(selection, [lg.source or "log" for lg in logs], winds)

    def fitted(f: str) -> DragModel:
        try:
            out = fit_model(data, f, winds, axes, opt.thrust_map, groups)
        except ValueError as err:
            raise IdentifyError("identify", str(err)) from None
        held = _heldout(data, f, winds, axes, opt.thrust_map, groups, selection)
        n_folds = len(loo_folds(len(data), groups)) if held is not None else 0
        out = dataclasses.replace(out, heldout_wind_rms=held, heldout_folds=n_folds)
        if selection is not None and selection.heldout_rms.get(f):
            out = dataclasses.replace(out, heldout_rms=selection.mean_rms(f))
        if out.rotor_input == "motor_commands":
            out = dataclasses.replace(out, command_factor=opt.thrust_model_factor)
        if out.rotor_input == "thrust":
            out = dataclasses.replace(out, rotor_thrust=rotor_sum(logs[0], rotor_input="thrust")[2])
        return out

    model = fitted(form)
    if selection is not None:
        # the forms that tie with the chosen one travel with it: a new flight's wind is
        # fitted with each and the interval carries their spread (fit_wind_forms)
        others = [f for f in selection.tied() if f != form]
        model = dataclasses.replace(model, tied=tuple(fitted(f) for f in others))
    rot_src = data[0].rotor_source if form in ROTOR_FORMS else None
    if model.rotor_input == "motor_commands":
        warnings.append(
            f"the rotor form's input is {rot_src}: no rotor speeds in the logs, so a motor's "
            "lag behind its command and any error of the thrust model enter the scale"
        )
    if model.rotor_input == "thrust":
        warnings.append(
            f"the {form} form's input is the thrust ({model.rotor_thrust}), omega ~ "
            "sqrt(T / T_hover): no rotor speeds or motor commands in the logs, so the rotors' "
            "lag and a thrust-map error enter the scale"
        )
    if model.offset_mode == "group" and model.offset_scatter is not None:
        g0 = model.offset_groups[0]
        lonely = [
            a
            for a in model.axes
            if f"offset_{'xyz'[a]}[{g0}]" in model.theta_names
            and not math.isfinite(model.offset_scatter[a])
        ]
        if lonely:
            warnings.append(
                "the flight-to-flight scatter of the offset (axis "
                + ", ".join("xyz"[a] for a in lonely)
                + ") is not estimated: every offset group has one flight, so the intervals "
                "carry no part for it"
            )
        # the most flight-level coefficients on one axis (as fit_model counts them)
        z_terms = ("thrust_scale", "thrust_airspeed", "lift")
        n_coef = max(
            sum(
                n in (f"d{a + 1}", f"c{a + 1}") or (a == 2 and n in z_terms)
                for n in model.theta_names
            )
            for a in model.axes
        )
        if len(data) - len(model.offset_groups) - n_coef <= 0 and len(lonely) < len(model.axes):
            warnings.append(
                "too few flights for the parameters to tell the flight-to-flight scatter of "
                "the offset from the residuals: the spread of per-flight offsets stands in for "
                "it (an upper bound: a flight's own offset also takes up drag)"
            )
    for a in model.axes:
        if model.d[a] < 0:
            warnings.append(
                f"d{a + 1} is negative ({model.d[a]:.3f} 1/s): the model does not fit this "
                "axis; it is written as 0 in [drag] d"
            )
    if model.form in ("quadratic", "aero"):
        for a in (a for a in model.axes if f"c{a + 1}" in model.theta_names and model.c[a] < 0):
            warnings.append(
                f"c{a + 1} is negative ({model.c[a]:.4f} 1/m): bluff-body drag cannot be, so "
                f"the {model.form} form does not fit this axis (wrong known wind, frames, or an "
                "airspeed range too small to tell); compare with --model auto"
            )
    vehicle = next((lg.meta.vehicle for lg in logs if lg.meta.vehicle), None)
    return Calibration(
        model,
        selection,
        inputs.pop(),
        masses[0],
        vehicle,
        [lg.source for lg in logs],
        warnings,
        rot_src,
    )


def _held_ci(m: DragModel) -> list[list[float] | None]:
    """The 95 % intervals of a held model's ``d`` (from its calibration's covariance)."""
    out: list[list[float] | None] = []
    for a in range(3):
        name = f"d{a + 1}"
        if a not in m.axes or name not in m.theta_names:
            out.append(None)
            continue
        i = m.theta_names.index(name)
        h = 1.959963984540054 * math.sqrt(max(float(m.cov[i, i]), 0.0))
        out.append([float(m.d[a]) - h, float(m.d[a]) + h])
    return out


@dataclasses.dataclass
class ModelWind:
    """The wind of each log with a calibrated model held (``identify --drag F --wind``)."""

    model: DragModel
    fits: list[WindFit]
    sources: list[str]
    model_file: str
    warnings: list[str]
    bounds: Plausibility = dataclasses.field(default_factory=Plausibility)  # what is reported
    rotor_sources: list[str | None] = dataclasses.field(default_factory=list)  # per log
    groups: list[str | None] = dataclasses.field(default_factory=list)  # per log (None: per-flight)
    offsets: list[NDArray[np.float64]] = dataclasses.field(default_factory=list)  # held, per log
    vehicle: str | None = None  # the logs' vehicle and autopilot, for the plan command
    autopilot: str | None = None
    # per log: the wind with the chosen form and each tied one (fits[i] is forms[i].fit)
    forms: list[FormsWind] = dataclasses.field(default_factory=list)
    # per log: the wind per height band (quadlog.identify.gradient), or why there is none
    by_height: list[dict[str, object]] = dataclasses.field(default_factory=list)

    def _forms(self, fw: FormsWind | None, k: int) -> dict[str, object] | None:
        """Window ``k``'s winds with the forms tied with the chosen one, and the chosen
        form's own interval before it was widened to cover theirs."""
        if fw is None or not fw.tied:
            return None
        nc = fw.own.components
        b = self.bounds

        def one(wf: WindFit) -> dict[str, object] | None:
            ci = wf.ci95()[k]
            w = wf.wind[k]
            if math.hypot(w[0], w[1]) > b.max_wind_horizontal or abs(w[2]) > b.max_wind_vertical:
                return None  # beyond the physical bounds: no number
            return {
                "wind": [float(x) for x in wf.wind[k, :nc]] + [None] * (3 - nc),
                "wind_ci95": [
                    [float(a), float(b)] if math.isfinite(a) and math.isfinite(b) else None
                    for a, b in ci[:nc]
                ]
                + [None] * (3 - nc),
            }

        return {
            "chosen": self.model.form,
            "chosen_own": one(fw.own),
            "tied": {f: one(wf) for f, wf in fw.tied.items()},
            "note": "a tied form's entry is null where its wind is beyond the physical bounds",
            "interval": "the chosen form's 95 % interval widened (symmetrically about its "
            "wind) to cover every tied form's: the forms scored alike on the calibration's "
            "held-out winds, so which of them holds here is not known",
        }

    def _window(self, wf: WindFit, k: int, fw: FormsWind | None = None) -> dict[str, Any]:
        b = self.bounds
        ci_max, h_max, v_max = b.max_wind_ci, b.max_wind_horizontal, b.max_wind_vertical
        extrapolation = b.extrapolation
        nc = wf.components
        w = wf.wind[k]
        ci = wf.ci95()[k]
        reasons = []
        half = (ci[:nc, 1] - ci[:nc, 0]) / 2.0
        if not np.all(np.isfinite(half)):
            reasons.append("the flight does not excite every wind direction (singular fit)")
        elif np.any(half > ci_max):
            reasons.append(
                f"95 % interval wider than +-{ci_max:g} m/s "
                f"(+-{float(np.max(half)):.1f}): the data do not determine it"
            )
        if math.hypot(w[0], w[1]) > h_max or abs(w[2]) > v_max:
            reasons.append(
                f"beyond the physical bound ({h_max:g} m/s horizontal, {v_max:g} m/s vertical)"
            )
        hi = self.model.airspeed_range[1]
        # judged at the far end of the wind's interval: an underestimated wind must not
        # pass with the airspeed it implies
        far = wf.airspeed_p95[k] if wf.airspeed_p95_far is None else wf.airspeed_p95_far[k]
        if far > (1.0 + extrapolation) * hi:
            at = (
                "with the wind at the far end of its 95 % interval"
                if math.isfinite(far)
                else "the wind's interval is not finite"
            )
            reasons.append(
                f"airspeed {far:.1f} m/s (95th percentile, {at}) is beyond the calibrated "
                f"range (up to {hi:.1f} m/s) by more than {100 * extrapolation:.0f} %: the "
                f"{self.model.form} model would be extrapolated"
            )
        # the low end: below the calibrated range every form still gives no force at no
        # airspeed, so an airspeed band [0, lo) no calibration flight had can move the wind
        # by about lo at most: judged only where lo exceeds the wind's own half-interval
        lo = self.model.airspeed_range[0]
        low = wf.airspeed_p5_far[k] if wf.airspeed_p5_far is not None else math.inf
        widest = float(np.max(half)) if np.all(np.isfinite(half)) else math.inf
        if math.isfinite(far) and low < lo / (1.0 + extrapolation) and lo > widest:
            reasons.append(
                f"airspeed {low:.1f} m/s (5th percentile, with the wind at the far end of its "
                f"95 % interval) is below the calibrated range (from {lo:.1f} m/s) by more "
                f"than {100 * extrapolation:.0f} %: the {self.model.form} model would be "
                "extrapolated (to airspeeds no calibration flight had)"
            )
        fly = self._what_to_fly(wf, k, half, far, low) if reasons else None
        if fly is not None:
            reasons.append(fly[0])
        vals: list[float | None] = [float(x) for x in w[:nc]] + [None] * (3 - nc)
        cis: list[list[float] | None] = [
            [float(a), float(b)] if math.isfinite(a) and math.isfinite(b) else None
            for a, b in ci[:nc]
        ]
        cis += [None] * (3 - nc)
        return {
            "t": [float(x) for x in wf.windows[k]],
            "wind": None if reasons else vals,
            "wind_ci95": None if reasons else cis,
            "not_determined": "; ".join(reasons) if reasons else None,
            "what_to_fly": None if fly is None else fly[1],
            "raw": {
                "wind": vals,
                "wind_ci95": cis,
                "wind_std_data_only": [
                    math.sqrt(max(float(wf.cov_data[k, i, i]), 0.0))
                    if math.isfinite(wf.cov_data[k, i, i])
                    else None
                    for i in range(nc)
                ],
                "forms": self._forms(fw, k),
            },
            "airspeed_p95": float(wf.airspeed_p95[k]),
            "airspeed_p95_far": None
            if wf.airspeed_p95_far is None
            else float(wf.airspeed_p95_far[k]),
            "airspeed_p5_far": None if wf.airspeed_p5_far is None else float(wf.airspeed_p5_far[k]),
            "n_samples": int(wf.n_samples[k]),
            "dof": None
            if wf.dof is None
            else [float(x) if math.isfinite(x) else None for x in wf.dof[k, :nc]],
            # the tied forms' winds beside a printed wind only (else under raw)
            "forms": None if reasons else self._forms(fw, k),
        }

    def _what_to_fly(
        self, wf: WindFit, k: int, half: NDArray[np.float64], far: float, low: float
    ) -> tuple[str, str] | None:
        """What a window whose wind is not determined lacks, and the plan command: the
        calibrated airspeed range a flight beyond it needs (a calibration flight), or, for an
        interval wider than the gate, the airborne time that brings this flight's part of
        the variance (``cov_data``, which falls as 1/N) below what the gate leaves beside the
        calibration's part (which no new flight of this kind changes)."""
        from quadlog.identify.excitation import plan_command

        b = self.bounds
        e = b.extrapolation
        lo_cal, hi_cal = self.model.airspeed_range
        nc = wf.components
        t0, t1 = (float(x) for x in wf.windows[k])

        def plan(purpose: str, speed: float | None, airborne: float | None) -> str:
            return plan_command(
                [],
                None if speed is None else (0.0, speed),
                airborne,
                vehicle=self.vehicle,
                autopilot=self.autopilot,
                purpose=purpose,
                drag_file=self.model_file,
            )

        widest = float(np.max(half)) if np.all(np.isfinite(half)) else math.inf
        if math.isfinite(far) and far > (1.0 + e) * hi_cal:
            need = far / (1.0 + e)
            cmd = plan("drag", need, None)
            return (
                f"the calibration needs airspeeds up to {need:.1f} m/s (it has "
                f"{lo_cal:.1f}-{hi_cal:.1f}): calibrate on such a flight, {cmd}",
                cmd,
            )
        if math.isfinite(far) and low < lo_cal / (1.0 + e) and lo_cal > widest:
            need = low * (1.0 + e)
            cmd = plan("drag", hi_cal, None)
            return (
                f"the calibration needs airspeeds down to {need:.1f} m/s (it has "
                f"{lo_cal:.1f}-{hi_cal:.1f}): calibrate on such a flight, {cmd}",
                cmd,
            )
        gate = (b.max_wind_ci / Z95) ** 2
        worst = int(np.argmax(np.where(np.isfinite(half), half, np.inf)))
        if not (worst < nc and half[worst] > b.max_wind_ci):
            return None
        var = float(wf.cov[k, worst, worst])
        var_data = float(wf.cov_data[k, worst, worst])
        var_cal = var - var_data
        c = "xyz"[worst]
        if not (math.isfinite(var) and math.isfinite(var_data)):
            return None
        if var_cal >= gate:
            cmd = plan("drag", None, None)
            return (
                f"the calibration's own part of wind_{c}'s interval is +-"
                f"{Z95 * math.sqrt(var_cal):.1f} m/s, beyond the gate +-{b.max_wind_ci:g} m/s "
                f"whatever this flight does: calibrate on more flights, {cmd}",
                cmd,
            )
        factor = var_data / (gate - var_cal)
        span = t1 - t0
        cmd = plan("wind", None, factor * span)
        return (
            f"wind_{c}'s interval +-{half[worst]:.1f} m/s (this flight's part +-"
            f"{Z95 * math.sqrt(var_data):.1f}, the calibration's +-"
            f"{Z95 * math.sqrt(max(var_cal, 0.0)):.1f}) needs {factor:.1f} x this "
            f"{'window' if wf.windows.shape[0] > 1 else 'flight'}'s {span:.0f} s for the gate "
            f"+-{b.max_wind_ci:g} m/s: {cmd}",
            cmd,
        )

    def __repr__(self) -> str:
        d = self.to_dict()
        rows = d["windows"] if isinstance(d["windows"][0], dict) else d["windows"][0]
        shown = []
        for w in rows[:3]:
            if w["wind"] is None:
                shown.append(f"t {w['t'][0]:.0f}-{w['t'][1]:.0f} s not determined")
            else:
                txt = ", ".join("-" if x is None else f"{x:.2f}" for x in w["wind"])
                shown.append(f"t {w['t'][0]:.0f}-{w['t'][1]:.0f} s [{txt}]")
        more = f" (+{len(rows) - 3} more)" if len(rows) > 3 else ""
        return (
            f"ModelWind({self.model.form} model from {self.model_file}, {len(self.sources)} "
            f"log(s))\n  wind (NED, m/s): " + "; ".join(shown) + more
        )

    def to_frame(self) -> pd.DataFrame:
        """One row per log and wind window: ``log``, ``t0``, ``t1``, ``wind_x/y/z`` (None
        where not determined), their 95 % intervals and ``not_determined``."""
        import pandas as pd

        rows = []
        for k, wf in enumerate(self.fits):
            fw = self.forms[k] if self.forms else None
            for j in range(wf.wind.shape[0]):
                w = self._window(wf, j, fw)
                vals = w["wind"] or [None, None, None]
                cis = w["wind_ci95"] or [None, None, None]
                row: dict[str, Any] = {"log": self.sources[k], "t0": w["t"][0], "t1": w["t"][1]}
                for c, v, ci in zip("xyz", vals, cis, strict=True):
                    row[f"wind_{c}"] = v
                    row[f"wind_{c}_lo"] = None if ci is None else ci[0]
                    row[f"wind_{c}_hi"] = None if ci is None else ci[1]
                row["not_determined"] = w["not_determined"]
                rows.append(row)
        return pd.DataFrame(rows)

    def to_dict(self) -> dict[str, Any]:
        m = self.model
        per_log = []
        for i, wf in enumerate(self.fits):
            fw = self.forms[i] if self.forms else None
            wins = [self._window(wf, k, fw) for k in range(wf.wind.shape[0])]
            per_log.append(wins)
        one = [w[0] if len(w) == 1 else None for w in per_log]
        windowed = any(len(w) > 1 for w in per_log)
        single = len(per_log) == 1
        wind: Any
        wind_ci: Any
        if windowed:
            wind = [[x["wind"] for x in w] for w in per_log]
            wind_ci = [[x["wind_ci95"] for x in w] for w in per_log]
        else:
            wind = [o["wind"] if o else None for o in one]
            wind_ci = [o["wind_ci95"] if o else None for o in one]
        rmse = [list(wf.rmse) for wf in self.fits]
        vertical = [wf.components == 3 for wf in self.fits]
        warnings = list(self.warnings)
        by_height: list[dict[str, Any]] = []
        for k, prof in enumerate(self.by_height):
            if "bands" in prof and any(o is None or o["wind"] is None for o in [one[k]]):
                prof = {
                    "not_determined": "the log's constant wind is not determined: no bands",
                    "raw": prof,
                }
            elif prof.get("changes_with_height"):
                warnings.append(f"{self.sources[k] or 'log'}: {prof['verdict']}")
            by_height.append(prof)
        if not all(vertical):
            warnings.append(
                "vertical wind not estimated (held at 0): the model's d3 is not clearly "
                "above zero (2 sigma and a tenth of the horizontal d), so the vertical "
                "airspeed barely changes the forces"
            )
        cmds = list(dict.fromkeys(x["what_to_fly"] for w in per_log for x in w if x["what_to_fly"]))
        return {
            "wind": wind[0] if single else wind,
            "wind_ci95": wind_ci[0] if single else wind_ci,
            "what_to_fly": {"command": cmds[0], "commands": cmds} if cmds else None,
            "windows": per_log[0] if single else per_log,
            "wind_by_height": (by_height[0] if single else by_height) if by_height else None,
            "d": [float(x) if a in m.axes else None for a, x in enumerate(m.d)],
            "d_ci95": _held_ci(m),
            "c": [float(x) for x in m.c] if m.form in ("quadratic", "aero") else None,
            "lift": float(m.lift) if m.form == "aero" else None,
            "bias": [float(x) for x in (self.offsets[0] if self.offsets else m.offset)]
            if single
            else [[float(x) for x in o] for o in self.offsets],
            "offset_mode": m.offset_mode,
            "offset_group": (self.groups[0] if self.groups else None) if single else self.groups,
            "thrust_map": _thrust_map_dict(m),
            "rotor_input": (self.rotor_sources[0] if self.rotor_sources else None)
            if single
            else self.rotor_sources,
            "rmse": rmse[0] if single else rmse,
            "n_samples": int(sum(int(wf.n_samples.sum()) for wf in self.fits)),
            "model": {
                "kind": m.form,
                "form": m.form,
                "equation": model_equation(m.form, m.thrust_map),
                "axes": ["xyz"[a] for a in m.axes],
                "held": "coefficients, thrust map and offset from " + self.model_file,
                "rotor_input": m.rotor_input,
                "offsets": m.offset_mode,
                "tied_forms": [t.form for t in m.tied],
                "wind": "fitted (Gauss-Newton)",
                "calibrated_airspeed_range": list(m.airspeed_range),
                "units": {"wind": "m/s NED", "airspeed": "m/s"},
            },
            "uncertainty": {
                "method": "Newey-West HAC of the wind's scores plus the calibration's "
                "covariance propagated (dw/dtheta); Student's t with the Satterthwaite "
                "degrees of freedom of the new flight's own offset variance (each window's "
                "dof; null: the normal's); each component's variance at least the "
                "square of the calibration's leave-one-flight-out wind error "
                + (
                    "(" + ", ".join(f"{x:.3g}" for x in m.heldout_wind_rms) + " m/s)"
                    if m.heldout_wind_rms is not None
                    else "(none: fewer than 3 left-out flights)"
                )
                + (
                    "; widened to cover the 95 % intervals of the forms tied with it in the "
                    "selection (" + ", ".join(t.form for t in m.tied) + "; each window's forms)"
                    if m.tied
                    else ""
                ),
                "level": 0.95,
            },
            "warnings": warnings,
            "sources": self.sources,
        }


def wind_with_model(
    logs: Sequence[FlightLog],
    opt: IdentifyOptions,
    model: DragModel,
    model_file: str,
    thrust_input: str | None,
    window: float | None = None,
) -> ModelWind:
    """The wind of each log with ``model`` held (constant, or per ``window`` seconds), each
    log with its offset group's offset (``opt.offset_group``, once for all logs or once per
    log; none: the model's one group, or the per-flight model's mean offset)."""
    if window is not None and not window > 0:
        raise IdentifyError("--wind-window", f"must be a positive number of seconds, got {window}")
    given = list(opt.offset_group)
    if given and len(given) not in (1, len(logs)):
        raise IdentifyError(
            "--offset-group",
            f"given {len(given)} times for {len(logs)} logs: give it once for all logs or "
            "once per log, in order",
        )
    per_log: list[str | None] = [None] * len(logs)
    if given:
        per_log = list(given * len(logs) if len(given) == 1 else given)
    fits = []
    by_height: list[dict[str, Any]] = []
    rot_sources: list[str | None] = []
    groups: list[str | None] = []
    held: list[NDArray[np.float64]] = []
    forms: list[FormsWind] = []
    for lg, group in zip(logs, per_log, strict=True):
        try:
            view = model.for_group(group)
        except ValueError as err:
            raise IdentifyError(
                f"--offset-group {group}" if group is not None else "--offset-group",
                f"{model_file} {err}",
            ) from None
        groups.append(None if model.group_offsets is None else group or model.offset_groups[0])
        held.append(view.offset)
        mass = opt.mass if opt.mass is not None else lg.meta.mass
        use_z = 2 in model.axes
        if use_z:
            have = _thrust_input(lg, True, mass, opt.thrust_source)
            if thrust_input is not None and have != thrust_input:
                raise IdentifyError(
                    lg.source or "log",
                    f"the model's thrust map is for {thrust_input}, the log gives "
                    f"{have or 'no thrust'}",
                )
        # the rotor input of the rotor-scaled form among the chosen and the tied ones (all
        # calibrated on the same flights: one input)
        rm = next((x for x in (model, *model.tied) if x.form in ROTOR_FORMS), None)
        rotor = rm is not None
        if rm is not None:
            opt = dataclasses.replace(opt, thrust_model_factor=rm.command_factor)
        rin = (rm.rotor_input or "rotor_speeds") if rm is not None else None
        rthr = rm.rotor_thrust if rm is not None else None
        d = _model_data(lg, opt, use_z, mass, opt.thrust_source, rin, rthr)
        if rotor and d.rotor is None:
            what = {
                "motor_commands": "motor commands (motor_command_*)",
                "thrust": f"the thrust ({rthr})",
            }.get(rin or "", "rotor speeds (rotor_speed_*)")
            raise IdentifyError(
                lg.source or "log",
                f"the {rm.form if rm else model.form} model was calibrated on {what}: not in "
                "the log",
            )
        rot_sources.append(d.rotor_source if model.form in ROTOR_FORMS else None)
        if use_z and d.thrust_scale is not None and model.thrust_scale_fitted:
            d = dataclasses.replace(d, thrust_scale=None)
        fw = fit_wind_forms(view, d, window)
        fits.append(fw.fit)
        forms.append(fw)
        if window is None:
            by_height.append(_height_profile(lg, view, d, fits[-1], opt.plausibility))
    return ModelWind(
        model,
        fits,
        [lg.source for lg in logs],
        model_file,
        derived_sensor_warnings(logs),
        opt.plausibility,
        rot_sources,
        groups,
        held,
        next((lg.meta.vehicle for lg in logs if lg.meta.vehicle), None),
        next(
            (
                ap
                for lg in logs
                if (
                    ap := log_autopilot(lg.meta.extra.get("format"), lg.meta.extra.get("autopilot"))
                )
            ),
            None,
        ),
        forms,
        by_height,
    )


def _height_profile(
    lg: FlightLog, view: DragModel, d: ModelData, whole: WindFit, bounds: Plausibility
) -> dict[str, object]:
    """The wind per height band of one flight with the calibrated model held (each band's
    samples fitted as a flight of their own by :func:`fit_wind_forms`, the calibration's
    uncertainty propagated and the interval widened for the tied forms as for the whole
    flight; each band gated by ``bounds`` as a wind is, not by the calibrated-range gate), or
    why there are none (:mod:`quadlog.identify.gradient`). The calibration's error is common
    to the bands, but :func:`quadlog.identify.models.fit_wind` gives no factor of it: the
    bands are tested as independent, which overstates the variance of their differences (the
    test is conservative here)."""
    from quadlog.identify.gradient import BandFit, WindProfile, profile_of

    ground = max(0.0, float(np.percentile(lg["p_z"], 95)))
    h = ground - np.interp(d.t, lg.t, lg["p_z"])

    def solve(idx: NDArray[np.intp]) -> BandFit:
        sub = dataclasses.replace(
            d,
            t=d.t[idx],
            acc=d.acc[idx],
            v=d.v[idx],
            r=d.r[idx],
            thrust=None if d.thrust is None else d.thrust[idx],
            rotor=None if d.rotor is None else d.rotor[idx],
        )
        wf = fit_wind_forms(view, sub, None, whole.components).fit
        return BandFit(
            wf.wind[0], wf.cov[0], wf.components, wf.cov_data[0], quantile=wf.quantile()[0]
        )

    prof = profile_of(h, solve, ground, [float(x) for x in whole.wind[0]], bounds)
    return prof.to_dict() if isinstance(prof, WindProfile) else {"not_determined": prof}
