"""Open-loop replay: a recorded flight through the paper's observers and controllers.

The laws and observers are those of :mod:`quadlog.core.laws` (``run_law_into``, the same
compiled code the simulator flies). Inputs are the logged states (position, velocity,
attitude), the setpoints, and the force the vehicle applied, ``-f b3``, from the most direct
measurement of the thrust the log holds: measured rotor speeds (``sum w^2`` scaled by the
hover balance of the accelerometer), else ``-acc_z`` where ``d3 = 0`` (then exactly ``f/m``),
else the commanded thrust (newtons with the mass, or ``thrust_normalized`` scaled by the
hover balance); the summary says which (``thrust_source``). The observers
only ever see what the vehicle did; the desired force of every method is what it *would*
have commanded at each recorded state.

The WSO and the adaptive law depend on the thrust only through ``f/m`` and on the drag only
through ``D``: without a mass they run with ``m = 1`` on the mass-normalised thrust, and their
outputs are exact. The DO's disturbance (N) and the desired forces need the mass.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from quadlog.conventions import MAX_DRAG_D, G
from quadlog.core.jit import frozen
from quadlog.core.laws import (
    METHODS,
    P_L_WSO,
    law_params,
    method_id,
    run_law_into,
    run_wso_model,
)
from quadlog.core.rotations import quat_to_rot
from quadlog.errors import InvalidValueError
from quadlog.identify.calibrate import rotor_sum
from quadlog.identify.models import (
    ROTOR_FORMS,
    DragModel,
    default_components,
    rotor_from_commands,
)
from quadlog.identify.plausible import Plausibility, wind_undetermined
from quadlog.model.flightlog import FlightLog, implausible
from quadlog.replay.dragfusion import DRAG_ESTIMATORS, drag_fusion_replays
from quadlog.replay.results import (
    AdaptiveEstimate,
    AutopilotWind,
    DisturbanceEstimate,
    Estimate,
    GainCondition,
    MethodForce,
    Observability,
    ReplayGainsInfo,
    ReplaySummary,
    WindEstimate,
)

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

__all__ = [
    "D_HAT_BOUND",
    "ESTIMATORS",
    "THRUST_SOURCES",
    "ReplayError",
    "ReplayGains",
    "ReplayResult",
    "d_hat_limits",
    "gains_from_spec",
    "gains_from_vehicle",
    "replay",
]

ESTIMATORS = ("adaptive", "do", "du_do", "wso")
D_HAT_BOUND = 5.0  # an adaptive d_hat beyond this many times the prior D has diverged


class ReplayError(InvalidValueError):
    """Bad input to replay: names the value or file and the reason."""


def d_hat_limits(prior: Sequence[float] | NDArray[np.float64], factor: float) -> list[float]:
    """Per-axis plausible maximum of an adaptive ``d_hat`` (1/s): ``factor`` times the prior D,
    the largest prior for an axis whose prior is 0."""
    d = np.asarray(prior, dtype=np.float64)
    top = float(np.max(d)) if d.size and np.max(d) > 0 else 0.0
    return [float(factor * (x if x > 0 else top)) for x in d]


@dataclasses.dataclass(frozen=True)
class ReplayGains:
    """Diagonals of the translational gains (paper Table I)."""

    kp: NDArray[np.float64]
    kd: NDArray[np.float64]
    gamma: NDArray[np.float64]
    l_do: NDArray[np.float64]
    l_wso: NDArray[np.float64]
    source: str = ""
    vehicle: str | None = None  # the bundled vehicle the gains belong to, if any


THRUST_SOURCES = ("auto", "rotor_speeds", "acc_z", "command")


def _thrust_per_mass(
    log: FlightLog, mass: float | None, d3: float, source: str = "auto"
) -> tuple[NDArray[np.float64], str, str]:
    """Collective thrust over mass (m/s^2), how it was obtained, and its source.

    With ``source="auto"`` the most direct measurement the log holds: measured rotor speeds
    (``sum w_i^2``, scaled to the thrust in newtons where the log has it with the mass, else
    by the hover balance), else, when ``d3 = 0``, the accelerometer
    itself (the body-z specific force is then exactly ``-f/m``), else the commanded thrust (a
    setpoint: newtons with the mass, or normalised and scaled by the hover balance). A
    command leads or lags what the rotors did, which biases the observers; the source is
    said in the summary. ``source`` forces one of ``rotor_speeds``, ``acc_z``, ``command``.
    """
    if source not in THRUST_SOURCES:
        raise ReplayError(
            "--thrust-source", f"must be one of {', '.join(THRUST_SOURCES)}, got {source!r}"
        )
    where = log.source or "log"
    has_acc = {"acc_x", "acc_y", "acc_z"} <= set(log.columns)
    rotors = [c for c in log.columns if c.startswith("rotor_speed_")]
    with_n = "thrust" in log and mass is not None
    if source in ("auto", "rotor_speeds") and rotors and (has_acc or with_n):
        raw = np.sum([log[c] ** 2 for c in rotors], axis=0)
        what = "measured rotor speeds (sum of squares)"
        if with_n:
            # the level of the thrust in newtons (a command: right on average, late or early
            # in a transient), the timing of the rotors; no accelerometer bias enters
            assert mass is not None
            cmd = log["thrust"] / mass
            good = raw > 0.2 * np.median(raw)
            scale = float(np.median(cmd[good] / raw[good]))
            if scale > 0:
                return (
                    raw * scale,
                    f"{what} x {scale:.6g}, the scale of the thrust column (N) / mass "
                    f"{mass:g} kg (median ratio)",
                    "rotor_speeds",
                )
        if has_acc:
            f, note = _hover_scaled(log, raw, what)
            return f, note, "rotor_speeds"
    if source == "rotor_speeds":
        why = "no rotor_speed_* columns" if not rotors else "no accelerometer for their scale"
        raise ReplayError(where, f"--thrust-source rotor_speeds: {why}")
    if source in ("auto", "acc_z") and has_acc and d3 == 0.0:
        return (
            -np.asarray(log["acc_z"], dtype=np.float64),
            "-acc_z: with d3 = 0 the body-z specific force is the thrust per mass",
            "acc_z",
        )
    if source == "acc_z":
        why = "no accelerometer" if not has_acc else f"d3 = {d3:g}, not 0"
        raise ReplayError(where, f"--thrust-source acc_z needs d3 = 0 and an accelerometer: {why}")
    if "thrust" in log and mass is not None:
        return (
            log["thrust"] / mass,
            f"commanded thrust: thrust column (N) / mass {mass:g} kg",
            "command",
        )
    raw = None
    what = ""
    if "thrust_normalized" in log:
        raw, what = log["thrust_normalized"], "commanded thrust: thrust_normalized"
    elif "thrust" in log:
        raw, what = log["thrust"], "commanded thrust: thrust column (no mass given)"
    if raw is None:
        raise ReplayError(
            where,
            "no thrust channel (thrust, thrust_normalized or "
            "rotor_speed_*): the WSO and the DOs cannot run; without it only the "
            "desired forces and the adaptive law can be replayed",
        )
    if not has_acc:
        raise ReplayError(
            where,
            f"{what} needs a scale and there is no accelerometer "
            "to take it from the hover balance; give --mass with thrust in newtons",
        )
    f, note = _hover_scaled(log, raw, what)
    return f, note, "command"


def _hover_scaled(
    log: FlightLog, raw: NDArray[np.float64], what: str
) -> tuple[NDArray[np.float64], str]:
    """``raw`` times the hover balance's scale (the median of ``-acc_z / raw``)."""
    good = raw > 0.2 * np.median(raw)
    scale = float(np.median(-log["acc_z"][good] / raw[good]))
    if not scale > 0:
        raise ReplayError(
            log.source or "log",
            f"{what}: the hover balance gives a non-positive "
            "scale (check the body frame of the accelerometer)",
        )
    return raw * scale, (
        f"{what} x {scale:.6g}, the scale from the hover balance (median of -acc_z / thrust)"
    )


