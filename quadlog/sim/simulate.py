"""Run scenarios: build the kernel's arrays from a :class:`Scenario`, fly, return FlightLogs."""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from quadlog._version import software_version
from quadlog.core.laws import ADAPTIVE, DO, DU_DO, METHODS, P_D, WSO, method_id
from quadlog.core.layout import entries, pack
from quadlog.core.random import rng_state
from quadlog.core.tracking import metric_window, tracking_rmse
from quadlog.errors import ScenarioError, UnknownMethodError
from quadlog.model.flightlog import FlightLog, LogMeta
from quadlog.sim.engine import (
    LOG_COLUMNS,
    SENS_LAYOUT,
    VEH_LAYOUT,
    VEH_ROTOR_AERO,
    run_closed_loop,
)
from quadlog.sim.scenario import Scenario, Vehicle, check_flight_size

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["SimRun", "rmse", "rotor_phases", "sensor_array", "simulate", "vehicle_array"]


_EST_NAMES: dict[int, tuple[str, str, str]] = {
    ADAPTIVE: ("d_hat_1", "d_hat_2", "d_hat_3"),
    DO: ("dist_hat_x", "dist_hat_y", "dist_hat_z"),
    DU_DO: ("dist_hat_x", "dist_hat_y", "dist_hat_z"),
    WSO: ("v_w_hat_x", "v_w_hat_y", "v_w_hat_z"),
}


@dataclasses.dataclass(frozen=True)
class SimRun:
    """One closed-loop flight: the log plus the figures a summary needs."""

    scenario: str
    method: str
    seed: int
    log: FlightLog
    rmse: float  # m, 3-D position error of the true position over the metric window
    metric_start: float
    diverged: bool
    diverged_at: float | None = None  # s, when the run left a bound (None: it did not)
    divergence_cause: str | None = None  # which bound, in words

    def _mean_last5s(self, prefix: str) -> list[float] | None:
        """``prefix_x, _y, _z`` averaged over the last 5 s, when the WSO flew (else None)."""
        lg = self.log
        if "v_w_hat_x" not in lg:
            return None
        last = lg.t >= lg.t[-1] - 5.0
        return [float(np.mean(lg[f"{prefix}_{a}"][last])) for a in "xyz"]

    @property
    def wind_estimate_last5s(self) -> list[float] | None:
        """The WSO's wind (NED, m/s) averaged over the last 5 s; None when it did not fly."""
        return self._mean_last5s("v_w_hat")

    @property
    def wind_true_last5s(self) -> list[float] | None:
        """The true wind (NED, m/s) over the same window, beside the WSO's."""
        return self._mean_last5s("wind")

    @property
    def d_hat_final(self) -> list[float] | None:
        """The adaptive law's final ``d_hat`` (1/s); None when it did not fly."""
        if "d_hat_1" not in self.log:
            return None
        return [float(self.log[f"d_hat_{i}"][-1]) for i in (1, 2, 3)]

    @property
    def max_position_error_m(self) -> float | None:
        win = metric_window(self.log.t, self.metric_start)
        return float(np.max(_err_norm(self.log)[win])) if win.any() else None

    def summary(self) -> dict[str, Any]:
        """The run as plain JSON types (the ``--json`` contract of ``quadlog sim``)."""
        out: dict[str, Any] = {
            "scenario": self.scenario,
            "method": self.method,
            "seed": self.seed,
            "duration_s": self.log.duration,
            "n_samples": len(self.log),
            "rmse_m": None if self.diverged else self.rmse,
            "metric_window_s": [self.metric_start, self.log.duration],
            "diverged": self.diverged,
            "diverged_at_s": self.diverged_at,
            "divergence_cause": self.divergence_cause,
        }
        if self.diverged:
            out["rmse_reason"] = (
                f"diverged at t = {self.diverged_at:.2f} s ({self.divergence_cause}): "
                "no tracking RMSE"
            )
        if self.wind_estimate_last5s is not None:
            out["v_w_hat_mean_last5s"] = self.wind_estimate_last5s
            out["wind_true_mean_last5s"] = self.wind_true_last5s
        if self.d_hat_final is not None:
            out["d_hat_final"] = self.d_hat_final
        out["max_position_error_m"] = self.max_position_error_m
        return out

    def to_dict(self) -> dict[str, object]:
        return self.summary()

    def to_frame(self) -> pd.DataFrame:
        """The flight's log as a pandas DataFrame."""
        return self.log.to_frame()


