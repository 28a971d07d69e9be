"""Offline replicas of the autopilots' drag-fusion wind estimates (``px4_drag``,
``ardupilot_drag``): a two-state wind filter (:func:`quadlog.core.laws.run_drag_fusion`) with
the autopilot's measurement model, run with a vehicle's parameters on a log's velocity,
attitude and accelerometer at their logged rates.

Which model and noise settings, from the parameters (sources in
:mod:`quadlog.identify.autopilot`):

- PX4 with ``EKF2_MCOEF`` (EKF2, v1.13+): momentum term with ``sqrt(rho/1.225)``, elliptic blend
  of the two BCOEF, ``R = max(EKF2_DRAG_NOISE, 0.5)`` (a variance), wind process variance
  ``EKF2_WIND_NSD^2`` per second.
- PX4 without ``EKF2_MCOEF`` (the ECL EKF, PX4-ECL ``EKF/drag_fusion.cpp`` commit
  005df7a88196cae6f95e29f83a486b5e832c8da8): bluff body only, per axis, fused only when both
  BCOEF are at least 1, ``R = EKF2_DRAG_NOISE`` with no floor, wind process variance
  ``(EKF2_WIND_NOISE dt)^2`` per 10 ms filter step.
- ArduPilot EKF3: per axis, ``R = max(EK3_DRAG_M_NSE, 0.5)^2``, wind process variance
  ``(EK3_WIND_P_NSE dt)^2`` per 12 ms filter step (EKF3's target period).

Both start at zero wind with variance 1 (m/s)^2 and gate innovations at 5 sigma. As the
onboard filters, the replica carries an accelerometer-bias state on body x and y (the
measurement is ``acc - bias``): switch-on 1-sigma ``EKF2_ABIAS_INIT`` (0.2 m/s^2), process
noise ``EKF2_ACC_B_NOISE`` (0.003 m/s^3) per filter step, held within ``EKF2_ABL_LIM``
(0.4 m/s^2); EKF3: ``EK3_ABIAS_P_NSE`` with an assumed 0.2 m/s^2 and 1 m/s^2. Onboard, that
bias is learned mostly from GPS velocity fusion; here only drag fusion and its prior inform
it, so it separates from the wind only as the heading turns. What the replica leaves out:
the estimator's other states (velocity and attitude uncertainty enter its innovation
variance), its drag samples (the estimators fuse the mean of at least 5 filter-rate IMU
samples, PX4-ECL ``EKF/estimator_interface.cpp`` ``setIMUData``; the replica the log's own
accelerometer samples, a 4 ms integral each in the v1.9 Auterion log), its fusion rate and
its in-air switch (the replica runs over the whole log).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from quadlog.core.laws import DRAG_EKF2, DRAG_PER_AXIS, run_drag_fusion
from quadlog.errors import InvalidValueError, QuadlogError
from quadlog.identify.autopilot import (
    ESTIMATOR_LABELS,
    RHO_SL,
    ParamRow,
    estimator_density,
    px4_estimator,
    tune,
)
from quadlog.model.flightlog import FlightLog
from quadlog.replay.results import (
    DragFusionEstimate,
    RecommendedReplica,
    ReplicaComparison,
    ReplicaVsWso,
)

__all__ = [
    "DRAG_ESTIMATORS",
    "DragFusionRun",
    "RecommendedParameters",
    "drag_fusion_replay",
    "drag_fusion_replays",
    "recommended_parameters",
]

DRAG_ESTIMATORS = ("px4_drag", "ardupilot_drag")
EKF_DT = {"ecl": 0.01, "ekf3": 0.012}  # s: the filter period the per-step noise assumes
DEFAULTS = {  # each parameter's default in the sources read, used when a log lacks it
    "EKF2_DRAG_NOISE": 2.5,
    "EKF2_MCOEF": 0.15,  # params_drag.yaml; unknown parameters are taken as EKF2 (v1.13+)
    "EKF2_BCOEF_X": 100.0,
    "EKF2_BCOEF_Y": 100.0,
    "EKF2_WIND_NSD": 0.05,
    "EKF2_WIND_NOISE": 0.1,
    "EK3_DRAG_M_NSE": 0.5,
    "EK3_DRAG_MCOEF": 0.0,
    "EK3_DRAG_BCOEF_X": 0.0,
    "EK3_DRAG_BCOEF_Y": 0.0,
    "EK3_WIND_P_NSE": 0.2,
    # the accelerometer-bias state: ekf2_params.c / params yaml (PX4, ECL and EKF2 alike)
    "EKF2_ABIAS_INIT": 0.2,  # 1-sigma switch-on bias, m/s^2
    "EKF2_ACC_B_NOISE": 0.003,  # bias process noise, m/s^3
    "EKF2_ABL_LIM": 0.4,  # bias learning limit, m/s^2
    "EK3_ABIAS_P_NSE": 0.003,  # AP_NavEKF3.cpp ABIAS_P_NSE (m/s^3)
}
EK3_BIAS_INIT = 0.2  # m/s^2, assumed (EKF3's initial bias variance is not read here)
EK3_BIAS_LIM = 1.0  # m/s^2, assumed


@dataclasses.dataclass
class DragFusionRun:
    columns: dict[str, NDArray[np.float64]]
    estimate: DragFusionEstimate
    warnings: list[str]


ECL_DEFAULTS = {"EKF2_BCOEF_X": 25.0, "EKF2_BCOEF_Y": 25.0}  # ekf2_params.c (the ECL era)


def _get(
    params: Mapping[str, float],
    name: str,
    used: dict[str, float | None],
    defaults: Mapping[str, float] = DEFAULTS,
) -> float:
    v = params.get(name)
    used[name] = None if v is None else float(v)
    return float(v) if v is not None else defaults.get(name, DEFAULTS[name])


def _settings(
    name: str, params: Mapping[str, float], air_density: float = RHO_SL, bias_state: bool = True
) -> tuple[NDArray[np.float64], NDArray[np.float64], str, dict[str, float | None], list[str]]:
    used: dict[str, float | None] = {}
    warnings: list[str] = []
    if name == "px4_drag":
        ecl = px4_estimator(params) == "ecl"
        dflt = {**DEFAULTS, **ECL_DEFAULTS} if ecl else DEFAULTS
        bx = _get(params, "EKF2_BCOEF_X", used, dflt)
        by = _get(params, "EKF2_BCOEF_Y", used, dflt)
        noise = _get(params, "EKF2_DRAG_NOISE", used)
        if not ecl:
            m = _get(params, "EKF2_MCOEF", used)
            use = (m > 0.001, bx > 1.0, by > 1.0)
            kind, label = DRAG_EKF2, ESTIMATOR_LABELS["ekf2"]
            r_acc = max(noise, 0.5)
            q_rate = _get(params, "EKF2_WIND_NSD", used) ** 2
            dens = estimator_density("ekf2", air_density)
        else:
            ok = bx >= 1.0 and by >= 1.0
            use = (False, ok, ok)
            kind, label = DRAG_PER_AXIS, ESTIMATOR_LABELS["ecl"]
            r_acc = noise
            q_rate = _get(params, "EKF2_WIND_NOISE", used) ** 2 * EKF_DT["ecl"]
            dens, m = estimator_density("ecl", air_density), 0.0
    else:
        m = _get(params, "EK3_DRAG_MCOEF", used)
        bx = _get(params, "EK3_DRAG_BCOEF_X", used)
        by = _get(params, "EK3_DRAG_BCOEF_Y", used)
        use = (m > 0.001, bx > 1.0, by > 1.0)
        kind, label = DRAG_PER_AXIS, ESTIMATOR_LABELS["ekf3"]
        r_acc = max(_get(params, "EK3_DRAG_M_NSE", used), 0.5) ** 2
        q_rate = _get(params, "EK3_WIND_P_NSE", used) ** 2 * EKF_DT["ekf3"]
        dens = estimator_density("ekf3", air_density)
    if bias_state and name == "px4_drag":
        b0 = _get(params, "EKF2_ABIAS_INIT", used) ** 2
        qb = _get(params, "EKF2_ACC_B_NOISE", used) ** 2 * EKF_DT["ecl"]
        blim = _get(params, "EKF2_ABL_LIM", used)
    elif bias_state:
        b0, blim = EK3_BIAS_INIT**2, EK3_BIAS_LIM
        qb = _get(params, "EK3_ABIAS_P_NSE", used) ** 2 * EKF_DT["ekf3"]
    else:
        b0 = qb = blim = 0.0
    missing = sorted(k for k, v in used.items() if v is None)
    if missing:
        warnings.append(
            f"{name}: the parameters do not give {', '.join(missing)}: the source's defaults used"
        )
    kx = 1.0 / bx if use[1] else 0.0
    ky = 1.0 / by if use[2] else 0.0
    model = np.array([kind, m, kx, ky, *(1.0 if on else 0.0 for on in use), dens])
    stop = 1.0 if name == "ardupilot_drag" else 0.0
    filt = np.array([r_acc, q_rate, 1.0, 5.0, stop, b0, qb, blim])
    return model, filt, label, used, warnings


def _second_half(t: NDArray[np.float64]) -> NDArray[np.bool_]:
    out: NDArray[np.bool_] = t >= t[0] + 0.5 * (t[-1] - t[0])
    return out


def drag_fusion_replay(
    log: FlightLog,
    name: str,
    params: Mapping[str, float],
    *,
    air_density: float = RHO_SL,
    label: str | None = None,
    wso: NDArray[np.float64] | None = None,
    bias_state: bool = True,
) -> DragFusionRun:
    """Run the replica ``name`` (``px4_drag`` or ``ardupilot_drag``) over ``log`` with the
    vehicle's ``params`` (autopilot names; missing ones take the source's defaults, and the
    result says which) at ``air_density`` (kg/m^3). Columns are named after ``label``
    (default ``name``): ``v_w_hat_<label>_{x,y}``, ``wind_var_...``, ``drag_innov_...``.
    ``wso``: the WSO's horizontal wind (N, 2; NED) to compare with over the second half.
    ``bias_state``: estimate the accelerometer bias on body x and y as well (as the onboard
    filters do; columns ``acc_bias_hat_<label>_{x,y}``), with the estimator's switch-on
    uncertainty, process noise and learning limit."""
    if name not in DRAG_ESTIMATORS:
        msg = f"unknown {name!r}; known: {', '.join(DRAG_ESTIMATORS)}"
        raise InvalidValueError("--estimators", msg)
    if not log.has("acc"):
        raise InvalidValueError(
            log.source or "log", f"{name} needs the accelerometer (acc_x, acc_y, acc_z)"
        )
    col = label or name
    model, filt, model_label, used, warnings = _settings(name, params, air_density, bias_state)
    if not (model[4] > 0.5 or model[5] > 0.5 or model[6] > 0.5):
        warnings.append(f"{col}: with these parameters the estimator fuses no drag at all")
    n = len(log)
    w = np.empty((n, 2))
    var = np.empty((n, 2))
    innov = np.empty((n, 2))
    fused = np.empty((n, 2))
    bias = np.empty((n, 2))
    acc = np.ascontiguousarray(log.vec("acc")[:, :2])
    run_drag_fusion(
        model,
        filt,
        log.t,
        np.ascontiguousarray(log.v),
        np.ascontiguousarray(log.q),
        acc,
        w,
        var,
        innov,
        fused,
        bias,
    )
    t = log.t
    last = t >= t[-1] - 5.0
    tried = np.isfinite(innov)
    frac = [
        float(fused[:, a].sum() / tried[:, a].sum()) if tried[:, a].any() else 0.0 for a in (0, 1)
    ]
    cols = {
        f"v_w_hat_{col}_x": w[:, 0],
        f"v_w_hat_{col}_y": w[:, 1],
        f"wind_var_{col}_x": var[:, 0],
        f"wind_var_{col}_y": var[:, 1],
        f"drag_innov_{col}_x": innov[:, 0],
        f"drag_innov_{col}_y": innov[:, 1],
    }
    if bias_state:
        cols[f"acc_bias_hat_{col}_x"] = bias[:, 0]
        cols[f"acc_bias_hat_{col}_y"] = bias[:, 1]
    half = _second_half(t)
    comp = None
    if "px4_wind_x" in log and "px4_wind_y" in log:
        ap = np.stack([log["px4_wind_x"], log["px4_wind_y"]], axis=1)
        diff = w[half] - ap[half]
        comp = ReplicaComparison(
            columns=["px4_wind_x", "px4_wind_y"],
            autopilot_mean=ap[half].mean(axis=0).tolist(),
            replica_mean=w[half].mean(axis=0).tolist(),
            mean_difference=diff.mean(axis=0).tolist(),
            rms_difference=np.sqrt(np.mean(diff**2, axis=0)).tolist(),
            window="second half of the flight",
        )
    vs_wso = None
    if wso is not None:
        ok = half & np.all(np.isfinite(wso), axis=1)
        if ok.any():
            diff = w[ok] - wso[ok]
            vs_wso = ReplicaVsWso(
                wso_mean=wso[ok].mean(axis=0).tolist(),
                replica_mean=w[ok].mean(axis=0).tolist(),
                mean_difference=diff.mean(axis=0).tolist(),
                rms_difference=np.sqrt(np.mean(diff**2, axis=0)).tolist(),
                window="second half of the flight",
            )
    est = DragFusionEstimate(
        model=model_label,
        parameters=used,
        settings={
            "r_acc_m2_s4": float(filt[0]),
            "wind_process_variance_per_s": float(filt[1]),
            "initial_wind_variance": float(filt[2]),
            "gate_sigma": float(filt[3]),
            "initial_bias_variance": float(filt[5]),
            "bias_process_variance_per_s": float(filt[6]),
            "bias_limit_m_s2": float(filt[7]),
        },
        v_w_hat_mean_last5s=w[last].mean(axis=0).tolist(),
        accel_bias_last5s=bias[last].mean(axis=0).tolist() if bias_state else None,
        fused_fraction=frac,
        autopilot_wind=comp,
        wso_wind=vs_wso,
        air_density_kg_m3=float(air_density),
    )
    if not math.isfinite(float(np.sum(w[-1]))):
        warnings.append(f"{col}: the replica diverged (non-finite wind)")
    return DragFusionRun(cols, est, warnings)


@dataclasses.dataclass(frozen=True)
class RecommendedParameters:
    """What the "recommended" replica runs with: ``parameters`` (the current ones with each
    tune row applied: "set" its value, "disable (0)" 0, "keep current" the current value, or
    the source's default when the current one is unknown), the rows, and notes saying which
    parameter was not set from the fit and why."""

    estimator: str
    parameters: dict[str, float]
    rows: list[ParamRow]
    notes: list[str]


def recommended_parameters(
    log: FlightLog, name: str, current: Mapping[str, float], air_density: float = RHO_SL
) -> RecommendedParameters:
    """The parameters ``quadlog tune`` recommends for the vehicle of ``log`` (the same fit,
    :func:`quadlog.identify.autopilot.tune`, on this log alone), as the replica ``name`` runs
    them. Raises the fit's error (a :class:`quadlog.errors.QuadlogError`) when the log does
    not allow one."""
    autopilot = "px4" if name == "px4_drag" else "ardupilot"
    res = tune([log], autopilot, current, air_density=air_density)
    out = dict(current)
    notes = []
    for r in res.rows:
        if r.action == "set" and r.recommended is not None:
            out[r.name] = r.recommended
        elif r.action == "disable (0)":
            out[r.name] = 0.0
            notes.append(f"{r.name}: disabled (0), as recommended: {r.reason}")
        elif r.current is not None:
            out[r.name] = r.current
            notes.append(f"{r.name}: kept at its current {r.current:g} ({r.reason})")
        else:
            dflt = {**DEFAULTS, **ECL_DEFAULTS} if res.fit.estimator == "ecl" else DEFAULTS
            out[r.name] = dflt.get(r.name, 0.0)
            notes.append(
                f"{r.name}: keep current, but the current value is unknown: the source's "
                f"default {out[r.name]:g} used ({r.reason})"
            )
    return RecommendedParameters(res.fit.estimator, out, res.rows, notes)


def drag_fusion_replays(
    log: FlightLog,
    name: str,
    current: Mapping[str, float],
    *,
    air_density: float = RHO_SL,
    recommended: bool = True,
    wso: NDArray[np.float64] | None = None,
    bias_state: bool = True,
) -> DragFusionRun:
    """The replica ``name`` with the vehicle's ``current`` parameters and, with
    ``recommended``, again with :func:`recommended_parameters` (columns
    ``v_w_hat_<name>_recommended_{x,y}``, ...): both in one run's columns, the second under the
    estimate's ``recommended`` (or the reason there is none under ``recommended_why``)."""
    run = drag_fusion_replay(
        log, name, current, air_density=air_density, wso=wso, bias_state=bias_state
    )
    if not recommended:
        return run
    try:
        rec = recommended_parameters(log, name, current, air_density)
    except QuadlogError as err:
        why = f"no recommended run: the fit refused this log: {err}"
        est = dataclasses.replace(run.estimate, recommended_why=why)
        return DragFusionRun(run.columns, est, [*run.warnings, f"{name}: {why}"])
    second = drag_fusion_replay(
        log,
        name,
        rec.parameters,
        air_density=air_density,
        label=f"{name}_recommended",
        wso=wso,
        bias_state=bias_state,
    )
    est = dataclasses.replace(
        run.estimate,
        recommended=RecommendedReplica(
            estimator=rec.estimator,
            parameters=rec.parameters,
            recommendation=[r.to_dict() for r in rec.rows],
            notes=rec.notes,
            estimate=second.estimate,
        ),
    )
    warnings = run.warnings + [w for w in second.warnings if "defaults used" not in w]
    return DragFusionRun({**run.columns, **second.columns}, est, warnings)