def _calibrated_thrust(
    log: FlightLog, model: DragModel, thrust_input: str
) -> tuple[NDArray[np.float64], str]:
    """Thrust over mass through the model's calibrated thrust map."""
    assert model.thrust_scale is not None
    if thrust_input == "rotor_speeds":
        rotors = [c for c in log.columns if c.startswith("rotor_speed_")]
        if not rotors:
            raise ReplayError(log.source or "log", "the model's thrust map needs rotor speeds")
        raw = np.sum([log[c] ** 2 for c in rotors], axis=0)
    elif thrust_input in log:
        raw = log[thrust_input]
    else:
        raise ReplayError(
            log.source or "log", f"the model's thrust map is for {thrust_input}: not in the log"
        )
    return raw * model.thrust_scale, (
        f"{thrust_input} x {model.thrust_scale:.6g}, the calibrated thrust map"
    )


def sensor_offset(
    t: NDArray[np.float64],
    v: NDArray[np.float64],
    r: NDArray[np.float64],
    acc: NDArray[np.float64],
) -> NDArray[np.float64]:
    """The accelerometer's own constant offset on a flight (m/s^2, body): the time mean of
    ``acc - R^T (dv/dt - g e3)``. The specific force is ``R^T (dv/dt - g e3)`` whatever the
    forces are, so what the accelerometer reads beyond it is a sensor error, not a force;
    needs no force model (``dv/dt`` by central differences)."""
    vdot = np.gradient(v, t, axis=0)
    sf = np.einsum("nji,nj->ni", r, vdot - np.array([0.0, 0.0, G]))
    dt = np.gradient(t)
    out: NDArray[np.float64] = np.sum((acc - sf) * dt[:, None], axis=0) / float(np.sum(dt))
    return out