def _err_norm(lg: FlightLog) -> NDArray[np.float64]:
    e = lg.vec("p_true") - lg.vec("p_d")
    out: NDArray[np.float64] = np.sqrt(np.sum(e * e, axis=1))
    return out


def rmse(log: FlightLog, start: float = 0.0, *, truth: bool = True) -> float:
    """The paper's eq. (28) (:func:`quadlog.core.tracking.tracking_rmse`): RMS of the 3-D
    position error norm over the metric window, ``start`` seconds from the first sample.

    Uses the true position when the log has it (``truth=True``), else the logged position.
    """
    p = log.vec("p_true") if truth and "p_true_x" in log else log.p
    mu = tracking_rmse(log.t, p, log.vec("p_d"), start)
    if mu is None:
        msg = f"no samples at or after t = {start} s (log ends at {log.t[-1]:.3f} s)"
        raise ScenarioError("metric window", msg)
    return mu


def vehicle_array(v: Vehicle) -> NDArray[np.float64]:
    """The kernel's ``veh`` array (:data:`quadlog.sim.engine.VEH_LAYOUT`) for a vehicle."""
    pl = v.plant
    rd = pl.rotor_drag
    if pl.rotor_drag_from_d:  # the H-force equal to D in hover: 4 k w_hover = m d
        rd = v.mass * v.drag_d / (4.0 * v.hover_speed)
    # the per-rotor H-force is the plant's rotor drag: no centre-of-mass linear drag beside it
    d_plant = np.zeros(3) if pl.rotor_aero and np.any(rd > 0) else v.drag_d
    return pack(
        VEH_LAYOUT,
        {
            "mass": v.mass,
            **entries(("jx", "jy", "jz"), v.inertia),
            "k_f": v.k_f,
            "torque_coefficient": v.torque_coefficient,
            "motor_tau": v.motor_time_constant,
            "w_min": v.min_rotor_speed,
            "w_max": v.rotor_max_speed,
            "rotor_dependent": 1.0 if v.drag_rotor_speed_dependent else 0.0,
            **entries(("d1", "d2", "d3"), d_plant),
            **entries(("c1", "c2", "c3"), v.drag_quadratic),
            "w_hover": v.hover_speed,
            "quadratic_on_norm": 1.0 if v.drag_quadratic_form == "norm" else 0.0,
            "rotor_aero": 1.0 if pl.rotor_aero else 0.0,
            **entries(("rotor_drag_x", "rotor_drag_y", "rotor_drag_z"), rd),
            "flapping": pl.flapping,
            "translational_lift": pl.translational_lift,
            "thrust_gain": 1.0 + pl.thrust_map_error,
            "battery_sag": pl.battery_sag / 60.0,
        },
    )


def rotor_phases(seed: int) -> NDArray[np.float64]:
    """The rotors' angles (rad) at t = 0 for the accelerometer's vibration: drawn from their
    own generator, so that the noise draws of a flight with vibration are those of the same
    flight without it."""
    out: NDArray[np.float64] = np.random.default_rng([int(seed), 0x766962]).uniform(
        0.0, 2.0 * math.pi, 4
    )
    return out


