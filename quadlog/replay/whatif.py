"""The closed-loop what-if, checked against the flight it starts from.

``quadlog replay LOG --closed-loop`` asks which method would have served this vehicle best. The
answer is a simulation, and a simulation is only as good as its plant. So before ranking, the
what-if re-flies the method the log was flown with (from the log's metadata; the baseline when
it is unknown, the nearest of the methods to an autopilot's position controller: PX4's
``PositionControl`` (PX4/PX4-Autopilot, src/modules/mc_pos_control/PositionControl/
PositionControl.cpp at 0e548f07) is a P position loop into a PID velocity loop with the
acceleration setpoint fed forward and no drag term; it has a velocity integral the baseline
lacks, and the check below is what says whether the stand-in is close enough) on the log's
own reference, with the vehicle model (the calibrated one, ``--drag vehicle.toml``, else the
identification's D), and compares the predicted RMSE with the logged one, and the two
tracking-error spectra band by band. Only when the re-flight's median RMSE is within
``tolerance`` (default 30 %) of the logged RMSE, and so is its RMS in every band that carries
at least ``BAND_SHARE`` (20 %) of the logged error's energy (:func:`judge_reflight`: a right
total from wrong parts is refused), are the methods ranked; otherwise the ranking is None and
the reason says by how much and where the prediction missed. The ranking carries, for each
method against the lowest median, the relative gap with a 95 % interval paired over the seeds
and says "not distinguishable" where that interval (below six seeds, the paired t-interval
too) covers zero, the rule of ``quadlog rmse`` (:mod:`quadlog.core.intervals`).

What reaches the simulator, and what does not:

* the wind: the WSO's last-5 s mean, a constant; a component the flight cannot tell
  (unobservable: ``d3 = 0`` for the vertical) or whose value is not determined (beyond
  identify's physical bounds) is set to zero, and the output lists each with its reason. The
  WSO absorbs every force its model lacks; feeding an unobservable drift as a physical wind
  once predicted 1.6-27 m RMSEs on a real log.
* the controller D of the re-flight: the one the log's controller used where its metadata says
  (a quadlog simulation records ``controller_d``; without it its controllers used the true D),
  else the model's D. The ranking flies every method with the model's D in the controllers and
  in the plant: the deployment being asked about.
* the sensors: those a quadlog log records (``sensors`` in its metadata: mocap rate, latency,
  noise, estimator), else the simulator's defaults (50 Hz mocap, 20 ms, complementary filter).

An adaptive run whose ``d_hat`` leaves ``d_hat_bound`` times the prior D (per axis; an axis whose
prior is 0 takes the largest prior) has diverged: its estimator, not its tracking, failed, and
the run is left out and counted like a run that left the simulator's bounds.

The RMSE on both sides (eq. (28), :func:`quadlog.core.tracking.tracking_rmse`) is taken on the
logged (onboard) position against the setpoint, over the metric window (``metric_start``
seconds from the log's first sample): the recorded flight has no other position, so the
prediction is scored the same way.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from quadlog.conventions import G
from quadlog.core.intervals import paired_gap
from quadlog.core.laws import METHODS
from quadlog.core.signal import band_rms, derive_velocity, interp_linear
from quadlog.core.tracking import metric_window, tracking_rmse
from quadlog.identify.models import DragModel
from quadlog.model.flightlog import FlightLog
from quadlog.replay.results import WindEstimate
from quadlog.replay.run import D_HAT_BOUND, ReplayError, d_hat_limits

if TYPE_CHECKING:
    from quadlog.sim.scenario import Scenario, Vehicle
    from quadlog.sim.simulate import SimRun

__all__ = [
    "BAND_SHARE",
    "ERROR_BANDS_HZ",
    "TOLERANCE",
    "flown_method",
    "judge_reflight",
    "reference_table_from_log",
    "what_if",
    "wind_for_simulator",
]

TOLERANCE = 0.30  # relative RMSE error of the re-flight within which the ranking is given
# tracking-error bands (Hz): the mean and slow drift, the lap frequencies of the paper's circles
# (0.35 Hz for Test #1), the position loop, the attitude loop and noise
ERROR_BANDS_HZ: tuple[tuple[float, float], ...] = (
    (0.0, 0.1),
    (0.1, 1.0),
    (1.0, 5.0),
    (5.0, 50.0),
)
SPECTRUM_RATE = 100.0  # Hz, the uniform grid both error series are resampled onto
BAND_SHARE = 0.20  # a band with this share of the logged error's energy must match too


def reference_table_from_log(log: FlightLog, rate: float = 100.0) -> NDArray[np.float64]:
    """The log's setpoints as a sampled reference for the simulator (uniform ``rate`` grid).

    Jerk and snap, which logs do not carry, are the gradients of the logged acceleration
    setpoint smoothed over 0.1 s (they only feed the attitude feed-forward).
    """
    if not (log.has("p_d") and log.has("v_d") and log.has("a_d")):
        raise ReplayError(
            log.source or "log", "closed-loop what-if needs the setpoints p_d, v_d, a_d"
        )
    t = np.arange(log.t[0], log.t[-1], 1.0 / rate)
    p = interp_linear(log.t, log.vec("p_d"), t)
    v = interp_linear(log.t, log.vec("v_d"), t)
    a = interp_linear(log.t, log.vec("a_d"), t)
    j = derive_velocity(t, a, 0.1)
    s = derive_velocity(t, j, 0.1)
    yaw = np.interp(t, log.t, np.unwrap(log["yaw_d"])) if "yaw_d" in log else np.zeros_like(t)
    yr = np.gradient(yaw, t)
    ya = np.gradient(yr, t)
    return np.column_stack([t - t[0], p, v, a, j, s, yaw, yr, ya])


def flown_method(log: FlightLog) -> tuple[str, str]:
    """The method the log was flown with and where that comes from."""
    m = log.meta.method
    if m in METHODS:
        return str(m), "the log's metadata"
    why = (
        "no method in the log's metadata"
        if not m
        else f"the log's method {m!r} is not one of quadlog's"
    )
    return "baseline", f"{why}: the baseline assumed (an autopilot's controller has no drag model)"


def wind_for_simulator(est: WindEstimate | None) -> tuple[list[float], list[dict[str, str]]]:
    """The constant wind (NED, m/s) the simulator gets from the WSO's estimate, and each
    component set to zero with the reason: unobservable on this flight, or not determined."""
    if est is None:
        return [0.0, 0.0, 0.0], [
            {"axis": a, "reason": "no WSO estimate (wso not replayed)"} for a in "xyz"
        ]
    used: list[float] = []
    zeroed: list[dict[str, str]] = []
    for j, a in enumerate("xyz"):
        x = est.v_w_hat_mean_last5s[j]
        if x is not None:
            used.append(float(x))
            continue
        used.append(0.0)
        if not est.observable.world[j]:
            reason = "unobservable on this flight (no drag axis turned towards it)"
            if est.observable.body[2] is False and j == 2:
                reason = "unobservable (d3 = 0: vertical wind exerts no modelled force)"
        else:
            raw = est.v_w_hat_mean_last5s_raw[j]
            reason = (
                f"not determined: the observer's {raw:.2f} m/s is beyond identify's physical bounds"
            )
        zeroed.append({"axis": a, "reason": reason})
    return used, zeroed


def _plant(
    veh: Vehicle, d: NDArray[np.float64], model: DragModel | None, mass: float | None
) -> tuple[Vehicle, str]:
    """The simulator's vehicle with the model's drag (linear D; a calibrated quadratic or
    rotor model carried over to the simulator's forms) and mass; and its description."""
    kw: dict[str, Any] = {"drag_d": np.asarray(d, dtype=np.float64).copy()}
    if mass is not None:
        kw["mass"] = float(mass)
    what = f"linear D = {[round(float(x), 4) for x in d]} 1/s"
    if model is not None and model.form in ("quadratic", "aero"):
        kw["drag_quadratic"] = np.clip(np.asarray(model.c, dtype=np.float64), 0.0, None)
        kw["drag_quadratic_form"] = "norm"
        what += f", quadratic c |u| u on the airspeed norm, c = {np.round(model.c, 4).tolist()} 1/m"
    veh2 = dataclasses.replace(veh, **kw)
    if model is not None and model.form in ("rotor", "aero") and model.rotor_ref is not None:
        # identify's rotor form: D s with s = sum(w) / rotor_ref; the simulator's: D sum(w) /
        # (4 w_hover). From the thrust s = sqrt(T) / rotor_ref (T in the column's unit) and
        # sum(w) / (4 w_hover) = sqrt(T / T_hover), so the factor is sqrt(T_hover) / rotor_ref
        if model.rotor_input == "thrust":
            t_hover = veh2.mass * G
            if model.rotor_thrust == "thrust_normalized":
                t_hover /= 4.0 * veh2.k_f * veh2.rotor_max_speed**2
            scale = math.sqrt(t_hover) / model.rotor_ref
            unit = f"sqrt(T) / {model.rotor_ref:.4g}"
        else:
            scale = 4.0 * veh2.hover_speed / model.rotor_ref
            unit = f"sum(w) / {model.rotor_ref:.1f} rad/s"
        veh2 = dataclasses.replace(
            veh2, drag_d=veh2.drag_d * scale, drag_rotor_speed_dependent=True
        )
        what += f", scaled by rotor speed ({unit})"
    if model is not None and model.form == "aero" and model.lift > 0:
        # the aero form's k_L (u_x^2 + u_y^2) on z is the plant's per-rotor translational lift
        # k_h (u_ix^2 + u_iy^2), k_L = 4 k_h / m
        plant = dataclasses.replace(veh2.plant, translational_lift=model.lift * veh2.mass / 4.0)
        veh2 = dataclasses.replace(veh2, plant=plant)
        what += f", translational lift k_L = {model.lift:.4g} 1/m"
    return veh2, what


def _error_bands(log: FlightLog, start: float) -> list[float | None]:
    sel = metric_window(log.t, start)
    return band_rms(log.t[sel], log.vec("p_d")[sel] - log.p[sel], ERROR_BANDS_HZ, SPECTRUM_RATE)


@dataclasses.dataclass(frozen=True)
class Divergence:
    """A run left out: the seed, when (None: judged at the end) and why."""

    seed: int
    at_s: float | None
    cause: str

    def text(self) -> str:
        at = "" if self.at_s is None else f" at t = {self.at_s:.2f} s"
        return f"seed {self.seed}{at}, {self.cause}"


@dataclasses.dataclass(frozen=True)
class BandError:
    """The tracking error's RMS in one frequency band, logged and re-flown."""

    band_hz: tuple[float, float]
    logged_rms_m: float | None
    predicted_rms_m: float | None

    @property
    def ratio(self) -> float | None:
        lo, pr = self.logged_rms_m, self.predicted_rms_m
        return None if lo is None or pr is None or lo == 0 else pr / lo


def judge_reflight(
    logged_rmse: float,
    predicted_rmse: float | None,
    spectrum: list[BandError],
    tolerance: float,
) -> tuple[bool, str | None, list[tuple[float, float]]]:
    """Whether a re-flight matches its log: its RMSE within ``tolerance`` of the logged one,
    and in every band that carries at least :data:`BAND_SHARE` of the logged error's energy
    (``rms_band^2 / sum of rms_band^2``) its band RMS too. Returns the verdict, the reason
    when it fails (None when it passes) and the bands that were judged."""
    if predicted_rmse is None:
        return False, None, []
    rel = (predicted_rmse - logged_rmse) / logged_rmse
    energy = [b.logged_rms_m**2 if b.logged_rms_m is not None else 0.0 for b in spectrum]
    total = sum(energy)
    judged = [
        b for b, e in zip(spectrum, energy, strict=True) if total > 0 and e >= BAND_SHARE * total
    ]
    off = [b for b in judged if b.ratio is None or abs(b.ratio - 1.0) > tolerance]
    if abs(rel) > tolerance:
        return (
            False,
            (
                f"the re-flight's RMSE is {predicted_rmse:.4f} m against the logged "
                f"{logged_rmse:.4f} m "
                f"({100 * rel:+.0f} %, tolerance {100 * tolerance:.0f} %): the prediction cannot "
                "be trusted"
            ),
            [b.band_hz for b in judged],
        )
    if off:
        parts = "; ".join(
            f"{b.band_hz[0]:g}-{b.band_hz[1]:g} Hz "
            + (
                "not predicted"
                if b.ratio is None
                else f"{b.ratio:.2f}x the logged {b.logged_rms_m:.4f} m"
            )
            for b in off
        )
        return (
            False,
            (
                f"the re-flight's RMSE {predicted_rmse:.4f} m is within {100 * tolerance:.0f} % "
                f"of the logged {logged_rmse:.4f} m ({100 * rel:+.0f} %), but not its error by "
                f"band ({parts}; each band with {100 * BAND_SHARE:.0f} % or more of the logged "
                "error's energy must be within the tolerance too): the prediction cannot be trusted"
            ),
            [b.band_hz for b in judged],
        )
    return True, None, [b.band_hz for b in judged]


@dataclasses.dataclass(frozen=True)
class ReflightCheck:
    """The log's own method re-flown with the model, against the log."""

    method: str
    method_from: str
    controller_d: list[float]
    controller_d_from: str
    logged_rmse_m: float
    predicted_rmse_m: float | None
    predicted_runs_m: list[float | None]
    predicted_range_m: tuple[float, float] | None
    relative_error: float | None
    tolerance: float
    within_tolerance: bool
    divergences: list[Divergence]
    error_spectrum: list[BandError]
    bands_judged_hz: list[tuple[float, float]] = dataclasses.field(default_factory=list)


@dataclasses.dataclass(frozen=True)
class PredictedRun:
    """One method of the ranking: its median predicted RMSE over the seeds that flew."""

    method: str
    rmse_m: float | None
    rmse_runs_m: list[float | None]
    divergences: list[Divergence]
    rmse_reason: str | None = None
    rmse_note: str | None = None
    # against the lowest median (None for that method itself, or where no interval exists)
    gap_to_lowest_percent: float | None = None
    gap_ci95_percent: list[float] | None = None
    paired_t_ci95_percent: list[float] | None = None
    distinguishable_from_lowest: bool | None = None

    @property
    def diverged(self) -> bool:
        return bool(self.divergences)


@dataclasses.dataclass(frozen=True)
class WhatIf:
    """The checked what-if (:func:`what_if`): the re-flight first, the ranking only when it is
    within tolerance (``table`` and ``best`` None otherwise, ``reason`` says why)."""

    check: ReflightCheck
    table: list[PredictedRun] | None
    best: str | None  # the lowest median; a winner only where ``not_distinguishable_from`` is empty
    reason: str | None
    wind_used_m_s: list[float]
    wind_zeroed: list[dict[str, str]]
    d_hat_factor: float
    d_hat_max_1_s: list[float]
    diverged_runs: int
    assumptions: list[str]
    not_distinguishable_from: list[str] = dataclasses.field(default_factory=list)
    claim: str | None = None

    @property
    def ranked(self) -> bool:
        return self.table is not None and self.best is not None

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON types (the ``closed_loop`` block of replay's JSON)."""

        def div(d: Divergence) -> dict[str, object]:
            return {"seed": d.seed, "at_s": d.at_s, "cause": d.cause}

        c = self.check
        check = {
            "method": c.method,
            "method_from": c.method_from,
            "controller_d": list(c.controller_d),
            "controller_d_from": c.controller_d_from,
            "logged_rmse_m": c.logged_rmse_m,
            "predicted_rmse_m": c.predicted_rmse_m,
            "predicted_runs_m": list(c.predicted_runs_m),
            "predicted_range_m": None if c.predicted_range_m is None else list(c.predicted_range_m),
            "relative_error": c.relative_error,
            "tolerance": c.tolerance,
            "within_tolerance": c.within_tolerance,
            "bands_judged_hz": [list(b) for b in c.bands_judged_hz],
            "divergences": [div(d) for d in c.divergences],
            "error_spectrum": [
                {
                    "band_hz": list(b.band_hz),
                    "logged_rms_m": b.logged_rms_m,
                    "predicted_rms_m": b.predicted_rms_m,
                    "ratio": b.ratio,
                }
                for b in c.error_spectrum
            ],
        }
        table = None
        if self.table is not None:
            table = []
            for r in self.table:
                row: dict[str, Any] = {
                    "method": r.method,
                    "rmse_m": r.rmse_m,
                    "rmse_runs_m": list(r.rmse_runs_m),
                    "diverged": r.diverged,
                    "diverged_runs": len(r.divergences),
                    "divergences": [div(d) for d in r.divergences],
                }
                if r.rmse_reason is not None:
                    row["rmse_reason"] = r.rmse_reason
                if r.rmse_note is not None:
                    row["rmse_note"] = r.rmse_note
                if r.gap_to_lowest_percent is not None:
                    row["gap_to_lowest_percent"] = r.gap_to_lowest_percent
                    row["gap_ci95_percent"] = r.gap_ci95_percent
                    row["paired_t_ci95_percent"] = r.paired_t_ci95_percent
                    row["distinguishable_from_lowest"] = r.distinguishable_from_lowest
                table.append(row)
        return {
            "check": check,
            "ranked": self.ranked,
            "table": table,
            "best": self.best,
            "not_distinguishable_from": list(self.not_distinguishable_from),
            "claim": self.claim,
            "reason": self.reason,
            "wind": {"used_m_s": list(self.wind_used_m_s), "zeroed": list(self.wind_zeroed)},
            "d_hat_bound": {"factor": self.d_hat_factor, "max_1_s": list(self.d_hat_max_1_s)},
            "diverged_runs": self.diverged_runs,
            "assumptions": list(self.assumptions),
        }


def _fly(
    sc: Scenario,
    name: str,
    seeds: Sequence[int],
    controller_d: NDArray[np.float64],
    d_hat_max: list[float],
) -> tuple[list[SimRun], list[float | None], list[Divergence]]:
    """Each seed's run, its RMSE on the onboard position (None: diverged) and the divergences
    (the simulator's bounds, or an adaptive d_hat beyond ``d_hat_max``)."""
    from quadlog.sim import simulate

    runs = [simulate(sc, name, seed=s, controller_d=controller_d) for s in seeds]
    rmses: list[float | None] = []
    div: list[Divergence] = []
    for r in runs:
        if r.diverged:
            div.append(Divergence(r.seed, r.diverged_at, str(r.divergence_cause)))
            rmses.append(None)
            continue
        dh = r.d_hat_final
        if dh is not None:
            off = [j for j in range(3) if not dh[j] <= d_hat_max[j]]
            if off:
                what = ", ".join(f"d{j + 1} = {dh[j]:.3g} > {d_hat_max[j]:.3g}" for j in off)
                div.append(Divergence(r.seed, None, f"adaptive d_hat diverged: {what} 1/s"))
                rmses.append(None)
                continue
        rmses.append(tracking_rmse(r.log.t, r.log.p, r.log.vec("p_d"), sc.metric_start))
    return runs, rmses, div


def _intervals(
    ranked: list[PredictedRun], seeds: Sequence[int]
) -> tuple[list[PredictedRun], list[str], str]:
    """Each method against the lowest median: its gap with the 95 % interval paired over the
    seeds (:func:`quadlog.core.intervals.paired_gap`), and the claim the intervals allow."""

    def by_seed(r: PredictedRun) -> dict[int, float]:
        return {s: float(x) for s, x in zip(seeds, r.rmse_runs_m, strict=True) if x is not None}

    low = ranked[0]
    out = [low]
    tied = []
    for r in ranked[1:]:
        g = paired_gap(by_seed(r), by_seed(low))
        out.append(
            dataclasses.replace(
                r,
                gap_to_lowest_percent=g.gap_percent,
                gap_ci95_percent=g.ci95_percent,
                paired_t_ci95_percent=g.paired_t_ci95_percent,
                distinguishable_from_lowest=g.distinguishable,
            )
        )
        if not g.distinguishable:
            tied.append(r.method)
    if len(ranked) < 2:
        claim = f"{low.method}: the only method ranked"
    elif tied:
        claim = (
            f"no winner: the lowest median RMSE ({low.method}, {low.rmse_m:.4f} m) is not "
            f"distinguishable from {', '.join(tied)} (95 % intervals paired over "
            f"{len(seeds)} seeds cover zero)"
        )
    else:
        claim = (
            f"{low.method} has the lowest median RMSE ({low.rmse_m:.4f} m), distinguishable "
            f"from every other method (95 % intervals paired over {len(seeds)} seeds)"
        )
    return out, tied, claim


def what_if(
    log: FlightLog,
    d: NDArray[np.float64],
    vehicle: str,
    *,
    mass: float | None,
    wind: Sequence[float | None] | WindEstimate | None,
    methods: Sequence[str],
    seeds: Sequence[int] = (0, 1, 2),
    model: DragModel | None = None,
    tolerance: float = TOLERANCE,
    d_hat_bound: float = D_HAT_BOUND,
    sensors_from_log: bool = True,
) -> WhatIf:
    """Re-fly the log's own method with this vehicle model, compare it with the log, and rank
    ``methods`` only when the re-flight's RMSE is within ``tolerance`` of the logged one.

    ``d``: the model's linear D (1/s); ``model``: a calibrated model (its quadratic or rotor
    form is carried into the plant); ``vehicle``: the simulator vehicle whose inertia, rotors,
    motor lag and gains are used; ``wind``: the WSO's estimate (or a constant, None
    components set to zero). Returns a :class:`WhatIf` (``to_dict()`` for JSON).
    """
    from quadlog.sim import load_scenario
    from quadlog.sim.scenario import Sensors, load_vehicle

    if not (0.0 < tolerance < 10.0):
        raise ReplayError(
            "--tolerance", f"must be a fraction above 0 (0.3 = 30 %), got {tolerance}"
        )
    if not d_hat_bound > 1.0:
        raise ReplayError("--d-hat-bound", f"must be a factor above 1, got {d_hat_bound}")
    dd = np.asarray(d, dtype=np.float64)
    base = load_scenario("hover")  # sensors, rates and defaults; trajectory and wind replaced
    m = mass if mass is not None else log.meta.mass
    veh, plant_text = _plant(load_vehicle(vehicle), dd, model, m)
    if isinstance(wind, WindEstimate) or wind is None:
        w_used, zeroed = wind_for_simulator(wind)
    else:
        w_used = [0.0 if x is None else float(x) for x in wind]
        zeroed = [
            {"axis": a, "reason": "not given (None): set to 0"}
            for a, x in zip("xyz", wind, strict=True)
            if x is None
        ]
    w = np.asarray(w_used)
    sensors = base.sensors
    sensors_text = "the simulator's defaults (50 Hz mocap with 20 ms latency, complementary filter)"
    logged_sensors = log.meta.extra.get("sensors")
    if sensors_from_log and isinstance(logged_sensors, dict):
        names = {f.name for f in dataclasses.fields(Sensors)}
        kw = {k: v for k, v in logged_sensors.items() if k in names}
        try:
            sensors = dataclasses.replace(sensors, **kw)
        except TypeError:
            pass
        else:
            sensors_text = (
                f"from the log's metadata: {sensors.mocap_rate:g} Hz mocap with "
                f"{1000 * sensors.mocap_latency:g} ms latency, {sensors.estimator} estimator"
            )
    tab = reference_table_from_log(log)
    dur = float(tab[-1, 0])
    sc = dataclasses.replace(
        base,
        id=f"what-if:{Path(log.source).name if log.source else 'log'}",
        vehicle=veh,
        methods=tuple(methods),
        duration=dur,
        metric_start=min(10.0, 0.3 * dur),
        wind={"kind": "constant", "velocity": w.tolist()},
        wind_base=np.array([w[0], w[1], w[2], 0.0, 0.0]),
        wind_fans=np.zeros((0, 10)),
        ref_table=tab,
        sensors=sensors,
        title="closed-loop what-if on a recorded reference",
    )
    flown, flown_from = flown_method(log)
    ctrl = log.meta.extra.get("controller_d")
    if isinstance(ctrl, list) and len(ctrl) == 3:
        flown_d = np.asarray(ctrl, dtype=np.float64)
        flown_d_text = "the controller D the log's metadata records"
    elif log.meta.extra.get("source") == "quadlog-sim" and log.meta.true_d is not None:
        flown_d = np.asarray(log.meta.true_d, dtype=np.float64)
        flown_d_text = "the log's true D (a quadlog simulation's controllers used it)"
    else:
        flown_d = dd
        flown_d_text = "the model's D (the log does not say what its controller used)"
    d_max = d_hat_limits(dd, d_hat_bound)
    logged = tracking_rmse(log.t, log.p, log.vec("p_d"), sc.metric_start)
    if logged is None or not logged > 0:
        raise ReplayError(
            log.source or "log", "closed-loop what-if: no tracking error to compare against"
        )
    runs, rmses, div = _fly(sc, flown, seeds, flown_d, d_hat_limits(flown_d, d_hat_bound))
    flew = [x for x in rmses if x is not None]
    predicted = float(np.median(flew)) if flew else None
    rel = None if predicted is None else (predicted - logged) / logged
    logged_bands = _error_bands(log, sc.metric_start)
    pred_bands: list[float | None] = [None] * len(ERROR_BANDS_HZ)
    flew_runs = [r for r, x in zip(runs, rmses, strict=True) if x is not None]
    if flew_runs:
        per = [_error_bands(r.log, sc.metric_start) for r in flew_runs]
        pred_bands = [
            None if any(p[k] is None for p in per) else float(np.median([p[k] for p in per]))
            for k in range(len(ERROR_BANDS_HZ))
        ]
    spectra = [
        BandError((float(b[0]), float(b[1])), lo, pr)
        for b, lo, pr in zip(ERROR_BANDS_HZ, logged_bands, pred_bands, strict=True)
    ]
    trusted, reason, judged = judge_reflight(logged, predicted, spectra, tolerance)
    check = ReflightCheck(
        method=flown,
        method_from=flown_from,
        controller_d=[float(x) for x in flown_d],
        controller_d_from=flown_d_text,
        logged_rmse_m=logged,
        predicted_rmse_m=predicted,
        predicted_runs_m=rmses,
        predicted_range_m=(min(flew), max(flew)) if flew else None,
        relative_error=rel,
        tolerance=tolerance,
        within_tolerance=trusted,
        divergences=div,
        error_spectrum=spectra,
        bands_judged_hz=judged,
    )
    if predicted is None:
        reason = (
            f"the re-flight of {flown} diverged on every seed (first: {div[0].text()}) "
            f"against a logged RMSE of {logged:.4f} m: the prediction cannot be trusted"
        )
    rows: list[PredictedRun] | None = None
    best = None
    tied: list[str] = []
    claim = None
    n_div = len(div)
    if trusted:
        rows = []
        for name in methods:
            _, rm, dv = _fly(sc, name, seeds, dd, d_max)
            n_div += len(dv)
            ok = [x for x in rm if x is not None]
            rows.append(
                PredictedRun(
                    method=name,
                    rmse_m=float(np.median(ok)) if ok else None,
                    rmse_runs_m=rm,
                    divergences=dv,
                    rmse_reason=None if ok else f"every run diverged (first: {dv[0].text()})",
                    rmse_note=f"median of the {len(ok)} of {len(rm)} runs that flew"
                    if ok and dv
                    else None,
                )
            )
        ranked = sorted(
            (r for r in rows if r.rmse_m is not None), key=lambda r: float(r.rmse_m or 0.0)
        )
        best = ranked[0].method if ranked else None
        if ranked:
            ranked, tied, claim = _intervals(ranked, seeds)
        rows = ranked + [r for r in rows if r.rmse_m is None]
        if not ranked:
            reason = "every method's every run diverged: no ranking"
    return WhatIf(
        check=check,
        table=rows,
        best=best,
        reason=reason,
        wind_used_m_s=[float(x) for x in w],
        wind_zeroed=zeroed,
        d_hat_factor=d_hat_bound,
        d_hat_max_1_s=d_max,
        diverged_runs=n_div,
        not_distinguishable_from=tied,
        claim=claim,
        assumptions=[
            f"vehicle model: {veh.name} ({veh.source}) with mass {veh.mass:g} kg and "
            f"{plant_text}; inertia, rotors, motor lag and thrust-to-weight of that vehicle "
            "file",
            f"constant wind {w.round(3).tolist()} m/s NED (the WSO's estimate"
            + (
                "; set to 0: " + "; ".join(f"{z['axis']} {z['reason']}" for z in zeroed)
                if zeroed
                else ""
            )
            + ")",
            "reference: the log's setpoints (jerk and snap from smoothed gradients)",
            f"sensors: {sensors_text}; 100 Hz / 1 kHz loops",
            f"check first: {flown} ({flown_from}) re-flown with {flown_d_text}; the ranking "
            f"only when its RMSE is within {100 * tolerance:.0f} % of the logged one; every "
            "method of the ranking flies with the model's D in its controllers",
            f"RMSE of the onboard position against the setpoint over t >= {sc.metric_start:g} s "
            f"of {dur:.1f} s, median of {len(seeds)} seeds (runs that diverged, or whose "
            f"adaptive d_hat left {d_hat_bound:g}x the prior D, are left out and counted; a "
            "method none of whose runs flew is not ranked)",
        ],
    )