def _rotor_scale(log: FlightLog, model: DragModel) -> NDArray[np.float64]:
    """``sum(w) / rotor_ref`` for the rotor form, else ones; ``w`` from what the model was
    calibrated on: rotor speeds, or motor commands through
    :func:`quadlog.identify.models.rotor_from_commands`."""
    if model.form not in ROTOR_FORMS:
        return np.ones(len(log))
    if model.rotor_input == "thrust":  # omega ~ sqrt(T / T_hover), no rotor columns logged
        thr, _, _ = rotor_sum(log, rotor_input="thrust", thrust_column=model.rotor_thrust)
        if thr is None or model.rotor_ref is None:
            raise ReplayError(
                log.source or "log",
                f"the rotor model was calibrated on the thrust ({model.rotor_thrust}): not in "
                "the log",
            )
        return thr / model.rotor_ref
    if model.rotor_input == "motor_commands":
        cmds = [c for c in log.columns if c.startswith("motor_command_")]
        if not cmds or model.rotor_ref is None:
            raise ReplayError(
                log.source or "log", "the rotor model was calibrated on motor commands: none"
            )
        cmd: NDArray[np.float64] = rotor_from_commands(
            np.stack([log[c] for c in cmds]), model.command_factor
        )
        return cmd / model.rotor_ref
    rotors = [c for c in log.columns if c.startswith("rotor_speed_")]
    if not rotors or model.rotor_ref is None:
        raise ReplayError(log.source or "log", "the rotor model needs rotor speeds")
    out: NDArray[np.float64] = np.sum([log[c] for c in rotors], axis=0) / model.rotor_ref
    return out


def _convergence_time(
    t: NDArray[np.float64],
    est: NDArray[np.float64],
    tol_rel: float = 0.05,  # CONVERGENCE_TOL
    tol_abs: float = 0.05,
) -> float | None:
    """First time after which the estimate stays within tolerance of its final 5 s mean."""
    last = t >= t[-1] - 5.0
    final = est[last].mean()
    band = max(tol_rel * abs(final), tol_abs)
    outside = np.flatnonzero(np.abs(est - final) > band)
    if outside.size == 0:
        return float(t[0])
    k = int(outside[-1]) + 1
    return float(t[k]) if k < t.shape[0] and not last[k - 1] else None


@dataclasses.dataclass
class ReplayResult:
    """Per-step outputs (``columns``) and the typed summary (``summary``) of a replay."""

    t: NDArray[np.float64]
    columns: dict[str, NDArray[np.float64]]
    summary: ReplaySummary

    def __repr__(self) -> str:
        est = ", ".join(self.summary.estimators) or "none"
        span = f"{self.t[0]:.1f}-{self.t[-1]:.1f} s" if self.t.size else "empty"
        return (
            f"ReplayResult({self.t.size} samples, {span}; estimators: {est}; "
            f"{len(self.columns)} columns; .to_frame(), .plot())"
        )

    def to_dict(self) -> dict[str, Any]:
        return self.summary.to_dict()

    def to_frame(self) -> pd.DataFrame:
        import pandas as pd

        return pd.DataFrame({"t": self.t, **self.columns})

    def plot(self) -> Figure:
        """A matplotlib Figure of the estimates over time (see :mod:`quadlog.report.plots`)."""
        from quadlog.report.plots import plot_replay

        return plot_replay(self)

    def to_flightlog(self, log: FlightLog) -> FlightLog:
        """The log with the replay's columns; a column that is not finite throughout (a
        replica is NaN where it is not defined: on the ground, invalid velocity) is left out
        and named in ``meta.extra["replay_columns_left_out"]`` (FlightLog columns are finite)."""
        keep = {k: v for k, v in self.columns.items() if bool(np.all(np.isfinite(v)))}
        out = sorted(set(self.columns) - set(keep))
        cols = {**log.to_dict(), **keep}
        extra = {**log.meta.extra, "replay": self.to_dict()}
        if out:
            extra["replay_columns_left_out"] = out
        meta = dataclasses.replace(log.meta, extra=extra)
        return FlightLog(cols, meta, source=log.source)