def sensor_array(sc: Scenario, seed: int = 0) -> NDArray[np.float64]:
    """The kernel's ``sens`` array (:data:`quadlog.sim.engine.SENS_LAYOUT`) for a scenario."""
    s = sc.sensors
    dt = 1.0 / sc.physics_rate
    mocap_div = round(sc.physics_rate / s.mocap_rate)
    lat = round(s.mocap_latency / dt)
    alpha = (
        1.0 - math.exp(-2.0 * math.pi * s.vel_filter_hz * mocap_div * dt)
        if s.vel_filter_hz > 0
        else 1.0
    )
    # complementary filter gains per mocap update: second order, damping 0.7, bandwidth w
    w = 2.0 * math.pi * s.estimator_bandwidth_hz
    md = mocap_div * dt
    gain_p = min(2.0 * 0.7 * w * md, 1.0)
    gain_v = w * w * md
    mode = 1.0 if s.estimator == "complementary" else 0.0
    return pack(
        SENS_LAYOUT,
        {
            "mocap_div": mocap_div,
            "latency_steps": lat,
            "pos_noise": s.pos_noise,
            "vel_alpha": alpha,
            "att_noise": s.att_noise,
            "gyro_noise": s.gyro_noise,
            "gyro_bias": s.gyro_bias,
            "acc_noise": s.acc_noise,
            "acc_bias": s.acc_bias,
            "estimator": mode,
            "gain_p": gain_p,
            "gain_v": gain_v,
            "acc_vibration": s.acc_vibration,
            **entries([f"vib_phase_{i}" for i in (1, 2, 3, 4)], rotor_phases(seed)),
            "attitude_estimator": 1.0 if s.attitude_estimator == "complementary" else 0.0,
            "attitude_gain": 2.0 * math.pi * s.attitude_bandwidth_hz,
            **entries(("acc_offset_x", "acc_offset_y", "acc_offset_z"), s.acc_offset),
        },
    )


