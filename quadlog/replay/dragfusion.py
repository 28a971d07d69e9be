"""Offline replicas of the autopilots' drag-fusion wind estimates (``px4_drag``,
``ardupilot_drag``): the two-state wind filter :func:`quadlog.core.laws.run_drag_fusion` with
the autopilot's measurement model, run with a vehicle's parameters and fed what the firmware
fuses, as far as the log holds it.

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
  ``(EK3_WIND_P_NSE dt (1 + EK3_WIND_PSCALE |hgtRate|))^2`` per 12 ms filter step (EKF3's
  target period; ``hgtRate`` the climb rate through EKF3's 10 s filter, ``CovariancePrediction``);
  the air density mapped as the log's firmware version maps it
  (:func:`quadlog.identify.autopilot.ekf3_density_form`); on an ArduPilot log the drag samples
  are EKF3's 0.2 s window means rebuilt from the IMU (``drag_acc_x/y``,
  :data:`quadlog.io.profiles.ardupilot.EKF3_DRAG_WINDOW_S`, from ``SampleDragData``), the bias
  ``XKF2.AX/AY`` (``acc_bias_x/y``), in air by the land detector's events (``landed``), and the
  start is the logged wind state (exactly 0 where the EKF did not estimate it) with EKF3's
  opening variance (:data:`EKF3_INITIAL_WIND_VARIANCE`).

What the replica is fed (``estimate.inputs`` records each choice):

- **Drag samples.** The firmware fuses means of at least 5 IMU samples (PX4-ECL
  ``EKF/estimator_interface.cpp`` ``setIMUData``, commit
  199634e6b66feb189754b7c113f0bc33a4bcc247; EKF2 ``setDragData``, PX4/PX4-Autopilot
  ``src/modules/ekf2/EKF/estimator_interface.cpp``, which also drops clipping samples;
  ArduPilot EKF3 ``SampleDragData``, 0.2 s means). In order of preference: ``drag_acc_x/y``
  (those means rebuilt from ``sensor_combined`` logged at rate, :mod:`quadlog.io.profiles.px4`)
  minus the EKF's logged bias; ``px4_drag_meas_x/y`` (the firmware's own, bias-corrected
  measurement rebuilt from its logged innovations and states, ``pred - innov``); else the log's
  accelerometer, which for a PX4 ULog that holds only single 4 ms integrals at log rate is not
  what the firmware fuses: the estimate is then marked ``trusted = False`` with the reason in
  one sentence (``untrusted_why``). Each time-base sample carries the mean of ``n`` firmware
  samples, fused with the variance ``R / n``.
- **Accelerometer bias**: the EKF's logged estimate (``acc_bias_x/y``, PX4's
  ``estimator_sensor_bias``), subtracted as the firmware subtracts its bias state; never
  estimated from drag: the onboard drag fusions put Kalman gain on the wind states only.
- **Air density**: ``air_density`` given, else the log's (``vehicle_air_data.rho``, median in
  air), else 1.225 kg/m^3.
- **In air**: fusion only on samples the log's land detector says are in air (``landed``
  0) and whose horizontal velocity is valid (``valid_v_xy``); there is no replica (NaN) on any
  other sample. It starts at the first such sample from the logged wind state (``px4_wind_*``
  with its variance) where the log has one, else from zero wind with variance 1.

What it leaves out: the estimator's other states (velocity and attitude uncertainty enter
the onboard innovation variance; EKF2 since 2024 also lets drag correct them), the exact
phase of the firmware's sample windows, and a wind reset at a second take-off.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from quadlog.core.laws import (
    DF_GATE,
    DF_Q_RATE,
    DF_R_ACC,
    DM_USE_BX,
    DM_USE_BY,
    DM_USE_M,
    DRAG_EKF2,
    DRAG_PER_AXIS,
    drag_filter,
    drag_model,
    run_drag_fusion,
)
from quadlog.errors import InvalidValueError, QuadlogError
from quadlog.identify.autopilot import (
    ESTIMATOR_LABELS,
    ParamRow,
    drag_input,
    ekf3_density_form,
    estimator_density,
    log_air_density,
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
    "EK3_WIND_PSCALE": 0.5,
}
ECL_DEFAULTS = {"EKF2_BCOEF_X": 25.0, "EKF2_BCOEF_Y": 25.0}  # ekf2_params.c (the ECL era)
INITIAL_WIND_VARIANCE = 1.0  # (m/s)^2: PX4's initial wind uncertainty (1 m/s)
EKF3_INITIAL_WIND_VARIANCE = 400.0
"""(m/s)^2: EKF3 opens its wind states without airspeed at ``sq(WIND_VEL_VARIANCE_MAX)``
(``setWindMagStateLearningMode``, ``libraries/AP_NavEKF3/AP_NavEKF3_Control.cpp``, commit
003a5c9c65d036ac54f93f1fbdf3ccab312a4707; ``WIND_VEL_VARIANCE_MAX = 400``,
``AP_NavEKF3_core.h``), "a typical max wind speed for small UAV operation"; the replica starts
at that limit, 400 (the EKF's variance constraint on the wind states, not read, would clamp the
square to it)."""


@dataclasses.dataclass
class DragFusionRun:
    columns: dict[str, NDArray[np.float64]]
    estimate: DragFusionEstimate
    warnings: list[str]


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
    name: str, params: Mapping[str, float], air_density: float, ekf3_form: str = "rho"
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
        _get(params, "EK3_WIND_PSCALE", used)  # the height-rate factor: see _ekf3_q_scale
        dens = estimator_density("ekf3", air_density, ekf3_form)
    missing = sorted(k for k, v in used.items() if v is None)
    if missing:
        warnings.append(
            f"{name}: the parameters do not give {', '.join(missing)}: the source's defaults used"
        )
    kx = 1.0 / bx if use[1] else 0.0
    ky = 1.0 / by if use[2] else 0.0
    model = drag_model(kind, m, kx, ky, use, dens)
    filt = drag_filter(r_acc, q_rate, 5.0, stop_on_reject=name == "ardupilot_drag")
    return model, filt, label, used, warnings


def _ekf3_q_scale(
    t: NDArray[np.float64], vz: NDArray[np.float64], pscale: float
) -> NDArray[np.float64]:
    """EKF3's factor on its wind process variance: ``(1 + PSCALE |hgtRate|)^2``, ``hgtRate`` the
    climb rate through a 10 s first-order filter (``hgtRate = hgtRate (1 - 0.1 dt) - v_d 0.1
    dt``), PSCALE clipped to 0..1 (``NavEKF3_core::CovariancePrediction``: ``windVelVar =
    sq(dt * WIND_P_NSE * (1 + WIND_PSCALE * fabs(hgtRate)))``)."""
    from scipy.signal import lfilter

    dt = float(np.median(np.diff(t))) if t.shape[0] > 1 else 0.0
    alpha = min(0.1 * dt, 1.0)
    rate = lfilter([alpha], [1.0, -(1.0 - alpha)], -np.nan_to_num(vz))
    out: NDArray[np.float64] = (1.0 + min(max(pscale, 0.0), 1.0) * np.abs(rate)) ** 2
    return out


def _second_half(t: NDArray[np.float64], ok: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """The second half of the span of the samples ``ok`` (the replica's in-air flight)."""
    if not ok.any():
        return ok
    t0, t1 = float(t[ok][0]), float(t[ok][-1])
    out: NDArray[np.bool_] = ok & (t >= t0 + 0.5 * (t1 - t0))
    return out


def _start_state(
    log: FlightLog, k0: int, name: str = "px4_drag"
) -> tuple[NDArray[np.float64], NDArray[np.float64], str]:
    if name == "ardupilot_drag" and "px4_wind_x" not in log:
        aw = (log.meta.extra.get("ardupilot") or {}).get("autopilot_wind") or {}
        logged = (
            "the logged wind, exactly 0 (not estimated by the autopilot)"
            if aw.get("status") == "not estimated by the autopilot"
            else "zero wind (no logged wind state)"
        )
        return (
            np.zeros(2),
            np.full(2, EKF3_INITIAL_WIND_VARIANCE),
            f"{logged}, variance {EKF3_INITIAL_WIND_VARIANCE:g} (m/s)^2 (EKF3 opening its "
            f"wind states), at t = {log.t[k0]:.2f} s, the first in-air sample",
        )
    if "px4_wind_x" in log and "px4_wind_y" in log:
        w0 = np.array([log["px4_wind_x"][k0], log["px4_wind_y"][k0]])
        if "px4_wind_var_x" in log and "px4_wind_var_y" in log:
            p0 = np.array([log["px4_wind_var_x"][k0], log["px4_wind_var_y"][k0]])
            p0 = np.where(np.isfinite(p0) & (p0 > 0), p0, INITIAL_WIND_VARIANCE)
        else:
            p0 = np.full(2, INITIAL_WIND_VARIANCE)
        return w0, p0, f"the logged wind state at t = {log.t[k0]:.2f} s (px4_wind_*)"
    return (
        np.zeros(2),
        np.full(2, INITIAL_WIND_VARIANCE),
        f"zero wind, variance 1 (m/s)^2, at t = {log.t[k0]:.2f} s (no logged wind state)",
    )


def drag_fusion_replay(
    log: FlightLog,
    name: str,
    params: Mapping[str, float],
    *,
    air_density: float | None = None,
    label: str | None = None,
    wso: NDArray[np.float64] | None = None,
) -> DragFusionRun:
    """Run the replica ``name`` (``px4_drag`` or ``ardupilot_drag``) over ``log`` with the
    vehicle's ``params`` (autopilot names; missing ones take the source's defaults, and the
    result says which), fed as the module docstring says, at ``air_density`` (kg/m^3; None: the
    log's). Columns are named after ``label`` (default ``name``): ``v_w_hat_<label>_{x,y}``,
    ``wind_var_...``, ``drag_innov_...`` (NaN where the replica is not defined: on the ground,
    invalid velocity). ``wso``: the WSO's horizontal wind (N, 2; NED) to compare with over the
    second half of the in-air samples."""
    if name not in DRAG_ESTIMATORS:
        msg = f"unknown {name!r}; known: {', '.join(DRAG_ESTIMATORS)}"
        raise InvalidValueError("--estimators", msg)
    col = label or name
    inp = drag_input(log, name)
    rho, rho_from = log_air_density(log, air_density)
    form = "rho"
    inputs = {**inp.facts, "air_density": f"{rho:.4g} kg/m^3, {rho_from}"}
    if name == "ardupilot_drag":
        fw = ((log.meta.extra.get("ardupilot") or {}).get("vehicle") or {}).get("firmware")
        form, why = ekf3_density_form(None if fw is None else str(fw))
        inputs["density_mapping"] = why
    model, filt, model_label, used, warnings = _settings(name, params, rho, form)
    if not (model[DM_USE_M] > 0.5 or model[DM_USE_BX] > 0.5 or model[DM_USE_BY] > 0.5):
        warnings.append(f"{col}: with these parameters the estimator fuses no drag at all")
    n = len(log)
    t = log.t
    w = np.full((n, 2), np.nan)
    var = np.full((n, 2), np.nan)
    innov = np.full((n, 2), np.nan)
    fused = np.zeros((n, 2))
    fed = inp.usable & (inp.count > 0)
    refused: str | None = None
    p_start = EKF3_INITIAL_WIND_VARIANCE if name == "ardupilot_drag" else INITIAL_WIND_VARIANCE
    if not fed.any():
        causes: list[str] = []
        if "valid_v_xy" in log and not np.any(log["valid_v_xy"] != 0):
            causes.append("the horizontal velocity is invalid on every sample")
        if "landed" in log and not np.any(log["landed"] == 0):
            causes.append("the land detector never says in air")
        refused = f"{col}: no replica: " + (
            "; ".join(causes) or "no drag sample on the in-air, valid-velocity samples"
        )
        warnings.append(refused)
    else:
        k0 = int(np.flatnonzero(fed)[0])
        w0, p0, start = _start_state(log, k0, name)
        inputs["start"] = start
        sl = slice(k0, None)
        q_scale = np.ones(n)
        if name == "ardupilot_drag":
            ps = used.get("EK3_WIND_PSCALE")
            q_scale = _ekf3_q_scale(
                t, log["v_z"], DEFAULTS["EK3_WIND_PSCALE"] if ps is None else ps
            )
            inputs["wind_process_noise"] = (
                "EK3_WIND_P_NSE per 12 ms step, times (1 + EK3_WIND_PSCALE |climb rate, 10 s "
                "filter|)^2 (EKF3 CovariancePrediction)"
            )
        run_drag_fusion(
            model,
            filt,
            np.ascontiguousarray(t[sl]),
            np.ascontiguousarray(log.v[sl]),
            np.ascontiguousarray(log.q[sl]),
            np.ascontiguousarray(inp.meas[sl]),
            np.ascontiguousarray(inp.count[sl]),
            w0,
            p0,
            w[sl],
            var[sl],
            innov[sl],
            fused[sl],
            np.ascontiguousarray(q_scale[sl]),
        )
        off = ~inp.usable
        w[off] = np.nan
        var[off] = np.nan
        innov[off] = np.nan
    defined = np.all(np.isfinite(w), axis=1)
    last = defined & (t >= t[defined][-1] - 5.0) if defined.any() else defined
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
    half = _second_half(t, defined)
    comp = None
    if "px4_wind_x" in log and "px4_wind_y" in log and half.any():
        ap = np.stack([log["px4_wind_x"], log["px4_wind_y"]], axis=1)
        diff = w[half] - ap[half]
        comp = ReplicaComparison(
            columns=["px4_wind_x", "px4_wind_y"],
            autopilot_mean=ap[half].mean(axis=0).tolist(),
            replica_mean=w[half].mean(axis=0).tolist(),
            mean_difference=diff.mean(axis=0).tolist(),
            rms_difference=np.sqrt(np.mean(diff**2, axis=0)).tolist(),
            window="second half of the in-air flight",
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
                window="second half of the in-air flight",
            )
    mean_last: list[float | None] = (
        [float(x) for x in w[last].mean(axis=0)] if last.any() else [None, None]
    )
    mean_raw = None
    if refused is None and not inp.trusted:
        # a replica that cannot be trusted gives no wind: its figure is kept as raw
        refused = f"{col}: refused: the replica cannot be trusted: {inp.untrusted_why}"
        mean_raw = [float(x) for x in mean_last if x is not None] or None
        mean_last = [None, None]
    est = DragFusionEstimate(
        model=model_label,
        parameters=used,
        settings={
            "r_acc_m2_s4": float(filt[DF_R_ACC]),
            "wind_process_variance_per_s": float(filt[DF_Q_RATE]),
            "initial_wind_variance": p_start,
            "gate_sigma": float(filt[DF_GATE]),
        },
        v_w_hat_mean_last5s=mean_last,
        fused_fraction=frac,
        autopilot_wind=comp,
        wso_wind=vs_wso,
        air_density_kg_m3=float(rho),
        inputs=inputs,
        trusted=inp.trusted,
        untrusted_why=inp.untrusted_why,
        refused=refused,
        v_w_hat_mean_last5s_raw=mean_raw,
        accel_bias_used_last5s=(
            inp.bias[last].mean(axis=0).tolist() if inp.bias is not None and last.any() else None
        ),
    )
    if refused is not None and refused not in warnings:
        warnings.append(refused)
    if defined.any() and not math.isfinite(float(np.sum(w[defined][-1]))):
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
    log: FlightLog, name: str, current: Mapping[str, float], air_density: float | None = None
) -> RecommendedParameters:
    """The parameters ``quadlog tune`` recommends for the vehicle of ``log`` (the same fit,
    :func:`quadlog.identify.autopilot.tune`, on this log alone, on the samples the replica
    fuses), as the replica ``name`` runs them. Raises the fit's error (a
    :class:`quadlog.errors.QuadlogError`) when the log does not allow one."""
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
    air_density: float | None = None,
    recommended: bool = True,
    wso: NDArray[np.float64] | None = None,
) -> DragFusionRun:
    """The replica ``name`` with the vehicle's ``current`` parameters and, with
    ``recommended``, again with :func:`recommended_parameters` (columns
    ``v_w_hat_<name>_recommended_{x,y}``, ...): both in one run's columns, the second under the
    estimate's ``recommended`` (or the reason there is none under ``recommended_why``)."""
    run = drag_fusion_replay(log, name, current, air_density=air_density, wso=wso)
    if not recommended:
        return run
    if run.estimate.refused is not None:
        why = "no recommended run: no replica on this log"
        est = dataclasses.replace(run.estimate, recommended_why=why)
        return DragFusionRun(run.columns, est, run.warnings)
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
    )
    est = dataclasses.replace(
        run.estimate,
        recommended=RecommendedReplica(
            estimator=rec.estimator,
            # the estimator's own parameters only (an ArduPilot log carries ~1300)
            parameters={
                k: v
                for k, v in rec.parameters.items()
                if k in second.estimate.parameters or k in {r.name for r in rec.rows}
            },
            recommendation=[r.to_dict() for r in rec.rows],
            notes=rec.notes,
            estimate=second.estimate,
        ),
    )
    warnings = run.warnings + [
        w for w in second.warnings if "defaults used" not in w and "cannot be trusted" not in w
    ]
    return DragFusionRun({**run.columns, **second.columns}, est, warnings)