def replay(
    log: FlightLog,
    d: Sequence[float] | NDArray[np.float64],
    gains: ReplayGains,
    *,
    mass: float | None = None,
    estimators: Sequence[str] = ESTIMATORS,
    methods: Sequence[str] = METHODS,
    model: DragModel | None = None,
    thrust_input: str | None = None,
    drag_params: Mapping[str, float] | None = None,
    thrust_source: str = "auto",
    air_density: float | None = None,
    drag_recommended: bool = True,
    d_hat_bound: float = D_HAT_BOUND,
) -> ReplayResult:
    """Replay ``log`` through the estimators and the desired force of every method.

    ``model``: a calibrated force model (``identify --known-wind``; ``thrust_input`` the column
    its thrust map is for). The WSO then runs on that model
    (:func:`quadlog.core.laws.run_wso_model`) with the thrust through the calibrated map;
    ``d`` stays the linear part the other laws use. ``px4_drag`` and ``ardupilot_drag`` in
    ``estimators`` run the autopilots' drag-fusion replicas (:mod:`quadlog.replay.dragfusion`)
    with the vehicle's ``drag_params`` at ``air_density`` (kg/m^3; None: the log's own) and, with
    ``drag_recommended``, again with the parameters ``quadlog tune`` recommends for this log
    (:func:`quadlog.replay.dragfusion.drag_fusion_replays`). ``thrust_source``: where the
    applied thrust comes from (see :func:`_thrust_per_mass`): ``auto`` (measured rotor
    speeds, else ``-acc_z`` when ``d3 = 0``, else the command), ``rotor_speeds``, ``acc_z``
    or ``command``; a calibrated model's thrust map takes precedence (``thrust_source`` =
    ``calibrated_map``).
    ``d_hat_bound``: an adaptive ``d_hat`` whose magnitude ever exceeds this many times the
    prior ``d`` (per axis; the largest prior where an axis's is 0) is marked diverged."""
    if not d_hat_bound > 1.0:
        raise ReplayError("--d-hat-bound", f"must be a factor above 1, got {d_hat_bound}")
    dd = np.asarray(d, dtype=np.float64).reshape(-1)
    if dd.shape != (3,) or not np.all(np.isfinite(dd)) or np.any(dd < 0) or np.any(dd > MAX_DRAG_D):
        raise ReplayError(
            "--d",
            f"D must be 3 numbers from 0 to {MAX_DRAG_D:g} 1/s, got {np.ravel(d).tolist()}",
        )
    known = (*ESTIMATORS, *DRAG_ESTIMATORS)
    bad = [e for e in estimators if e not in known]
    if bad:
        raise ReplayError("--estimators", f"unknown {', '.join(bad)}; known: {', '.join(known)}")
    drag_names = [e for e in estimators if e in DRAG_ESTIMATORS]
    estimators = [e for e in estimators if e not in DRAG_ESTIMATORS]
    bad = [m for m in methods if m not in METHODS]
    if bad:
        raise ReplayError("--methods", f"unknown {', '.join(bad)}; known: {', '.join(METHODS)}")
    mass = mass if mass is not None else log.meta.mass
    why = implausible(log, mass)
    if why is not None:
        raise ReplayError(log.source or "log", f"refused before the replay: {why}")
    has_sp = log.has("p_d") and log.has("v_d") and log.has("a_d")
    warnings: list[str] = []
    if not has_sp:
        dropped = [e for e in estimators if e == "adaptive"]
        if dropped or methods:
            warnings.append(
                "no setpoints (p_d, v_d, a_d): desired forces and the adaptive law "
                "cannot be replayed; the wind and disturbance observers can"
            )
        estimators = [e for e in estimators if e != "adaptive"]
        methods = []
    need_thrust = [e for e in estimators if e in ("do", "du_do", "wso")]
    thrust_note = None
    thrust_kind = None
    f_per_m = None
    if need_thrust:
        f_per_m, thrust_note, thrust_kind = _thrust_per_mass(log, mass, float(dd[2]), thrust_source)
        if model is not None and model.thrust_scale is not None and thrust_input is not None:
            f_per_m, thrust_note = _calibrated_thrust(log, model, thrust_input)
            thrust_kind = "calibrated_map"
    if mass is None and (methods or "do" in estimators or "du_do" in estimators):
        warnings.append(
            "no mass: desired forces and DO disturbances are per unit mass "
            "(m = 1 kg used); WSO and adaptive outputs do not depend on it"
        )
    m_eff = mass if mass is not None else 1.0
    prm = law_params(m_eff, gains.kp, gains.kd, dd, gains.gamma, gains.l_do, gains.l_wso)
    t = log.t
    n = t.shape[0]
    p = np.ascontiguousarray(log.p)
    v = np.ascontiguousarray(log.v)
    q = np.ascontiguousarray(log.q)
    zeros = np.zeros((n, 3))
    p_d = np.ascontiguousarray(log.vec("p_d")) if has_sp else zeros
    v_d = np.ascontiguousarray(log.vec("v_d")) if has_sp else zeros
    a_d = np.ascontiguousarray(log.vec("a_d")) if has_sp else zeros
    thrust = (f_per_m * m_eff) if f_per_m is not None else np.full(n, np.nan)
    r = quat_to_rot(q)
    b3 = r[:, :, 2]
    cols: dict[str, NDArray[np.float64]] = {}
    if f_per_m is not None:
        f_log = -(f_per_m * m_eff)[:, None] * b3
        for j, c in enumerate("xyz"):
            cols[f"f_applied_{c}"] = f_log[:, j]
    f_buf, e_buf, x_buf = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    # the kernel's inputs in one type (read-only C float64): a log from the cache (read-only
    # views) and a log just decoded (writable) run the same compiled kernel
    k_t, k_p, k_v, k_q = frozen(t), frozen(p), frozen(v), frozen(q)
    k_pd, k_vd, k_ad, k_thrust = frozen(p_d), frozen(v_d), frozen(a_d), frozen(thrust)
    estimates: dict[str, Estimate] = {}
    forces: dict[str, MethodForce] = {}
    x0 = np.zeros(3)
    for name in sorted(set(estimators) | set(methods), key=METHODS.index):
        mid = method_id(name)
        if name == log.meta.method and "obs_1" in log:
            # a quadlog simulation logs its observer's state: start exactly where it started
            x_init = np.array([log["obs_1"][0], log["obs_2"][0], log["obs_3"][0]])
        elif name in ("do", "du_do"):
            x_init = -m_eff * gains.l_do * v[0]  # zero disturbance estimate at the first sample
        elif name == "wso":
            x_init = -gains.l_wso * v[0]  # zero wind estimate at the first sample
        else:
            x_init = x0
        run_law_into(
            mid, prm, k_t, k_p, k_v, k_q, k_pd, k_vd, k_ad, k_thrust, x_init, f_buf, e_buf, x_buf
        )
        if name == "wso" and model is not None and name in estimators:
            prm_w = prm
            if default_components(model) == 2:
                # d3 about 0: the vertical wind does not change the modelled forces, yet it
                # enters |u| of the quadratic term; left free it drifts and drags x, y along
                prm_w = prm.copy()
                prm_w[P_L_WSO + 2] = 0.0  # the WSO gain on z
                x_init = x_init.copy()
                x_init[2] = 0.0
                warnings.append(
                    "wso (calibrated model): vertical wind held at 0 (its gain set to 0): "
                    "the model's d3 is not clearly above zero (2 sigma and a tenth of the "
                    "horizontal d)"
                )
            # the airspeed thrust map's k_u, where the thrust is the calibrated map's
            ku = 0.0
            if thrust_kind == "calibrated_map" and model.thrust_scale:
                ku = model.thrust_airspeed / model.thrust_scale
            # the model used whole: its specific-force offset, less the part that is the
            # accelerometer's own (a sensor error moves no air: the WSO sees forces through
            # the velocity), is a force the model holds (a thrust-map error, a thrust axis
            # off the body axis)
            offset = np.asarray(model.offset, dtype=np.float64)
            if log.has("acc"):
                own = sensor_offset(t, v, r, np.asarray(log.vec("acc"), dtype=np.float64))
                own = np.where([a in model.axes for a in range(3)], own, 0.0)
                warnings.append(
                    "wso (calibrated model): of the model's offset ["
                    + ", ".join(f"{x:.3f}" for x in offset)
                    + "] m/s^2 the accelerometer's own on this flight (the mean of acc - R^T "
                    "(dv/dt - g e3)), ["
                    + ", ".join(f"{x:.3f}" for x in own)
                    + "], is a sensor error; the rest is applied as a force"
                )
                offset = offset - own
            e_buf[:], _ = run_wso_model(
                prm_w,
                frozen(model.c),
                k_t,
                k_v,
                k_q,
                k_thrust,
                frozen(_rotor_scale(log, model)),
                x_init,
                ku,
                offset,
                model.lift,
            )
        if name in methods:
            for j, c in enumerate("xyz"):
                cols[f"f_des_{name}_{c}"] = f_buf[:, j].copy()
            forces[name] = MethodForce(
                None if f_per_m is None else float(np.mean(np.linalg.norm(f_buf - f_log, axis=1)))
            )
        if name not in estimators:
            continue
        est = e_buf.copy()
        last = t >= t[-1] - 5.0
        if name == "adaptive":
            for j in range(3):
                cols[f"d_hat_{j + 1}"] = est[:, j]
            final = est[-1].tolist()
            out_of_range = [j for j in range(3) if not 0.0 <= final[j] <= MAX_DRAG_D]
            # beyond d_hat_bound x the prior D the law has diverged, whatever it reached
            top = d_hat_limits(dd, d_hat_bound)
            peak = np.max(np.abs(est), axis=0)
            wild = [j for j in range(3) if not peak[j] <= top[j]]
            if wild:
                axes_ = ", ".join(
                    f"d{j + 1} reached {peak[j]:.3g} (bound {top[j]:.3g})" for j in wild
                )
                warnings.append(
                    f"adaptive: d_hat diverged: {axes_} 1/s, beyond {d_hat_bound:g}x the prior "
                    f"D {[round(float(x), 4) for x in dd]}"
                )
            if out_of_range:
                axes_ = ", ".join(f"d{j + 1} = {final[j]:.3g}" for j in out_of_range)
                warnings.append(
                    f"adaptive: d_hat left the range of rotor drag (0 .. {MAX_DRAG_D:g} 1/s): "
                    f"{axes_}; not reported. In a replay the adaptive law integrates the "
                    "tracking error the log's own controller left, so its d_hat is no estimate "
                    "of D here (quadlog identify is)"
                )
            estimates[name] = AdaptiveEstimate(
                [None if j in out_of_range else final[j] for j in range(3)],
                [
                    None if j in out_of_range else _convergence_time(t, est[:, j], tol_abs=0.01)
                    for j in range(3)
                ],
                d_hat_final_raw=final,
                diverged=bool(wild),
                diverged_axes=[f"d{j + 1}" for j in wild],
                plausible_max=top,
            )
        elif name in ("do", "du_do"):
            unit = "N" if mass is not None else "N per kg"
            for j, c in enumerate("xyz"):
                cols[f"dist_hat_{name}_{c}"] = est[:, j]
            estimates[name] = DisturbanceEstimate(
                est[last].mean(axis=0).tolist(),
                unit,
                [_convergence_time(t, est[:, j]) for j in range(3)],
            )
        else:  # wso
            fw2 = np.einsum("nij,j,nkj,nk->ni", r, dd, r, est) * m_eff
            for j, c in enumerate("xyz"):
                cols[f"v_w_hat_{c}"] = est[:, j]
                cols[f"f_w2_hat_{c}"] = fw2[:, j]
            mean = est[last].mean(axis=0)
            obs = _observability(dd, r)
            conv = [_convergence_time(t, est[:, j]) if obs.world[j] else None for j in range(3)]
            taus = _time_constants(gains.l_wso, dd)
            frac: float | None = None
            autopilot = None
            # the estimate starts at zero: the start-up error decays as exp(-t / tau), so the
            # last-5 s mean still misses this fraction of a constant wind
            slow = max((x for x in taus[:2] if x is not None), default=None)
            if slow is not None and any(obs.world[:2]):
                into = float(t[last][0] - t[0])
                frac = math.exp(-into / slow)
                # a settling time measured against a mean that is itself further off than the
                # settling band would be a number without meaning
                no_times = frac > CONVERGENCE_TOL
                if no_times:
                    conv = [None, None, conv[2]]
                if frac > UNSETTLED_WARN:
                    warnings.append(
                        f"WSO not settled: its slowest time constant is {slow:.1f} s "
                        f"(1 / (l_wso d)) and the last-5 s mean starts {into:.1f} s into the "
                        f"log, so it still misses up to {100 * frac:.0f} % of a constant wind "
                        f"(the estimate starts at zero); {5 * slow + 5:.0f} s of flight, or a "
                        "larger l_wso, would settle it"
                        + ("; no horizontal convergence time is given" if no_times else "")
                    )
            if "px4_wind_x" in log and "px4_wind_y" in log:
                autopilot = _compare_autopilot(t, est, log, obs)
                cols["px4_wind_x"] = log["px4_wind_x"]
                cols["px4_wind_y"] = log["px4_wind_y"]
            # the gates every wind passes (identify's): a wind no flying vehicle meets, an
            # observer that has not settled, an airspeed beyond the calibrated range: null,
            # the figure kept under v_w_hat_mean_last5s_raw, the reason said
            seen = [float(mean[j]) if obs.world[j] else None for j in range(3)]
            bounds = Plausibility()
            beyond = wind_undetermined(seen, [None] * 3, [None] * 3, bounds)
            tau_z = taus[2]
            unsettled = [
                frac,
                frac,
                None if tau_z is None else math.exp(-(t[last][0] - t[0]) / tau_z),
            ]
            for j in range(3):
                f_j = unsettled[j]
                if beyond[j] is None and f_j is not None and f_j > UNSETTLED_GATE:
                    beyond[j] = (
                        "the observer has not settled: its time constant is longer than the "
                        "flight before the last-5 s mean, which still misses up to "
                        f"{100 * f_j:.0f} % of a constant wind"
                    )
            if model is not None and any(x is not None for x in seen):
                speed = np.linalg.norm(v[last] - est[last], axis=1)
                p95 = float(np.percentile(speed, 95))
                hi = float(model.airspeed_range[1])
                if p95 > (1.0 + bounds.extrapolation) * hi:
                    for j in range(3):
                        if beyond[j] is None:
                            beyond[j] = (
                                f"airspeed {p95:.1f} m/s (95th percentile, with this wind) is "
                                f"beyond the calibrated range (up to {hi:.1f} m/s) by more "
                                f"than {100 * bounds.extrapolation:.0f} %: the {model.form} "
                                "model would be extrapolated"
                            )
            gated: dict[str, str] = {}
            for j in range(3):
                if seen[j] is not None and beyond[j] is not None:
                    warnings.append(
                        f"WSO wind {'xyz'[j]} not determined: {beyond[j]} "
                        f"(the observer's figure, {seen[j]:.1f} m/s, is under "
                        "v_w_hat_mean_last5s_raw)"
                    )
                    gated[f"wind_{'xyz'[j]}"] = str(beyond[j])
                    seen[j] = None
            estimates[name] = WindEstimate(
                v_w_hat_mean_last5s=seen,
                v_w_hat_mean_last5s_raw=mean.tolist(),
                observable=obs,
                convergence_time_s=conv,
                gain_condition=_gain_condition(gains.l_wso, dd),
                time_constant_s=taus,
                unsettled_fraction=frac,
                autopilot_wind=autopilot,
                not_determined=gated or None,
            )
    wso_xy = (
        np.stack([cols["v_w_hat_x"], cols["v_w_hat_y"]], axis=1) if "v_w_hat_x" in cols else None
    )
    for name in drag_names:
        run = drag_fusion_replays(
            log,
            name,
            drag_params or {},
            air_density=air_density,
            recommended=drag_recommended,
            wso=wso_xy,
        )
        cols.update(run.columns)
        if run.estimate.autopilot_wind is not None:
            cols["px4_wind_x"] = log["px4_wind_x"]
            cols["px4_wind_y"] = log["px4_wind_y"]
        estimates[name] = run.estimate
        warnings.extend(run.warnings)
    summ = ReplaySummary(
        estimators=estimates,
        methods=forces,
        n_samples=n,
        duration_s=log.duration,
        d=dd.tolist(),
        mass=mass,
        gains=ReplayGainsInfo(
            gains.kp.tolist(),
            gains.kd.tolist(),
            gains.gamma.tolist(),
            gains.l_do.tolist(),
            gains.l_wso.tolist(),
            gains.source,
        ),
        thrust=thrust_note,
        thrust_source=thrust_kind,
        setpoints=has_sp,
        warnings=warnings,
        integration="forward Euler at the log's sample times (as onboard)",
    )
    return ReplayResult(t, cols, summ)


