"""``identify``: the drag matrix D from one or several FlightLogs of one vehicle.

Selects samples (:mod:`quadlog.identify.select`), fits (:mod:`quadlog.identify.fit`),
diagnoses what the data can and cannot separate, validates on held-out data, and returns an
:class:`IdentifyResult` that serialises to the JSON contract of DESIGN.md section 5 and to a
``drag.toml`` (autopilot parameters: :mod:`quadlog.identify.autopilot`).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, TypedDict

import numpy as np
from numpy.typing import NDArray

from quadlog.core.rotations import quat_to_rot
from quadlog.errors import InvalidValueError
from quadlog.identify.excitation import Excitation, heading_span, identify_excitation, log_autopilot
from quadlog.identify.fit import DragData, DragFit, fit_drag, fit_drag_convex, quadratic_term
from quadlog.identify.gradient import WindProfile, wind_by_height
from quadlog.identify.plausible import Plausibility, axis_misfit, wind_undetermined
from quadlog.identify.select import Selection, select_samples
from quadlog.model.flightlog import FlightLog, implausible

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "IdentifyError",
    "IdentifyOptions",
    "IdentifyResult",
    "data_of",
    "heading_span",
    "identify",
    "options_from_dict",
]

MIN_SAMPLES = 200


class IdentifyError(InvalidValueError):
    """The data cannot give an answer (too few samples, no excitation, missing columns)."""


@dataclasses.dataclass(frozen=True)
class IdentifyOptions:
    axes: str = "auto"  # "xy", "xyz" or "auto" (xyz when every log has thrust and a mass)
    bias: bool = True
    wind: bool = False
    model: str = "linear"  # "linear" or "quadratic" (adds PX4/ArduPilot's bluff-body term)
    min_speed: float = 0.0
    windows: tuple[tuple[float, float], ...] = ()
    holdout: float = 0.3  # last fraction of a single log held out for validation (0: none)
    mass: float | None = None
    loss: str = "l2"  # "l2" or "huber" (robust; solved with cvxpy)
    huber_delta: float | None = None  # m/s^2; None: 1.345 x the MAD scale of the residuals
    nonneg: bool = False  # constrain d >= 0 (cvxpy)
    thrust_source: str = "auto"  # z axis: "auto" (rotor speeds if logged), "rotor_speeds", "thrust"
    # the drag-model family (calibrations): the z axis's thrust map, "scale" (k_T T) or
    # "airspeed" (k_T T + k_Tu |u| T); the thrust model factor f of motor commands (PX4's
    # THR_MDL_FAC; 0 for PX4's actuator_motors, already relative thrust) for the rotor form
    thrust_map: str = "scale"
    thrust_model_factor: float = 0.0
    # the accelerometer offsets of a calibration: "group" (one per vehicle configuration,
    # shared by its flights and held for its new flights) or "per-flight" (each calibration
    # flight its own, a new flight their mean); offset_group the group label of each log
    # (once for all logs or once per log; empty: one group for all)
    offsets: str = "group"
    offset_group: tuple[str, ...] = ()
    # what is reported (quadlog.identify.plausible)
    plausibility: Plausibility = dataclasses.field(default_factory=Plausibility)


ACC_COLUMNS = ("acc_x", "acc_y", "acc_z")


def derived_sensor_warnings(logs: Sequence[FlightLog]) -> list[str]:
    """One plain sentence per log whose accelerometer columns are derived (``meta.derived``:
    a motion-capture export without an IMU, read through a column map), since every fitted
    number then rests on a derivative of the velocity, not on an accelerometer."""
    out = []
    for lg in logs:
        if set(ACC_COLUMNS) <= set(lg.meta.derived):
            out.append(
                f"{lg.source or 'log'}: the accelerometer is derived, not measured (no IMU: "
                "the specific force comes from the velocity's derivative and the attitude), so "
                "the fit carries the smoothing's lag and the velocity's errors, and its "
                "offsets are not an accelerometer's"
            )
    return out


def options_from_dict(spec: dict[str, Any]) -> IdentifyOptions:
    """:class:`IdentifyOptions` from plain values (a command line's, a batch job's, a
    pipeline's): ``plausibility`` is a mapping of :class:`Plausibility`'s fields. Errors name
    the option."""
    spec = dict(spec)
    known = {f.name for f in dataclasses.fields(IdentifyOptions)}
    bad = sorted(set(spec) - known)
    if bad:
        raise IdentifyError("identify options", f"unknown {', '.join(bad)}")
    bounds = spec.pop("plausibility", None) or {}
    if isinstance(bounds, Plausibility):
        bounds = dataclasses.asdict(bounds)
    try:
        plaus = Plausibility(**bounds)
    except (TypeError, ValueError) as err:
        raise IdentifyError("plausibility bounds", str(err)) from None
    if "windows" in spec:
        spec["windows"] = tuple(tuple(w) for w in spec["windows"])
    if "offset_group" in spec:
        spec["offset_group"] = tuple(str(g) for g in spec["offset_group"])
    return IdentifyOptions(**spec, plausibility=plaus)


@dataclasses.dataclass
class IdentifyResult:
    fit: DragFit
    options: IdentifyOptions
    selections: list[dict[str, Any]]
    warnings: list[str]
    diagnostics: dict[str, Any]
    validation: dict[str, Any]
    sources: list[str]
    # what the flight lacks for each quantity it leaves undetermined (identify.excitation)
    excitation: Excitation | None = None
    hinted: list[str] = dataclasses.field(default_factory=list)  # warned, not nulled

    @property
    def d(self) -> list[float | None]:
        """d1, d2, d3 (1/s) as the answer gives them: None where not fitted or where the data
        do not determine it (the reason in ``to_dict()["not_determined"]``), the same values
        as the JSON and the console; the fitted figures are :attr:`raw_d`."""
        return list(self.to_dict()["d"])

    @property
    def d_ci95(self) -> list[list[float] | None]:
        """The 95 % interval of each of d1, d2, d3 (1/s); None where :attr:`d` is None."""
        return list(self.to_dict()["d_ci95"])

    @property
    def raw_d(self) -> list[float | None]:
        """The fitted d1, d2, d3 (1/s; None where not fitted), before any verdict: what a user
        may act on is :attr:`d`."""
        return [self.fit.value(f"d{i}") if f"d{i}" in self.fit.names else None for i in (1, 2, 3)]

    @property
    def raw_d_ci95(self) -> list[list[float] | None]:
        """The 95 % interval of each fitted d1, d2, d3 (1/s), before any verdict."""
        f = self.fit
        return [list(f.ci95(f"d{i}")) if f"d{i}" in f.names else None for i in (1, 2, 3)]

    def __repr__(self) -> str:
        d = self.to_dict()
        parts = []
        for i in range(3):
            v, ci = d["d"][i], d["d_ci95"][i]
            if v is None:
                why = "not determined" if f"d{i + 1}" in d["not_determined"] else "not fitted"
                parts.append(f"d{i + 1} {why}")
            else:
                parts.append(f"d{i + 1} {v:.4f} [{ci[0]:.4f}, {ci[1]:.4f}]")
        lines = [
            f"IdentifyResult({len(self.sources)} log(s), {d['n_samples']} samples, "
            f"model {self.options.model})",
            "  D (1/s): " + "; ".join(parts),
        ]
        w = d["wind"]
        if w is not None and not isinstance(w[0], list):
            txt = ", ".join("-" if x is None else f"{x:.2f}" for x in w)
            lines.append(f"  wind (NED, m/s): [{txt}]")
        if d["warnings"]:
            lines.append(f"  {len(d['warnings'])} warning(s); .to_dict()['warnings']")
        return "\n".join(lines)

    def to_frame(self) -> pd.DataFrame:
        """One row per reported quantity (d1..d3, the wind and bias of each log, the quadratic
        terms): ``parameter``, ``value`` (None where not determined), ``ci_low``,
        ``ci_high``, ``raw`` (the fitted figure) and ``not_determined`` (the reason)."""
        import pandas as pd

        d = self.to_dict()
        raw = d["raw"]
        why = d["not_determined"]
        rows = []
        for i in range(3):
            ci = d["d_ci95"][i]
            rows.append(
                (f"d{i + 1}", d["d"][i], *(ci or (None, None)), raw["d"][i], why.get(f"d{i + 1}"))
            )
        nk = len(self.fit.log_names)
        for key in ("wind", "bias"):
            vals = d[key]
            if vals is None:
                continue
            per = vals if nk > 1 else [vals]
            raw_per = raw[key] if nk > 1 else [raw[key]]
            cis = d.get(f"{key}_ci95")
            cis_per: list[Any] = (cis if nk > 1 else [cis]) if cis is not None else [None] * nk
            for k in range(nk):
                for j, c in enumerate("xyz"):
                    name = f"{key}_{c}" + (f"[{k}]" if nk > 1 else "")
                    row_ci = cis_per[k]
                    ci = row_ci[j] if row_ci is not None else None
                    rows.append(
                        (name, per[k][j], *(ci or (None, None)), raw_per[k][j], why.get(name))
                    )
        for name, v in (d["quadratic"] or {}).items():
            rows.append((name, v, None, None, (raw["quadratic"] or {}).get(name), why.get(name)))
        return pd.DataFrame(
            rows, columns=["parameter", "value", "ci_low", "ci_high", "raw", "not_determined"]
        )

    def _raw(self) -> dict[str, Any]:
        """The fitted numbers as they came out of the fit, before any verdict (per log)."""
        f = self.fit
        nk = len(f.log_names)

        def per_log(pre: str, ci: bool = False) -> list[list[list[float] | float | None]]:
            return [
                [
                    (list(f.ci95(n)) if ci else f.value(n))
                    if (n := f"{pre}_{c}[{k}]") in f.names
                    else None
                    for c in "xyz"
                ]
                for k in range(nk)
            ]

        return {
            "d": self.raw_d,
            "d_ci95": self.raw_d_ci95,
            "d_std": [f.std(f"d{i}") if f"d{i}" in f.names else None for i in (1, 2, 3)],
            "bias": per_log("bias") if f.bias else None,
            "wind": per_log("wind") if f.wind else None,
            "wind_ci95": per_log("wind", ci=True) if f.wind else None,
            "quadratic": {f"c{i}": f.value(f"c{i}") for i in (1, 2)} if f.quadratic else None,
        }

    def verdicts(self) -> tuple[list[str | None], list[list[str | None]]]:
        """Why an axis is not reported (per body axis x, y, z: the model does not fit it) and
        why a wind component is not determined (per log, per world component x, y, z); None
        where the number is reported. See :mod:`quadlog.identify.plausible`."""
        raw = self._raw()
        b = self.options.plausibility
        quad = raw["quadratic"] or {}
        axes: list[str | None] = []
        for a in range(3):
            offs = [row[a] for row in raw["bias"]] if raw["bias"] is not None else []
            axes.append(
                axis_misfit(a, raw["d"][a], quad.get(f"c{a + 1}"), offs, b, raw["d_ci95"][a])
            )
        dropped = self.diagnostics.get("z_axis_dropped")
        if raw["d"][2] is None and isinstance(dropped, str):
            axes[2] = dropped  # tried, did not fit, and x and y were fitted without it
        own = list(axes)  # each axis's own verdict, before the shared wind's
        if self.fit.wind:
            # one wind is fitted to every axis: an axis the model does not fit shapes that
            # wind, and through it the coefficients of the others
            bad = [a for a in self.fit.axes if axes[a] is not None]
            if bad:
                names = " and ".join("xyz"[a] for a in bad)
                see = ", ".join(f"d{a + 1}" for a in bad)
                for a in self.fit.axes:
                    if axes[a] is None:
                        axes[a] = (
                            f"fitted jointly with a wind that axis {names} also shaped, which "
                            f"the model does not fit (see {see}); fit without the wind, or "
                            "without that axis"
                        )
        winds: list[list[str | None]] = []
        if raw["wind"] is not None:
            bad_xy = [a for a in (0, 1) if own[a] is not None]
            horiz = None
            if bad_xy:
                horiz = (
                    f"the model does not fit axis {' and '.join('xyz'[a] for a in bad_xy)} "
                    f"(see {', '.join(f'd{a + 1}' for a in bad_xy)})"
                )
            elif 2 in self.fit.axes and own[2] is not None:
                horiz = "the wind was fitted with axis z, which the model does not fit (see d3)"
            z_why = "the model does not fit axis z (see d3)" if own[2] is not None else None
            if raw["d"][2] is None and z_why is None:
                z_why = "the vertical wind needs the z axis (thrust)"
            elif z_why is None and raw["d_ci95"][2][0] <= 0:
                z_why = (
                    "d3 is not clearly above zero, so the vertical airspeed barely "
                    "changes the forces"
                )
            for w, ci in zip(raw["wind"], raw["wind_ci95"], strict=True):
                winds.append(wind_undetermined(w, ci, [horiz, horiz, z_why], b))
        return axes, winds

    def to_dict(self) -> dict[str, Any]:
        """The JSON contract (DESIGN.md section 5). A number the data do not determine is
        None, its reason in ``not_determined`` and the number itself under ``raw``."""
        f = self.fit
        nk = len(f.log_names)
        raw = self._raw()
        axes_why, winds_why = self.verdicts()
        why: dict[str, str] = {}
        d = list(raw["d"])
        d_ci = list(raw["d_ci95"])
        d_std = list(raw["d_std"])
        bias = None if raw["bias"] is None else [list(r) for r in raw["bias"]]
        quad = None if raw["quadratic"] is None else dict(raw["quadratic"])
        for a, reason in enumerate(axes_why):
            if reason is None:
                continue
            why[f"d{a + 1}"] = reason
            d[a] = d_ci[a] = d_std[a] = None
            for row in bias or []:
                row[a] = None
            if quad is not None and f"c{a + 1}" in quad:
                quad[f"c{a + 1}"] = None
        wind = None if raw["wind"] is None else [list(r) for r in raw["wind"]]
        wind_ci = None if raw["wind_ci95"] is None else [list(r) for r in raw["wind_ci95"]]
        for k, comps in enumerate(winds_why):
            for j, reason in enumerate(comps):
                if reason is None:
                    continue
                assert wind is not None and wind_ci is not None
                why[f"wind_{'xyz'[j]}" + (f"[{k}]" if nk > 1 else "")] = reason
                wind[k][j] = None
                wind_ci[k][j] = None

        exc = self.excitation
        hinted = list(self.hinted)
        if exc is not None:
            for key in list(why):
                names = _quantities(key)
                clause = exc.clause(names)
                if clause is not None:
                    why[key] = f"{why[key]}; {clause}"
                    hinted += names

        def one(x: Sequence[object] | None) -> object:
            return x if nk > 1 or x is None else x[0]

        by_height = self.diagnostics.get("wind_by_height")
        if by_height is not None and wind is not None:
            by_height = [_bands_as_wind(prof, wind[k]) for k, prof in enumerate(by_height)]
        rmse = float(np.sqrt(np.mean(f.residuals**2, axis=0))[0]) if f.residuals.size else None
        raw_out = {**raw, "bias": one(raw["bias"]), "wind": one(raw["wind"])}
        raw_out["wind_ci95"] = one(raw["wind_ci95"])
        return {
            "d": d,
            "d_ci95": d_ci,
            "d_std": d_std,
            "bias": one(bias),
            "wind": one(wind),
            "wind_ci95": one(wind_ci),
            "wind_by_height": one(by_height),
            "quadratic": quad,
            "not_determined": why,
            "what_to_fly": None if exc is None else exc.what_to_fly(hinted),
            "raw": raw_out,
            "plausibility": dataclasses.asdict(self.options.plausibility),
            "r2": f.r2,
            "rmse": [float(x) for x in np.sqrt(np.mean(f.residuals**2, axis=0))],
            "rmse_overall": rmse,
            "n_samples": f.n_samples,
            "model": {
                "kind": self.options.model,
                "loss": self.options.loss,
                "nonneg": self.options.nonneg,
                "solver": "closed form" if not f.extra else "cvxpy (CLARABEL)",
                "convex": f.extra or None,
                "axes": ["xyz"[a] for a in f.axes],
                "bias": f.bias,
                "wind": f.wind,
                "equation": "acc_a = -d_a (R^T (v - w))_a + b_a"
                + (" - c_a |u| u_a" if f.quadratic else ""),
                "units": {"d": "1/s (mass-normalised)", "bias": "m/s^2", "wind": "m/s NED"},
            },
            "uncertainty": {
                "method": "Newey-West HAC (Bartlett), Andrews AR(1) bandwidth from the scores",
                "bandwidth_samples": f.bandwidth,
                "level": 0.95,
            },
            "diagnostics": self.diagnostics,
            "validation": self.validation,
            "selection": self.selections,
            "warnings": self.warnings,
            "sources": self.sources,
        }

    def to_toml(self) -> str:
        """``drag.toml``: identified values; an axis without a usable estimate (not fitted, or
        one the model does not fit) is written as 0.0 and listed in ``not_identified``, with
        the reason in ``[drag.not_determined]``."""
        d = self.to_dict()
        usable = [x if x is not None and x >= 0 else None for x in d["d"]]
        vals = ", ".join("0.0" if x is None else f"{x:.6g}" for x in usable)
        lines = [
            "# Drag identified by quadlog identify (mass-normalised D, 1/s).",
            "# Axes without a usable estimate are written as 0.0 and listed in 'not_identified'.",
            "[drag]",
            f"d = [{vals}]",
            "d_ci95 = ["
            + ", ".join("[]" if c is None else f"[{c[0]:.6g}, {c[1]:.6g}]" for c in d["d_ci95"])
            + "]",
            "not_identified = ["
            + ", ".join(f'"d{i + 1}"' for i, x in enumerate(usable) if x is None)
            + "]",
            f'model = "{self.options.model}"',
            f"n_samples = {d['n_samples']}",
            "sources = [" + ", ".join(toml_string(s) for s in self.sources) + "]",
        ]
        reasons = {k: v for k, v in d["not_determined"].items() if k.startswith("d")}
        if reasons:
            lines.append("[drag.not_determined]")
            lines += [f"{k} = {toml_string(v)}" for k, v in reasons.items()]
        return "\n".join(lines) + "\n"


def _quantities(key: str) -> list[str]:
    """The fitted parameters behind a ``not_determined`` key: ``d1`` -> d1, c1 and the offset
    of axis x (an axis is not reported for any of them); ``wind_x[0]`` -> itself."""
    if key in ("d1", "d2", "d3"):
        a = int(key[1]) - 1
        return [key, f"c{a + 1}", f"bias_{'xyz'[a]}"]
    return [key]


def toml_string(s: str) -> str:
    """``s`` as a TOML basic string with every character it cannot hold raw escaped: quote,
    backslash, and every control character (a newline or ESC from a log's vehicle or file name)
    as ``\\uXXXX`` (JSON's escapes are TOML's), so quadlog can always read its own file."""
    return json.dumps(s, ensure_ascii=False).replace("\x7f", "\\u007f")  # TOML forbids DEL raw


def _rotor_columns(log: FlightLog) -> list[str]:
    cols = []
    i = 1
    while f"rotor_speed_{i}" in log:
        cols.append(f"rotor_speed_{i}")
        i += 1
    return cols


def data_of(
    log: FlightLog, mask: NDArray[np.bool_], use_z: bool, mass: float | None, source: str = "auto"
) -> DragData:
    """Samples for the fit. The z axis's thrust comes, with ``source="auto"``, from measured
    rotor speeds when the log has them (``sum w_i^2``, its scale ``k_f/m`` estimated: rotor
    thrust is proportional to the square of rotor speed), else from the logged thrust (newtons
    with the mass, or normalised with an estimated scale)."""
    if not {"acc_x", "acc_y", "acc_z"} <= set(log.columns):
        raise IdentifyError(
            log.source or "log",
            "no accelerometer columns (acc_x, acc_y, acc_z): "
            "identification needs the IMU's specific force",
        )
    thrust = None
    scale = None
    if use_z:
        rotors = _rotor_columns(log)
        if rotors and source in ("auto", "rotor_speeds"):
            thrust = np.sum([log[c][mask] ** 2 for c in rotors], axis=0)
        elif "thrust" in log and mass is not None and source != "rotor_speeds":
            thrust = log["thrust"][mask]
            scale = 1.0 / mass
        elif "thrust_normalized" in log and source != "rotor_speeds":
            thrust = log["thrust_normalized"][mask]
    return DragData(
        log.t[mask],
        log.vec("acc")[mask],
        log.v[mask],
        quat_to_rot(log.q[mask]),
        thrust,
        scale,
        log.source,
    )


def identify(
    logs: Sequence[FlightLog],
    options: IdentifyOptions | None = None,
    validate: Sequence[FlightLog] = (),
) -> IdentifyResult:
    """Identify D shared by ``logs`` (one vehicle); per-log bias and wind when enabled.

    A least-squares solve that LAPACK cannot finish (values that pass the plausibility limits
    but leave the system numerically degenerate) is an :class:`IdentifyError` naming the logs.
    """
    try:
        return _identify(logs, options, validate)
    except np.linalg.LinAlgError as err:
        names = ", ".join(dict.fromkeys(lg.source for lg in logs if lg.source)) or "identify"
        raise IdentifyError(
            names, f"the least-squares fit did not converge ({err}): the samples are degenerate"
        ) from None


def _identify(
    logs: Sequence[FlightLog],
    options: IdentifyOptions | None,
    validate: Sequence[FlightLog],
) -> IdentifyResult:
    opt = options or IdentifyOptions()
    if not logs:
        raise IdentifyError("identify", "no logs given")
    if opt.model not in ("linear", "quadratic"):
        raise IdentifyError("--model", f"must be linear or quadratic, got {opt.model!r}")
    if opt.thrust_source not in ("auto", "rotor_speeds", "thrust"):
        raise IdentifyError(
            "--thrust-source", f"must be auto, rotor_speeds or thrust, got {opt.thrust_source!r}"
        )
    warnings: list[str] = derived_sensor_warnings([*logs, *validate])
    masses = [opt.mass if opt.mass is not None else lg.meta.mass for lg in logs]
    for lg, m in [*zip(logs, masses, strict=True), *((v, opt.mass) for v in validate)]:
        why = implausible(lg, m)
        if why is not None:
            raise IdentifyError(lg.source or "log", f"refused before the fit: {why}")
    can_z = all(
        ("thrust" in lg and m is not None) or "thrust_normalized" in lg or bool(_rotor_columns(lg))
        for lg, m in zip(logs, masses, strict=True)
    )
    if opt.axes == "auto":
        axes = (0, 1, 2) if can_z else (0, 1)
        if not can_z:
            warnings.append(
                "d3 not identified: it needs thrust (and the mass for thrust in newtons)"
            )
    elif opt.axes in ("xy", "xyz"):
        axes = (0, 1) if opt.axes == "xy" else (0, 1, 2)
        if 2 in axes and not can_z:
            raise IdentifyError(
                "--axes xyz", "d3 needs thrust in every log (and --mass for thrust in N)"
            )
    else:
        raise IdentifyError("--axes", f"must be xy, xyz or auto, got {opt.axes!r}")
    train: list[DragData] = []
    held: list[DragData] = []
    selections = []
    for lg, m in zip(logs, masses, strict=True):
        sel: Selection = select_samples(
            lg.to_dict(), m, min_speed=opt.min_speed, windows=opt.windows
        )
        sd = sel.to_dict()
        sd["source"] = lg.source
        selections.append(sd)
        n_kept = int(sel.mask.sum())
        if n_kept < 0.5 * len(lg) and n_kept >= MIN_SAMPLES:
            removed = ", ".join(f"{k} {v}" for k, v in sorted(sel.counts.items()) if v)
            warnings.append(
                f"{lg.source or 'log'}: only {n_kept} of {len(lg)} samples used "
                f"(removed: {removed}); check the frames and the selection"
            )
        if n_kept < MIN_SAMPLES:
            worst = max(sel.counts.items(), key=lambda kv: kv[1], default=("", 0))
            why = f" (most removed: {worst[0]}, {worst[1]} samples)" if worst[1] else ""
            raise IdentifyError(
                lg.source or "log",
                f"only {n_kept} usable samples of {len(lg)}; need at least {MIN_SAMPLES}{why}"
                f"; {_too_little(lg, 'all' if opt.wind else 'drag', MIN_SAMPLES)}",
            )
        data = data_of(lg, sel.mask, 2 in axes, m, opt.thrust_source)
        vb = np.einsum("nji,nj->ni", data.r, data.v)
        p90 = float(np.percentile(np.hypot(vb[:, 0], vb[:, 1]), 90))
        if p90 < 0.5:
            raise IdentifyError(
                lg.source or "log",
                f"no speed excitation: 90 % of the horizontal "
                f"body speed is below {p90:.2f} m/s (need > 0.5); "
                f"{_too_little(lg, 'all' if opt.wind else 'drag')}",
            )
        if len(logs) == 1 and opt.holdout > 0 and not validate:
            cut = int(len(data) * (1 - opt.holdout))
            train.append(_slice(data, slice(0, cut)))
            held.append(_slice(data, slice(cut, None)))
        else:
            train.append(data)
    if opt.loss not in ("l2", "huber"):
        raise IdentifyError("--loss", f"must be l2 or huber, got {opt.loss!r}")
    convex = opt.loss != "l2" or opt.nonneg
    if convex and opt.model == "quadratic":
        raise IdentifyError("--model quadratic", "is not available with --loss huber or --nonneg")
    fit = fit_drag(train, axes, bias=opt.bias, wind=opt.wind, quadratic=opt.model == "quadratic")
    z_dropped = None
    if opt.axes == "auto" and 2 in axes:
        # a z axis the model does not fit (its offset absorbs gravity, or d3 < 0) would pass
        # its error on to x and y through the shared wind: fit those without it
        z_why = _z_misfit(fit, opt.plausibility)
        if z_why is not None:
            z_dropped = z_why
            axes = (0, 1)
            warnings.append(
                "the z axis was fitted and left out, the model does not fit it (see d3): "
                f"D{' and the wind' if opt.wind else ''} fitted on x and y only"
            )
            fit = fit_drag(
                train, axes, bias=opt.bias, wind=opt.wind, quadratic=opt.model == "quadratic"
            )
    if convex:
        winds = None
        if opt.wind:
            winds = np.stack([_wind_vec(fit, k) for k in range(len(train))])
            warnings.append(
                "wind estimated by least squares and held fixed in the "
                f"{'robust' if opt.loss == 'huber' else 'constrained'} fit"
            )
        fit = fit_drag_convex(
            train,
            axes,
            bias=opt.bias,
            loss=opt.loss,
            huber_delta=opt.huber_delta,
            nonneg=opt.nonneg,
            winds=winds,
        )
        if winds is not None:
            fit = _with_winds(fit, winds, axes)
        active = fit.extra.get("active_constraints", [])
        for name in active if isinstance(active, list) else []:
            warnings.append(
                f"{name} is at its bound 0 (d >= 0 active): the data would prefer a "
                "negative value; its interval is not meaningful"
            )
    exc = _excitation(fit, train, logs, opt)
    hinted: list[str] = []
    diag: dict[str, Any] = {
        "z_axis_dropped": z_dropped,
        "condition_number": fit.condition_number,
        "heading_span_deg": [heading_span(lg.q) for lg in logs],
        "correlations": fit.correlations,
        "bandwidth_samples": fit.bandwidth,
        "iid_std_d": [
            math.sqrt(fit.cov_iid[fit.names.index(f"d{i}"), fit.names.index(f"d{i}")])
            if f"d{i}" in fit.names
            else None
            for i in (1, 2, 3)
        ],
    }
    if not opt.wind:
        check = _wind_check(train, axes, opt, fit)
        diag["wind_check"] = check
        for j, c in enumerate(check):
            if c["flag"]:
                name = logs[j].source if j < len(logs) else c["log"]
                rms = (
                    f"the residual RMS falls from {c['rms_without']:.3f} to "
                    f"{c['rms_with']:.3f} m/s^2. D fitted without wind is then biased"
                )
                if c["wind_m_s"] is None:
                    warnings.append(
                        f"{name}: the data fit a constant wind ({c['not_determined']}): with "
                        f"it {rms}; its speed is not determined"
                    )
                    continue
                wx, wy = c["wind_m_s"][:2]
                warnings.append(
                    f"{name}: the data fit a constant wind of ({wx:+.2f}, {wy:+.2f}) m/s "
                    f"(NED): with it {rms}: fit it with --wind"
                )
    if opt.wind and 2 not in axes:
        warnings.append("vertical wind not estimated (held at 0): it needs the z axis (thrust)")
    for i, span in enumerate(diag["heading_span_deg"]):
        if opt.wind and opt.bias and span < 90:
            more = exc.clause(["wind_x", "wind_y"]) if exc is not None else None
            warnings.append(
                f"{logs[i].source}: heading spans only {span:.0f} deg: a constant wind "
                "and an accelerometer bias look alike and cannot be separated well"
                + (f" ({more})" if more else "")
            )
            hinted += ["wind_x", "wind_y"] if more else []
    bad_corr = {k: v for k, v in fit.correlations.items() if "wind" in k and abs(v) > 0.9}
    if bad_corr:
        k, v = max(bad_corr.items(), key=lambda kv: abs(kv[1]))
        more = exc.clause(["wind_x", "wind_y"]) if exc is not None else None
        if more and ("wind_x" in hinted or "wind_y" in hinted):
            more = None  # said with the heading span above
        warnings.append(
            f"wind and bias strongly correlated ({k}: {v:+.2f}); their split is unreliable"
            + (f" ({more})" if more else "")
        )
        hinted += ["wind_x", "wind_y"] if more else []
    for i in (1, 2, 3):
        if f"d{i}" in fit.names:
            lo, hi = fit.ci95(f"d{i}")
            if fit.value(f"d{i}") >= 0 and lo <= 0:
                more = exc.clause([f"d{i}"]) if exc is not None else None
                warnings.append(
                    f"d{i} is not distinguishable from zero (95 % interval {lo:.3f} .. {hi:.3f})"
                    + (f": {more}" if more else "")
                )
                hinted += [f"d{i}"] if more else []
    if opt.wind and "d3" in fit.names and fit.ci95("d3")[0] <= 0:
        warnings.append(
            "vertical wind unreliable: d3 is not clearly above zero, so the vertical "
            "airspeed barely changes the forces"
        )
    if fit.condition_number > 1e3:
        warnings.append(f"ill-conditioned fit (condition number {fit.condition_number:.0f})")
    validation = _validate(fit, train, held, validate, opt, axes, masses)
    res = IdentifyResult(
        fit, opt, selections, warnings, diag, validation, [lg.source for lg in logs], exc, hinted
    )
    if opt.wind and not convex:
        _add_bands(res, train, logs)
    return res


def _add_bands(res: IdentifyResult, train: Sequence[DragData], logs: Sequence[FlightLog]) -> None:
    """The wind per height band beside the constant wind (:mod:`quadlog.identify.gradient`),
    into ``res``'s diagnostics and warnings: each band gated as the constant wind is, and
    none (their figures under ``raw``) for a log whose constant wind is not determined
    horizontally."""
    grounds = [max(0.0, float(np.percentile(lg["p_z"], 95))) for lg in logs]
    heights = [
        g - np.interp(d.t, lg.t, lg["p_z"]) for d, lg, g in zip(train, logs, grounds, strict=True)
    ]
    winds_why = res.verdicts()[1]
    held = [[None, None, w[2]] for w in winds_why] if winds_why else None
    bounds = res.options.plausibility
    profiles = wind_by_height(train, heights, res.fit, grounds, bounds, held)
    out: list[dict[str, object]] = []
    for k, (lg, prof) in enumerate(zip(logs, profiles, strict=True)):
        if not isinstance(prof, WindProfile):
            out.append({"not_determined": prof})
            continue
        why = winds_why[k][:2] if winds_why else ["no constant wind", None]
        if any(x is not None for x in why):
            out.append(
                {
                    "not_determined": "the log's constant wind is not determined: no bands",
                    "raw": prof.to_dict(),
                }
            )
            continue
        out.append(prof.to_dict())
        if prof.changes_with_height:
            res.warnings.append(f"{lg.source or 'log'}: {prof.verdict}")
    res.diagnostics["wind_by_height"] = out


def _too_little(
    log: FlightLog, purpose: str, samples: int | None = None, autopilot: str | None = None
) -> str:
    """What to fly when ``log`` is too short (``samples`` needed: the airborne time they take
    at the log's rate) or too slow to fit: :func:`quadlog.identify.excitation.too_little`."""
    from quadlog.identify.excitation import too_little

    airborne = None
    t = log.t
    if samples is not None and len(t) > 1 and t[-1] > t[0]:
        airborne = samples / ((len(t) - 1) / float(t[-1] - t[0]))
    ap = autopilot or log_autopilot(log.meta.extra.get("format"), log.meta.extra.get("autopilot"))
    head = f"about {airborne:.0f} s airborne at this log's rate; " if airborne else ""
    return head + too_little(log.meta.vehicle, ap, purpose, airborne)


def _excitation(
    fit: DragFit, train: Sequence[DragData], logs: Sequence[FlightLog], opt: IdentifyOptions
) -> Excitation | None:
    """What the fitted samples lack (:mod:`quadlog.identify.excitation`), with the plan
    command's vehicle, autopilot and expected wind from the logs and the fit."""
    if fit.extra:  # a convex fit: its covariance is not the least-squares one
        return None
    b = opt.plausibility
    exc = identify_excitation(fit, train, b.max_wind_ci, b.max_offset, b.max_wind_horizontal)
    if exc is None:
        return None
    exc.vehicle = next((lg.meta.vehicle for lg in logs if lg.meta.vehicle), None)
    exc.autopilot = next(
        (
            ap
            for lg in logs
            if (ap := log_autopilot(lg.meta.extra.get("format"), lg.meta.extra.get("autopilot")))
        ),
        None,
    )
    return exc


def _bands_as_wind(prof: Mapping[str, object], wind: list[float | None]) -> Mapping[str, object]:
    """A log's wind per height band as its constant wind is reported: none where that wind is
    not determined horizontally, no vertical component where its vertical one is not."""
    rows = prof.get("bands")
    if not isinstance(rows, list):
        return prof
    if any(x is None for x in wind[:2]):
        return {"not_determined": "the log's constant wind is not determined: no bands"}
    if wind[2] is not None:
        return prof
    bands = [
        {
            **b,
            "wind": [*b["wind"][:2], None],
            "ci95": [*b["ci95"][:2], None],
            "not_determined": [
                *b["not_determined"][:2],
                b["not_determined"][2] or "the log's constant vertical wind is not determined",
            ],
        }
        for b in rows
    ]
    return {**prof, "bands": bands}


def _z_misfit(fit: DragFit, bounds: Plausibility) -> str | None:
    """Why the model does not fit the z axis of ``fit`` (None: it may)."""
    offs = [
        fit.value(f"bias_z[{k}]") for k in range(len(fit.log_names)) if f"bias_z[{k}]" in fit.names
    ]
    return axis_misfit(2, fit.value("d3"), None, offs, bounds, fit.ci95("d3"))


def _with_winds(fit: DragFit, winds: NDArray[np.float64], axes: tuple[int, ...]) -> DragFit:
    """Attach fixed winds to a convex fit as parameters with zero variance (held, not fitted)."""
    nw = 3 if 2 in axes else 2
    names = fit.names + [f"wind_{c}[{k}]" for k in range(winds.shape[0]) for c in "xyz"[:nw]]
    p = len(fit.names)
    q = len(names)
    cov = np.zeros((q, q))
    cov[:p, :p] = fit.cov
    cov_iid = np.zeros((q, q))
    cov_iid[:p, :p] = fit.cov_iid
    return dataclasses.replace(
        fit,
        names=names,
        params=np.concatenate([fit.params, winds[:, :nw].ravel()]),
        cov=cov,
        cov_iid=cov_iid,
        wind=True,
    )


WIND_CHECK_SPEED = 0.5  # m/s: a fitted wind slower than this is not reported
WIND_CHECK_Z = 5.0  # the fitted wind must be this many (HAC) standard errors from zero
WIND_CHECK_RMS = 0.9  # ... and lower the residual RMS to this fraction or below
WIND_CHECK_SAMPLES = 20_000  # per log: longer logs are checked on evenly strided samples


class WindCheck(TypedDict):
    """One log's answer of :func:`_wind_check` (``diagnostics["wind_check"]``)."""

    log: str
    samples: int
    wind_m_s: list[float] | None
    not_determined: str | None
    raw: dict[str, list[float]]
    z: float
    rms_without: float
    rms_with: float
    flag: bool


def _wind_check(
    train: list[DragData], axes: tuple[int, ...], opt: IdentifyOptions, fit: DragFit
) -> list[WindCheck]:
    """Does a constant wind explain the data that the no-wind fit left? Per log: the wind a
    wind fit finds, its z-score, the residual RMS with and without it, and whether all three
    say so (then D without wind is biased, and the user is told). Logs longer than
    ``WIND_CHECK_SAMPLES`` are checked on evenly strided samples, so that the check costs
    about as much for a one-hour log as for a five-minute one."""
    steps = [max(1, -(-len(d) // WIND_CHECK_SAMPLES)) for d in train]
    sub = [_slice(d, slice(None, None, k)) for d, k in zip(train, steps, strict=True)]
    try:
        alt = fit_drag(sub, axes, bias=opt.bias, wind=True, quadratic=opt.model == "quadratic")
    except (ValueError, np.linalg.LinAlgError):
        return []
    out: list[WindCheck] = []
    off = off_sub = 0
    nw = 3 if 2 in axes else 2
    # the no-wind fit's residuals on the same samples (a convex fit keeps the same layout)
    same = fit.residuals.shape[0] == sum(len(d) for d in train)
    for k, (d, step) in enumerate(zip(train, steps, strict=True)):
        n, n_sub = len(d), len(sub[k])
        r0 = fit.residuals[off : off + n : step] if same else None
        r1 = alt.residuals[off_sub : off_sub + n_sub]
        off += n
        off_sub += n_sub
        w = _wind_vec(alt, k)
        idx = [alt.names.index(f"wind_{c}[{k}]") for c in "xyz"[:nw]]
        cov = alt.cov[np.ix_(idx, idx)]
        try:
            z = float(np.sqrt(w[:nw] @ np.linalg.solve(cov, w[:nw])))
        except np.linalg.LinAlgError:
            z = 0.0
        rms0 = float(np.sqrt(np.mean(r0**2))) if r0 is not None else float("nan")
        rms1 = float(np.sqrt(np.mean(r1**2)))
        speed = float(np.hypot(w[0], w[1]))
        ci = [list(alt.ci95(f"wind_{c}[{k}]")) for c in "xy"]
        why = [
            x
            for x in wind_undetermined(
                [w[0], w[1], None], [*ci, None], [None, None, "not checked"], opt.plausibility
            )[:2]
            if x is not None
        ]
        out.append(
            {
                "log": d.name,
                "samples": n_sub,
                "wind_m_s": None if why else w.tolist(),
                "not_determined": why[0] if why else None,
                "raw": {"wind_m_s": w.tolist()},
                "z": z,
                "rms_without": rms0,
                "rms_with": rms1,
                "flag": bool(
                    speed > WIND_CHECK_SPEED and z > WIND_CHECK_Z and rms1 <= WIND_CHECK_RMS * rms0
                ),
            }
        )
    return out


def _wind_vec(fit: DragFit, k: int = 0) -> NDArray[np.float64]:
    return np.array(
        [fit.value(f"wind_{c}[{k}]") if f"wind_{c}[{k}]" in fit.names else 0.0 for c in "xyz"]
    )


def _slice(d: DragData, s: slice) -> DragData:
    return DragData(
        d.t[s],
        d.acc[s],
        d.v[s],
        d.r[s],
        None if d.thrust is None else d.thrust[s],
        d.thrust_scale,
        d.name,
    )


def _predict(
    fit: DragFit,
    d: DragData,
    k: int,
    wind: NDArray[np.float64] | None,
    bias: NDArray[np.float64] | None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    w = np.zeros(3) if wind is None else wind
    u = np.einsum("nji,nj->ni", d.r, d.v - w)
    ys = []
    ps = []
    for a in fit.axes:
        pred = -fit.value(f"d{a + 1}") * u[:, a]
        if fit.quadratic and a < 2:
            pred -= fit.value(f"c{a + 1}") * quadratic_term(u, a)
        if bias is not None:
            pred += bias[a]
        y = d.acc[:, a].copy()
        if a == 2 and d.thrust is not None:
            s = d.thrust_scale if d.thrust_scale is not None else fit.value("thrust_scale")
            y = y + s * d.thrust
        ys.append(y)
        ps.append(pred)
    return np.stack(ys, axis=1), np.stack(ps, axis=1)


def _scores(y: NDArray[np.float64], p: NDArray[np.float64]) -> dict[str, object]:
    e = y - p
    ss = np.sum((y - y.mean(axis=0)) ** 2, axis=0)
    return {
        "r2": [
            float(1 - np.sum(e[:, i] ** 2) / ss[i]) if ss[i] > 0 else None
            for i in range(y.shape[1])
        ],
        "rmse": [float(x) for x in np.sqrt(np.mean(e**2, axis=0))],
        "n_samples": int(y.shape[0]),
    }


VALIDATE_METHOD = (
    "D fixed (with c and the thrust scale where fitted); only the offsets refitted on this "
    "log: the bias, and the wind when fitted with --wind"
)


def _refit_offsets(
    fit: DragFit, d: DragData
) -> tuple[NDArray[np.float64] | None, NDArray[np.float64] | None]:
    """The nuisance terms of a new log with every drag term of ``fit`` held fixed: the
    per-axis bias (closed form, the mean residual) and, for a wind fit, the constant wind
    (Gauss-Newton over the wind with the bias solved at each step). Returns ``(bias, wind)``
    as 3-vectors, None where the fit has no such term."""
    ax = list(fit.axes)
    nw = 3 if 2 in fit.axes else 2

    def resid(wv: NDArray[np.float64]) -> NDArray[np.float64]:
        w = np.zeros(3)
        w[:nw] = wv
        y, p = _predict(fit, d, 0, w, None)
        r = y - p
        return r - r.mean(axis=0) if fit.bias else r

    wind = None
    if fit.wind:
        from scipy.optimize import least_squares  # scipy only when a fit runs

        sol = least_squares(
            lambda wv: resid(wv).ravel(), np.zeros(nw), method="lm", xtol=1e-10, ftol=1e-12
        )
        wind = np.zeros(3)
        wind[:nw] = sol.x
    bias = None
    if fit.bias:
        y, p = _predict(fit, d, 0, wind, None)
        bias = np.zeros(3)
        bias[ax] = (y - p).mean(axis=0)
    return bias, wind


def _validate(
    fit: DragFit,
    train: list[DragData],
    held: list[DragData],
    others: Sequence[FlightLog],
    opt: IdentifyOptions,
    axes: tuple[int, ...],
    masses: list[float | None],
) -> dict[str, object]:
    out: dict[str, Any] = {}
    if held:
        bias = None
        if fit.bias:
            bias = np.array(
                [fit.value(f"bias_{c}[0]") if f"bias_{c}[0]" in fit.names else 0.0 for c in "xyz"]
            )
        wind = _wind_vec(fit) if fit.wind else None
        y, p = _predict(fit, held[0], 0, wind, bias)
        out["holdout"] = {
            "method": f"time split: last {opt.holdout:.0%} of the log",
            **_scores(y, p),
        }
    for lg in others:
        m = opt.mass if opt.mass is not None else lg.meta.mass
        sel = select_samples(lg.to_dict(), m, min_speed=opt.min_speed)
        if int(sel.mask.sum()) < MIN_SAMPLES:
            out.setdefault("logs", []).append(
                {"source": lg.source, "error": "too few usable samples"}
            )
            continue
        d = data_of(lg, sel.mask, 2 in axes, m, opt.thrust_source)
        bias, wind = _refit_offsets(fit, d)
        out.setdefault("logs", []).append(
            {
                "source": lg.source,
                "method": VALIDATE_METHOD,
                **_scores(*_predict(fit, d, 0, wind, bias)),
            }
        )
    return out
