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

Both start at zero wind with variance 1 (m/s)^2 and gate innovations at 5 sigma. What the
replica leaves out: the estimator's other states (velocity, attitude and accelerometer-bias
uncertainty enter its innovation variance; its bias estimate corrects the measurement), its
fusion rate (the log's accelerometer rate here) and its in-air switch (the replica runs over
the whole log).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from quadlog.core.laws import DRAG_EKF2, DRAG_PER_AXIS, run_drag_fusion
from quadlog.errors import InvalidValueError
from quadlog.model.flightlog import FlightLog
from quadlog.replay.results import DragFusionEstimate, ReplicaComparison

__all__ = ["DRAG_ESTIMATORS", "DragFusionRun", "drag_fusion_replay"]

DRAG_ESTIMATORS = ("px4_drag", "ardupilot_drag")
EKF_DT = {"ecl": 0.01, "ekf3": 0.012}  # s: the filter period the per-step noise assumes
DEFAULTS = {  # each parameter's default in the sources read, used when a log lacks it
    "EKF2_DRAG_NOISE": 2.5,
    "EKF2_BCOEF_X": 100.0,
    "EKF2_BCOEF_Y": 100.0,
    "EKF2_WIND_NSD": 0.05,
    "EKF2_WIND_NOISE": 0.1,
    "EK3_DRAG_M_NSE": 0.5,
    "EK3_DRAG_MCOEF": 0.0,
    "EK3_DRAG_BCOEF_X": 0.0,
    "EK3_DRAG_BCOEF_Y": 0.0,
    "EK3_WIND_P_NSE": 0.2,
}


@dataclasses.dataclass
class DragFusionRun:
    columns: dict[str, NDArray[np.float64]]
    estimate: DragFusionEstimate
    warnings: list[str]


def _get(params: Mapping[str, float], name: str, used: dict[str, float | None]) -> float:
    v = params.get(name)
    used[name] = None if v is None else float(v)
    return float(v) if v is not None else DEFAULTS[name]


def _settings(
    name: str, params: Mapping[str, float]
) -> tuple[NDArray[np.float64], NDArray[np.float64], str, dict[str, float | None], list[str]]:
    used: dict[str, float | None] = {}
    warnings: list[str] = []
    if name == "px4_drag":
        bx = _get(params, "EKF2_BCOEF_X", used)
        by = _get(params, "EKF2_BCOEF_Y", used)
        noise = _get(params, "EKF2_DRAG_NOISE", used)
        if "EKF2_MCOEF" in params:
            m = float(params["EKF2_MCOEF"])
            used["EKF2_MCOEF"] = m
            use = (m > 0.001, bx > 1.0, by > 1.0)
            kind, label = DRAG_EKF2, "PX4 EKF2 (momentum + elliptic-blend bluff body)"
            r_acc = max(noise, 0.5)
            q_rate = _get(params, "EKF2_WIND_NSD", used) ** 2
            dens = 1.225
        else:
            ok = bx >= 1.0 and by >= 1.0
            use = (False, ok, ok)
            kind, label = DRAG_PER_AXIS, "PX4 ECL EKF (no EKF2_MCOEF: per-axis bluff body only)"
            r_acc = noise
            q_rate = _get(params, "EKF2_WIND_NOISE", used) ** 2 * EKF_DT["ecl"]
            dens, m = 1.0, 0.0
    else:
        m = _get(params, "EK3_DRAG_MCOEF", used)
        bx = _get(params, "EK3_DRAG_BCOEF_X", used)
        by = _get(params, "EK3_DRAG_BCOEF_Y", used)
        use = (m > 0.001, bx > 1.0, by > 1.0)
        kind, label = DRAG_PER_AXIS, "ArduPilot EKF3 (per-axis momentum + bluff body)"
        r_acc = max(_get(params, "EK3_DRAG_M_NSE", used), 0.5) ** 2
        q_rate = _get(params, "EK3_WIND_P_NSE", used) ** 2 * EKF_DT["ekf3"]
        dens = 1.0
    missing = sorted(k for k, v in used.items() if v is None)
    if missing:
        warnings.append(
            f"{name}: the parameters do not give {', '.join(missing)}: the source's defaults used"
        )
    kx = 1.0 / bx if use[1] else 0.0
    ky = 1.0 / by if use[2] else 0.0
    model = np.array([kind, m, kx, ky, *(1.0 if on else 0.0 for on in use), dens])
    stop = 1.0 if name == "ardupilot_drag" else 0.0
    filt = np.array([r_acc, q_rate, 1.0, 5.0, stop])
    return model, filt, label, used, warnings


def drag_fusion_replay(log: FlightLog, name: str, params: Mapping[str, float]) -> DragFusionRun:
    """Run the replica ``name`` (``px4_drag`` or ``ardupilot_drag``) over ``log`` with the
    vehicle's ``params`` (autopilot names; missing ones take the source's defaults, and the
    result says which)."""
    if name not in DRAG_ESTIMATORS:
        msg = f"unknown {name!r}; known: {', '.join(DRAG_ESTIMATORS)}"
        raise InvalidValueError("--estimators", msg)
    if not log.has("acc"):
        raise InvalidValueError(
            log.source or "log", f"{name} needs the accelerometer (acc_x, acc_y, acc_z)"
        )
    model, filt, label, used, warnings = _settings(name, params)
    if not (model[4] > 0.5 or model[5] > 0.5 or model[6] > 0.5):
        warnings.append(f"{name}: with these parameters the estimator fuses no drag at all")
    n = len(log)
    w = np.empty((n, 2))
    var = np.empty((n, 2))
    innov = np.empty((n, 2))
    fused = np.empty((n, 2))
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
    )
    t = log.t
    last = t >= t[-1] - 5.0
    tried = np.isfinite(innov)
    frac = [
        float(fused[:, a].sum() / tried[:, a].sum()) if tried[:, a].any() else 0.0 for a in (0, 1)
    ]
    cols = {
        f"v_w_hat_{name}_x": w[:, 0],
        f"v_w_hat_{name}_y": w[:, 1],
        f"wind_var_{name}_x": var[:, 0],
        f"wind_var_{name}_y": var[:, 1],
        f"drag_innov_{name}_x": innov[:, 0],
        f"drag_innov_{name}_y": innov[:, 1],
    }
    comp = None
    if "px4_wind_x" in log and "px4_wind_y" in log:
        ap = np.stack([log["px4_wind_x"], log["px4_wind_y"]], axis=1)
        half = t >= t[0] + 0.5 * (t[-1] - t[0])
        diff = w[half] - ap[half]
        comp = ReplicaComparison(
            columns=["px4_wind_x", "px4_wind_y"],
            autopilot_mean=ap[half].mean(axis=0).tolist(),
            replica_mean=w[half].mean(axis=0).tolist(),
            mean_difference=diff.mean(axis=0).tolist(),
            rms_difference=np.sqrt(np.mean(diff**2, axis=0)).tolist(),
            window="second half of the flight",
        )
    est = DragFusionEstimate(
        model=label,
        parameters=used,
        settings={
            "r_acc_m2_s4": float(filt[0]),
            "wind_process_variance_per_s": float(filt[1]),
            "initial_wind_variance": float(filt[2]),
            "gate_sigma": float(filt[3]),
        },
        v_w_hat_mean_last5s=w[last].mean(axis=0).tolist(),
        fused_fraction=frac,
        autopilot_wind=comp,
    )
    if not math.isfinite(float(np.sum(w[-1]))):
        warnings.append(f"{name}: the replica diverged (non-finite wind)")
    return DragFusionRun(cols, est, warnings)