def _observability(d: NDArray[np.float64], r: NDArray[np.float64]) -> Observability:
    """Body axes with ``d_i`` near 0 carry no wind information; in the world frame a direction
    is observable when the information matrix ``sum R D^2 R^T`` is not degenerate along it."""
    dmax = float(np.max(d)) if np.max(d) > 0 else 1.0
    body = [bool(x > 0.05 * dmax) for x in d]
    info = np.einsum("nij,j,nkj->ik", r, d * d, r) / r.shape[0]
    world = [bool(info[j, j] > 0.05 * dmax * dmax) for j in range(3)]
    notes = [
        f"body {'xyz'[i]}: d{i + 1} = {d[i]:.3g} 1/s, wind along it is unobservable"
        for i in range(3)
        if not body[i]
    ]
    notes += [
        f"world {'xyz'[j]}: not observable on this flight (attitude never turned a drag "
        "axis towards it); its estimate is not reported"
        for j in range(3)
        if not world[j]
    ]
    return Observability(body, world, notes)


def _gain_condition(l_wso: NDArray[np.float64], d: NDArray[np.float64]) -> GainCondition:
    """Theorem 1: ``min(L) > (max(D)/min(D))^2 / 4``; impossible when some ``d_i = 0``."""
    lmin = float(np.min(l_wso))
    if float(np.min(d)) <= 0:
        pos = d[d > 0]
        sub = None
        if pos.size:
            need = float((pos.max() / pos.min()) ** 2 / 4)
            sub = {
                "axes_with_drag": [f"d{i + 1}" for i in range(3) if d[i] > 0],
                "required_min_L": need,
                "holds": lmin > need,
            }
        return GainCondition(
            holds=False,
            min_L=lmin,
            reason="some d_i = 0: (max D / min D)^2 / 4 is infinite, the "
            "theorem's condition cannot hold",
            on_axes_with_drag=sub,
        )
    need = float((d.max() / d.min()) ** 2 / 4)
    return GainCondition(holds=lmin > need, min_L=lmin, required_min_L=need)