def simulate(
    sc: Scenario,
    method: str,
    seed: int = 0,
    duration: float | None = None,
    controller_d: NDArray[np.float64] | None = None,
) -> SimRun:
    """Fly ``method`` through scenario ``sc`` with noise seed ``seed``.

    ``controller_d`` is the D the controllers and observers use (e.g. identified beforehand, as
    the paper did); by default the vehicle's true D. The physics always uses the true D.

    Raises :class:`UnknownMethodError` for a method id not in
    :data:`quadlog.core.laws.METHODS`.
    """
    if method not in METHODS:
        raise UnknownMethodError(method, METHODS)
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise ScenarioError("--duration", f"must be a positive number of seconds, got {duration}")
    if seed < 0:
        raise ScenarioError("--seed", f"must be >= 0, got {seed}")
    mid = method_id(method)
    dur = sc.duration if duration is None else float(duration)
    if duration is not None:
        check_flight_size("--duration", "flight time", dur, sc.physics_rate, sc.translation_rate)
    veh = sc.vehicle
    prm = sc.law_params(method)
    if controller_d is not None:
        cd = np.asarray(controller_d, dtype=np.float64)
        if cd.shape != (3,) or not np.all(np.isfinite(cd)) or np.any(cd < 0):
            raise ScenarioError("controller D", f"must be 3 finite numbers >= 0, got {cd.tolist()}")
        prm = prm.copy()
        prm[P_D : P_D + 3] = cd
    k_r, k_w = veh.gains.attitude_si(veh.inertia)
    alloc = veh.allocation()
    # the controller's thrust map: rotor thrusts from the wrench it wants (a map error is the
    # plant's: [plant] thrust_map_error scales its thrust coefficient)
    alloc_ctrl = np.asarray(np.linalg.inv(alloc), dtype=np.float64)
    dt = 1.0 / sc.physics_rate
    n_steps = round(dur * sc.physics_rate)
    att_div = round(sc.physics_rate / sc.attitude_rate)
    ctrl_div = round(sc.physics_rate / sc.translation_rate)
    est0 = np.zeros(3)
    status = np.array([np.nan, 0.0])
    veh_arr = vehicle_array(sc.vehicle)
    raw = run_closed_loop(
        mid,
        prm,
        veh_arr,
        alloc,
        alloc_ctrl,
        k_r,
        k_w,
        sensor_array(sc, seed),
        sc.traj_table,
        sc.ref_table,
        sc.wind_base,
        sc.wind_fans,
        sc.wind_gust_scale,
        dt,
        n_steps,
        att_div,
        ctrl_div,
        est0,
        rng_state(seed),
        sc.limits.as_array(),
        status,
        True if veh_arr[VEH_ROTOR_AERO] > 0.0 else None,  # the kernel's specialisation
    )
    cause = int(status[1])
    good = np.all(np.isfinite(raw), axis=1)
    if not good.all():  # the bound check runs on the state; a row can still hold a NaN
        raw = raw[: int(np.argmin(good))]
        if cause == 0:
            cause = 4
            status[0] = raw[-1, 0] if raw.shape[0] else 0.0
    diverged = cause > 0
    diverged_at = float(status[0]) if diverged else None
    why = sc.limits.describe(cause) if diverged else None
    if raw.shape[0] == 0:
        raise ScenarioError(sc.source, f"the run diverged at once ({why}): nothing to log")
    cols: dict[str, NDArray[np.float64]] = {}
    for i, name in enumerate(LOG_COLUMNS):
        if name.startswith("est_"):
            names = _EST_NAMES.get(mid)
            if names is not None:
                cols[names[int(name[-1]) - 1]] = raw[:, i]
            continue
        if name.startswith("obs_") and mid not in _EST_NAMES:
            continue
        cols[name] = raw[:, i]
    if veh.thrust_log == "normalized":
        # what an autopilot logs: thrust over its maximum, through a map off by the error
        f_max = 4.0 * veh.k_f * veh.rotor_max_speed**2
        cols["thrust_normalized"] = cols.pop("thrust") / f_max * (1.0 + veh.thrust_scale_error)
        if veh.thrust_airspeed_error != 0.0:
            air = np.linalg.norm(
                np.stack([cols[f"v_true_{a}"] - cols[f"wind_{a}"] for a in "xyz"], axis=1), axis=1
            )
            cols["thrust_normalized"] /= 1.0 + veh.thrust_airspeed_error * air
    if veh.motor_log != "speeds":
        for i in range(1, 5):
            w = cols[f"rotor_speed_{i}"]
            if veh.motor_log != "none":
                cols[f"motor_command_{i}"] = (w / veh.rotor_max_speed) ** 2
            if veh.motor_log in ("commands", "none"):
                del cols[f"rotor_speed_{i}"]
    meta = LogMeta(
        vehicle=veh.name,
        mass=veh.mass,
        method=method,
        scenario=sc.id,
        seed=int(seed),
        true_d=[float(x) for x in veh.drag_d],
        true_wind=sc.true_wind_summary(),
        start_time_ns=0,
        extra={
            "source": "quadlog-sim",
            "software": f"quadlog {software_version()}",
            "frames": "NED/FRD",
            "scenario_title": sc.title,
            "scenario_toml": sc.toml_text,
            "metric_start": sc.metric_start,
            "rates_hz": {
                "physics": sc.physics_rate,
                "attitude": sc.attitude_rate,
                "translation": sc.translation_rate,
                "log": sc.translation_rate,
                "mocap": sc.sensors.mocap_rate,
            },
            "sensors": dataclasses.asdict(sc.sensors),
            "drag_rotor_speed_dependent": veh.drag_rotor_speed_dependent,
            "drag_quadratic": [float(x) for x in veh.drag_quadratic],
            "drag_quadratic_form": veh.drag_quadratic_form,
            "thrust_log": veh.thrust_log,
            "thrust_scale_error": veh.thrust_scale_error,
            "thrust_airspeed_error": veh.thrust_airspeed_error,
            "motor_log": veh.motor_log,
            "variant": dict(sc.variant),
            "plant": veh.plant.to_dict(),
            "gains": {
                k: (v.tolist() if isinstance(v, np.ndarray) else v)
                for k, v in dataclasses.asdict(veh.gains).items()
            },
            "logged_state": "onboard estimate (mocap position, filtered velocity, noisy attitude); "
            "ground truth in p_true_*, v_true_*, q_true_*",
            "diverged": diverged,
            "diverged_at_s": diverged_at,
            "divergence_cause": why,
            "limits": dataclasses.asdict(sc.limits),
            "controller_d": None if controller_d is None else [float(x) for x in controller_d],
        },
    )
    log = FlightLog(cols, meta, source=f"sim:{sc.id}:{method}:{seed}")
    err = rmse(log, sc.metric_start) if metric_window(log.t, sc.metric_start).any() else math.inf
    if diverged:
        err = float("inf")
    return SimRun(sc.id, method, int(seed), log, err, sc.metric_start, diverged, diverged_at, why)