CONVERGENCE_TOL = 0.05  # the relative band of _convergence_time
UNSETTLED_WARN = 0.02  # warn when the WSO's start-up error left in the last-5 s mean exceeds this
UNSETTLED_GATE = math.exp(-1.0)
"""No last-5 s mean from an observer whose time constant exceeds the flight before that window
(the start-up error left in it is then above 1/e of the wind): not determined."""


def _time_constants(l_wso: NDArray[np.float64], d: NDArray[np.float64]) -> list[float | None]:
    """Body-axis time constants ``1 / (l_i d_i)`` of the WSO error (s)."""
    return [
        1.0 / (float(l_wso[i]) * float(d[i])) if d[i] > 0 and l_wso[i] > 0 else None
        for i in range(3)
    ]


def _compare_autopilot(
    t: NDArray[np.float64], est: NDArray[np.float64], log: FlightLog, obs: Observability
) -> AutopilotWind:
    ap = np.stack([log["px4_wind_x"], log["px4_wind_y"]], axis=1)
    diff = est[:, :2] - ap
    half = t >= t[0] + 0.5 * (t[-1] - t[0])
    return AutopilotWind(
        columns=["px4_wind_x", "px4_wind_y"],
        autopilot_mean=ap[half].mean(axis=0).tolist(),
        wso_mean=est[half, :2].mean(axis=0).tolist(),
        mean_difference=diff[half].mean(axis=0).tolist(),
        rms_difference=np.sqrt(np.mean(diff[half] ** 2, axis=0)).tolist(),
        window="second half of the flight (after the observers converge)",
        observable=obs.world[:2],
    )


def gains_from_vehicle(name: str) -> ReplayGains:
    """The gains of a bundled vehicle (``5inch``, ``6inch``) or a vehicle TOML file."""
    from quadlog.sim.scenario import load_vehicle

    v = load_vehicle(name)
    g = v.gains
    return ReplayGains(
        g.kp, g.kd, g.gamma, g.l_do, g.l_wso, source=f"vehicle {v.name} ({v.source})", vehicle=name
    )


def gains_from_spec(spec: str) -> ReplayGains:
    """A gains TOML file (``*.toml``), else a bundled vehicle's gains by name."""
    return gains_from_file(spec) if spec.endswith(".toml") else gains_from_vehicle(spec)


def gains_from_file(path: str) -> ReplayGains:
    """Gains from a TOML file with a ``[gains]`` table (kp, kd, gamma, l_do, l_wso: 3 each);
    a vehicle file (``datasets/vehicles/*.toml``) works as it is."""
    import tomllib
    from pathlib import Path

    p = Path(path)
    try:
        with p.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ReplayError(str(p), "gains file does not exist") from None
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ReplayError(str(p), f"cannot read gains file: {err}") from None
    g = data.get("gains")
    if not isinstance(g, dict):
        raise ReplayError(str(p), "no [gains] table")
    vals = {}
    for key in ("kp", "kd", "gamma", "l_do", "l_wso"):
        v = g.get(key)
        ok = (
            isinstance(v, list)
            and len(v) == 3
            and all(
                isinstance(x, int | float) and not isinstance(x, bool) and 0 <= x < math.inf
                for x in v
            )
        )
        if not ok:
            raise ReplayError(
                str(p), f"gains.{key} must be 3 finite non-negative numbers, got {v!r}"
            )
        vals[key] = np.asarray(v, dtype=np.float64)
    return ReplayGains(
        vals["kp"], vals["kd"], vals["gamma"], vals["l_do"], vals["l_wso"], source=str(p)
    )
