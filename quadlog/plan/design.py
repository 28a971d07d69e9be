"""The choice of legs by the expected Fisher information of the models identify and tune fit.

Numerics only. For each model the information of a stretch of flight is ``J'J / (s^2 k)``:

- ``J`` the Jacobian of the fitted model on the ideal states of the stretch
  (:func:`quadlog.plan.flight.ideal_states`): for ``identify`` the one :func:`fit_drag` uses
  (:func:`quadlog.identify.fit.drag_jacobian`: D per axis, a bias per axis, the thrust scale on
  z, the wind); for ``tune`` the autopilot's own drag-fusion model
  (:func:`quadlog.core.laws.drag_specific_force`, the kernel ``tune`` fits, differentiated by
  central differences in MCOEF, ``1/BCOEF_X``, ``1/BCOEF_Y`` and the wind, plus a bias per axis);
- ``s^2 k`` the residuals' long-run variance per planning step ``dt``: ``s`` their standard
  deviation (m/s^2) and ``k = 2 tau / dt`` with ``tau`` their correlation time (s; white noise
  logged at ``f`` Hz has ``tau = 1 / (2 f)``), so that the information per second of flight is
  ``J'J / (s^2 2 tau)`` whatever the log's rate: what the fits' HAC intervals measure on a
  flight whose regressors change slowly against the noise.

The predicted covariance is the inverse of the summed information (plus a vague prior on every
parameter, :data:`PRIOR_SD`, so that nothing is singular before the flight separates it), and a
95 % half-width is ``1.96 sqrt(var)``. ``identify`` on a single log fits the first ``1 -
holdout`` of it (it holds out the rest to validate): its half-widths are predicted on that
part; ``tune`` fits every sample.

Legs are chosen greedily (a sequential A-optimal design): each step adds the candidate that
lowers ``sum_q var_q / target_q^2`` over the requested quantities the most per second of flight
(its own time and the transit to it), until every requested half-width is at its target or the
time budget is spent.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from quadlog.conventions import G
from quadlog.core.knots import ACCEL_PEAK, sample_knots
from quadlog.core.laws import DRAG_EKF2, DRAG_PER_AXIS, drag_model, drag_specific_force
from quadlog.identify.fit import Z95, DragData, drag_jacobian
from quadlog.plan.flight import (
    CRUISE_MIN,
    Leg,
    Limits,
    PlanVehicle,
    Space,
    chord_needed,
    drag_accel,
    ideal_states,
    join_legs,
    knot,
    tilt_needed,
    transit,
)

__all__ = [
    "ACCEL_CAP",
    "HOLDOUT",
    "PLAN_RATE",
    "PURPOSES",
    "Model",
    "Plan",
    "PlanError",
    "Prediction",
    "candidates",
    "check_limits",
    "design",
    "evaluate",
    "models_for",
    "pass_leg",
    "predict",
]

PURPOSES = ("drag", "wind", "tune", "all")
PLAN_RATE = 10.0  # Hz: the planning grid of ideal states (regressors change over seconds)
HOLDOUT = 0.3  # identify holds out the last 30 % of a single log (IdentifyOptions.holdout)
# m/s^2: the passes' peak acceleration at most. Harder accelerations leave residuals the fits'
# models do not hold (a rotor's drag grows with its speed, which the thrust of an acceleration
# raises; the velocity estimate lags): on the simulated 5-inch in a (2, 1, 0) m/s wind the
# intervals identify and tune gave were 1.2-1.9 times the prediction at 5 m/s^2, 0.7-1.25 at 3
# and 0.87-1.22 at 2 (benchmarks/study_plan.py)
ACCEL_CAP = 2.0
RHO_SL = 1.225
PRIOR_SD = {"d": 10.0, "c": 1.0, "bias": 5.0, "thrust_scale": 10.0, "wind": 20.0, "k": 1.0}
SPEEDS = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 12.0, 15.0)
MAX_BUDGET = 300.0  # s: the longest flight planned without --duration
PASS_CRUISE = 3.0  # s at speed per pass at most (a longer chord is not used)


class PlanError(ValueError):
    """A plan that cannot be made: ``key`` names the limit or option, ``reason`` the number."""

    def __init__(self, key: str, reason: str) -> None:
        super().__init__(f"{key}: {reason}")
        self.key = key
        self.reason = reason


@dataclasses.dataclass(frozen=True)
class Model:
    """A fitted model's information source: ``kind`` ``identify`` or ``tune`` (``autopilot``
    px4 or ardupilot), the quantities asked for and their target half-widths."""

    kind: str
    wind: bool
    quantities: tuple[str, ...]
    targets: tuple[float, ...]
    autopilot: str = "px4"
    fraction: float = 1.0  # the part of the flight the fit uses (identify: 1 - HOLDOUT)


def _tune_expected(v: PlanVehicle) -> tuple[float, float, float]:
    """MCOEF (1/s) and ``k = 1/BCOEF`` (m^2/kg) per axis the vehicle's drag implies: the linear
    part is the momentum term, the quadratic ``c |u| u`` is ``0.5 k rho |u| u``."""
    m = 0.5 * (v.d[0] + v.d[1])
    return m, 2.0 * v.c[0] / RHO_SL, 2.0 * v.c[1] / RHO_SL


def models_for(purpose: str, v: PlanVehicle, autopilot: str, wind_expected: bool) -> list[Model]:
    """The fits a plan for ``purpose`` serves, with the requested quantities' targets: D to 1.5
    % (at least 0.003 1/s), the wind to 0.15 m/s, tune's MCOEF to 5 % and a bluff-body ``k``
    to 25 % (where the vehicle has one: with none it is switched off by tune, not targeted)."""
    axes = (0, 1, 2) if v.z_axis else (0, 1)
    out: list[Model] = []
    if purpose in ("drag", "wind", "all"):
        qs: list[str] = []
        tg: list[float] = []
        if purpose in ("drag", "all"):
            floor = (0.003, 0.003, 0.05 * max(v.d[0], v.d[1]))
            for a in axes:
                qs.append(f"d{a + 1}")
                tg.append(max(0.015 * v.d[a], floor[a]))
        with_wind = purpose in ("wind", "all") or wind_expected
        if purpose in ("wind", "all"):
            for c in "xyz"[: 3 if v.z_axis else 2]:
                qs.append(f"wind_{c}[0]")
                tg.append(0.15 if c != "z" else 0.3)
        out.append(Model("identify", with_wind, tuple(qs), tuple(tg), fraction=1.0 - HOLDOUT))
    if purpose in ("tune", "all"):
        m, kx, ky = _tune_expected(v)
        qs = ["mcoef"]
        tg = [max(0.05 * m, 0.005)]
        for name, k in (("k_x", kx), ("k_y", ky)):
            if k > 0:
                qs.append(name)
                tg.append(0.25 * k)
        out.append(Model("tune", True, tuple(qs), tuple(tg), autopilot))
    return out


def _ar_factor(v: PlanVehicle, dt: float) -> float:
    """``k``: the long-run variance of the residuals over ``dt`` in units of their variance."""
    return 2.0 * v.noise_time / dt


def _states(
    knots: NDArray[np.float64], v: PlanVehicle, wind: NDArray[np.float64]
) -> tuple[NDArray[np.float64], DragData]:
    tab = sample_knots(knots, PLAN_RATE)
    acc, vel, r, thrust = ideal_states(tab, v, wind)
    return tab, DragData(tab[:, 0], acc, vel, r, thrust, None, "plan")


def _many_states(
    knots: list[NDArray[np.float64]], v: PlanVehicle, wind: NDArray[np.float64]
) -> list[DragData]:
    """:func:`_states` of many legs in one pass (one fixed-point iteration for all samples)."""
    tabs = [sample_knots(k, PLAN_RATE) for k in knots]
    allt = np.concatenate(tabs)
    acc, vel, r, thrust = ideal_states(allt, v, wind)
    out = []
    i = 0
    for tab in tabs:
        j = i + tab.shape[0]
        out.append(DragData(tab[:, 0], acc[i:j], vel[i:j], r[i:j], thrust[i:j], None, "plan"))
        i = j
    return out


def _identify_jacobian(
    d: DragData, v: PlanVehicle, m: Model, wind: NDArray[np.float64]
) -> tuple[list[str], NDArray[np.float64]]:
    axes = (0, 1, 2) if v.z_axis else (0, 1)
    names, _, jac = drag_jacobian(
        [d],
        axes,
        wind[None, :],
        bias=True,
        wind=m.wind,
        quadratic=v.form == "quadratic",
        d=v.d,
        c=v.c,
    )
    return names, jac


def _tune_model(
    ap: str, p: NDArray[np.float64], use: tuple[bool, bool, bool] = (True, True, True)
) -> NDArray[np.float64]:
    kind = DRAG_EKF2 if ap == "px4" else DRAG_PER_AXIS
    dens = RHO_SL if ap == "px4" else 1.0
    return drag_model(kind, float(p[0]), float(p[1]), float(p[2]), use, dens)


TUNE_TERMS = ("mcoef", "k_x", "k_y")
TUNE_NAMES = ("mcoef", "k_x", "k_y", "bias_x[0]", "bias_y[0]", "wind_n[0]", "wind_e[0]")


def _tune_jacobian(
    d: DragData,
    ap: str,
    p0: NDArray[np.float64],
    wind: NDArray[np.float64],
    use: tuple[bool, bool, bool] = (True, True, True),
) -> tuple[list[str], NDArray[np.float64]]:
    """Central differences of the autopilot's predicted x, y specific force in its drag
    parameters (those ``use`` switches on, at ``p0`` = MCOEF, k_x, k_y) and the horizontal
    wind; a bias per axis (columns of ones)."""
    n = len(d)
    names = [t for t, on in zip(TUNE_TERMS, use, strict=True) if on] + list(TUNE_NAMES[3:])
    jac = np.zeros((2 * n, len(names)))

    def pred(p: NDArray[np.float64], w: NDArray[np.float64]) -> NDArray[np.float64]:
        u = np.einsum("nji,nj->ni", d.r, d.v - w)
        out: NDArray[np.float64] = drag_specific_force(
            _tune_model(ap, p, use), np.ascontiguousarray(u)
        )
        return out

    col = 0
    for j in range(3):
        if not use[j]:
            continue
        h = 1e-4 * max(abs(p0[j]), 1e-3)
        dp = np.zeros(3)
        dp[j] = h
        jac[:, col] = ((pred(p0 + dp, wind) - pred(p0 - dp, wind)) / (2 * h)).ravel()
        col += 1
    jac[0::2, col] = 1.0
    jac[1::2, col + 1] = 1.0
    for j in range(2):
        dw = np.zeros(3)
        dw[j] = 1e-4
        jac[:, col + 2 + j] = ((pred(p0, wind + dw) - pred(p0, wind - dw)) / 2e-4).ravel()
    return names, jac


def _simple_tune_point(v: PlanVehicle) -> NDArray[np.float64]:
    mc, kx, ky = _tune_expected(v)
    return np.array([mc, max(kx, 1e-3), max(ky, 1e-3)])  # the blend needs k > 0 to be smooth


def tune_pseudo_true(d: DragData, ap: str, wind: NDArray[np.float64]) -> tuple[float, float, float]:
    """MCOEF, k_x, k_y that tune's fit (:func:`quadlog.identify.autopilot.fit_autopilot_model`,
    all three terms, the wind and a bias fitted) gives on the noise-free samples ``d``: the
    autopilot model closest to the vehicle's drag on this flight (it cannot hold D exactly:
    one MCOEF serves both axes, and the bluff-body term is quadratic)."""
    from quadlog.identify.autopilot import fit_autopilot_model

    step = max(1, len(d) // 1500)  # the point, not its interval: a subsample is enough
    if step > 1:
        d = DragData(d.t[::step], d.acc[::step], d.v[::step], d.r[::step], None, None, d.name)
    fit = fit_autopilot_model([d], ap, wind=True, bias=True, select_terms=False)
    vals = [fit.value(t) if t in fit.names else 0.0 for t in TUNE_TERMS]
    return float(vals[0]), abs(float(vals[1])), abs(float(vals[2]))


def _information(
    d: DragData,
    v: PlanVehicle,
    m: Model,
    wind: NDArray[np.float64],
    upto: float | None = None,
    tune_at: tuple[NDArray[np.float64], tuple[bool, bool, bool]] | None = None,
) -> tuple[list[str], NDArray[np.float64]]:
    """The information matrix (named) of the samples of ``d`` before ``upto`` (s); tune's at
    ``tune_at`` (the point and the terms on; default the vehicle's simple expectation)."""
    if upto is not None:
        keep = d.t < upto
        d = DragData(
            d.t[keep],
            d.acc[keep],
            d.v[keep],
            d.r[keep],
            d.thrust[keep] if d.thrust is not None else None,
            None,
            d.name,
        )
    if m.kind == "identify":
        names, jac = _identify_jacobian(d, v, m, wind)
    else:
        p0 = _simple_tune_point(v) if tune_at is None else tune_at[0]
        use = (True, True, True) if tune_at is None else tune_at[1]
        names, jac = _tune_jacobian(d, m.autopilot, p0, wind, use)
    dt = float(np.median(np.diff(d.t))) if len(d) > 1 else 1.0 / PLAN_RATE
    scale = 1.0 / (v.noise**2 * _ar_factor(v, dt))
    return names, scale * (jac.T @ jac)


def _prior(names: Sequence[str]) -> NDArray[np.float64]:
    sd = []
    for n in names:
        key = (
            "d"
            if n[0] == "d" and n[1:].isdigit()
            else "c"
            if n[0] == "c" and n[1:].isdigit()
            else "bias"
            if n.startswith("bias")
            else "wind"
            if n.startswith("wind")
            else "k"
            if n.startswith("k_")
            else "thrust_scale"
            if n == "thrust_scale"
            else "d"
        )
        sd.append(PRIOR_SD[key])
    return np.diag(1.0 / np.asarray(sd) ** 2)


@dataclasses.dataclass(frozen=True)
class Prediction:
    """A quantity's expected value, predicted 95 % half-width and target (its model's units)."""

    model: str
    name: str
    value: float
    half_width: float
    target: float
    note: str = ""  # "switched off": tune is predicted to leave the term out (its interval
    # reaches zero); the half-width is then the full model's

    @property
    def met(self) -> bool:
        return self.half_width <= self.target


@dataclasses.dataclass
class Plan:
    """A planned flight: the knots, the legs flown (transits included) with their start times
    and reasons, the sampled reference (``table``), the predictions per model and the flight's
    figures."""

    vehicle: PlanVehicle
    space: Space
    limits: Limits
    purpose: str
    models: list[Model]
    knots: NDArray[np.float64]
    legs: list[tuple[Leg, float]]
    predictions: list[Prediction]
    heading_span: float  # deg
    airspeed: tuple[float, float]  # m/s, min and max at the expected wind
    ground_speed_max: float
    tilt_max: float  # deg, of the ideal flight
    outside: float  # m beyond the room (0: inside)
    notes: list[str]

    @property
    def duration(self) -> float:
        return float(self.knots[-1, 0] - self.knots[0, 0])

    def table(self, rate: float) -> NDArray[np.float64]:
        return sample_knots(self.knots, rate)


def check_limits(v: PlanVehicle, space: Space, lim: Limits, speed_given: bool) -> list[float]:
    """The pass speeds the limits allow (m/s, increasing). Raises :class:`PlanError` naming the
    limit and the number when the expected wind alone needs more tilt than allowed, when a
    given ``--max-speed`` needs more tilt or more room than there is, or when no pass fits."""
    w = lim.wind_speed
    hover = math.degrees(tilt_needed(v, w))
    if tilt_needed(v, w) > lim.max_tilt:
        raise PlanError(
            "--max-tilt",
            f"{math.degrees(lim.max_tilt):.1f} deg is below the {hover:.1f} deg that hovering "
            f"in the expected wind of {w:g} m/s needs",
        )
    if speed_given:
        need = tilt_needed(v, lim.max_speed + w, 0.5)
        if need > lim.max_tilt:
            raise PlanError(
                "--max-tilt",
                f"{math.degrees(lim.max_tilt):.1f} deg is below the {math.degrees(need):.1f} deg "
                f"a {lim.max_speed:g} m/s leg needs against drag at the expected wind "
                f"({w:g} m/s, airspeed {lim.max_speed + w:g} m/s)",
            )
        acc = pass_accel(v, lim, lim.max_speed)
        need_len = chord_needed(lim.max_speed, acc)
        if need_len > space.longest():
            raise PlanError(
                "--box" if space.radius is None else "--radius",
                f"{space.describe()} holds a straight line of {space.longest():.1f} m inside "
                f"its {space.margin:g} m margin; a {lim.max_speed:g} m/s leg needs "
                f"{need_len:.1f} m (accelerate at {acc:.1f} m/s^2, {CRUISE_MIN:g} s at speed, "
                "stop)",
            )
    speeds = [s for s in SPEEDS if s < lim.max_speed - 1e-9] + [lim.max_speed]
    ok = []
    for s in sorted(set(speeds)):
        if s > lim.max_speed + 1e-9 or tilt_needed(v, s + w, 0.5) > lim.max_tilt:
            continue
        if chord_needed(s, pass_accel(v, lim, s)) <= space.longest():
            ok.append(s)
    if not ok:
        smallest = SPEEDS[0]
        raise PlanError(
            "--box" if space.radius is None else "--radius",
            f"{space.describe()} holds a straight line of {space.longest():.1f} m inside its "
            f"{space.margin:g} m margin; even a {smallest:g} m/s leg needs "
            f"{chord_needed(smallest, pass_accel(v, lim, smallest)):.1f} m",
        )
    return ok


def pass_accel(v: PlanVehicle, lim: Limits, speed: float) -> float:
    """The peak acceleration (m/s^2) of a pass at ``speed``: what the tilt limit leaves over
    the drag at the worst airspeed, at most :data:`ACCEL_CAP` and ``lim.accel``."""
    spare = G * math.tan(lim.max_tilt) - drag_accel(v, speed + lim.wind_speed)
    return max(0.5, min(ACCEL_CAP, lim.accel, spare))


def pass_leg(
    space: Space,
    v: PlanVehicle,
    lim: Limits,
    course: float,
    speed: float,
    yaw_offset: float,
    spin: bool = False,
    centre: NDArray[np.float64] | None = None,
    height: float | None = None,
) -> Leg | None:
    """A shuttle along ``course`` through the centre at ``speed``: from rest at one end, to rest
    at the other, and back, yaw ``course + yaw_offset`` held (or, with ``spin``, turning one
    full turn over the shuttle). None where the chord is too short."""
    acc = pass_accel(v, lim, speed)
    half = space.half_chord(course)
    t_acc = ACCEL_PEAK * speed / acc
    s_acc = 0.5 * speed * t_acc
    cruise_len = min(2 * half - 2 * s_acc, speed * PASS_CRUISE)
    if cruise_len < speed * CRUISE_MIN - 1e-9:
        return None
    t_cr = cruise_len / speed
    e = np.array([math.cos(course), math.sin(course), 0.0])
    c = np.zeros(3) if centre is None else centre
    c = c.copy()
    c[2] = -(space.cruise if height is None else height)
    length = 2 * s_acc + cruise_len
    a_pt = c - 0.5 * length * e
    one = 2 * t_acc + t_cr
    total = 2 * one
    yaw0 = course + yaw_offset
    rate = 0.0
    if spin:
        rate = min(2 * math.pi / total, lim.yaw_rate)
    pts = [
        (0.0, a_pt, 0.0),
        (t_acc, a_pt + s_acc * e, speed),
        (t_acc + t_cr, a_pt + (s_acc + cruise_len) * e, speed),
        (one, a_pt + length * e, 0.0),
        (one + t_acc, a_pt + (length - s_acc) * e, -speed),
        (one + t_acc + t_cr, a_pt + s_acc * e, -speed),
        (total, a_pt, 0.0),
    ]
    rows = [knot(t, p, s * e, yaw0 + rate * t, rate) for t, p, s in pts]
    if spin:  # rest at both ends of the turn: the yaw rate starts and ends at zero
        rows[0][11] = 0.0
        rows[-1][11] = 0.0
    what = (
        "yaw turning one full turn"
        if spin
        else (
            "nose along the track"
            if abs(yaw_offset) < 1e-9
            else f"nose {math.degrees(yaw_offset):.0f} deg off the track"
        )
    )
    reason = (
        f"pass at {speed:g} m/s along {math.degrees(course) % 360:.0f} deg and back, {what}: "
        f"airspeed {_air_range(speed, course, lim.wind)} on body axes that differ by heading"
    )
    return Leg("pass", np.stack(rows), course, speed, yaw0, reason)


def _air_range(speed: float, course: float, wind: tuple[float, float, float]) -> str:
    e = np.array([math.cos(course), math.sin(course), 0.0])
    w = np.asarray(wind)
    a = float(np.linalg.norm(speed * e - w))
    b = float(np.linalg.norm(-speed * e - w))
    return f"{min(a, b):.1f}-{max(a, b):.1f} m/s"


def _climb_leg(space: Space, v: PlanVehicle, lim: Limits, speed: float, yaw: float) -> Leg | None:
    acc = min(lim.accel, ACCEL_CAP, 2.0)
    t_acc = ACCEL_PEAK * speed / acc
    s_acc = 0.5 * speed * t_acc
    band = space.high - space.low
    cruise_len = band - 2 * s_acc
    if cruise_len < speed * CRUISE_MIN:
        return None
    t_cr = cruise_len / speed
    one = 2 * t_acc + t_cr
    lo = np.array([0.0, 0.0, -space.low])
    up = np.array([0.0, 0.0, -1.0])
    pts = [
        (0.0, lo, 0.0),
        (t_acc, lo + s_acc * up, speed),
        (t_acc + t_cr, lo + (band - s_acc) * up, speed),
        (one, lo + band * up, 0.0),
        (one + t_acc, lo + (band - s_acc) * up, -speed),
        (one + t_acc + t_cr, lo + s_acc * up, -speed),
        (2 * one, lo, 0.0),
    ]
    rows = [knot(t, p, s * up, yaw) for t, p, s in pts]
    reason = (
        f"climb and descent at {speed:g} m/s (heading {math.degrees(yaw) % 360:.0f} deg): "
        "vertical airspeed for d3 and the vertical wind"
    )
    return Leg("climb", np.stack(rows), 0.0, speed, yaw, reason)


def _hover_leg(space: Space, yaw: float, seconds: float = 4.0) -> Leg:
    p = np.array([0.0, 0.0, -space.cruise])
    z = np.zeros(3)
    rows = np.stack([knot(0.0, p, z, yaw), knot(seconds, p, z, yaw)])
    reason = (
        f"hover {seconds:g} s at heading {math.degrees(yaw) % 360:.0f} deg: the airspeed is the "
        "wind itself, seen on body axes that turn with the heading (wind apart from the bias)"
    )
    return Leg("hover", rows, 0.0, 0.0, yaw, reason)


def candidates(
    v: PlanVehicle, space: Space, lim: Limits, speeds: Sequence[float], vertical: bool
) -> list[Leg]:
    """Every leg the design may choose from: passes at 8 courses, each speed, nose along or
    across the track (and turning, from 2 m/s), hovers at 4 headings, climbs where wanted."""
    out: list[Leg] = []
    for s in speeds:
        for i in range(8):
            course = i * math.pi / 4
            for off, spin in ((0.0, False), (math.pi / 2, False), (0.0, True)):
                if spin and s < 2.0:
                    continue
                leg = pass_leg(space, v, lim, course, s, off, spin)
                if leg is not None:
                    out.append(leg)
    for i in range(4):
        out.append(_hover_leg(space, i * math.pi / 2))
    if vertical:
        for s in (1.0, 2.0, 3.0):
            for i in range(4):
                leg = _climb_leg(space, v, lim, s, i * math.pi / 2)
                if leg is not None:
                    out.append(leg)
    return out


def _objective(
    infos: list[NDArray[np.float64]], idx: list[list[int]], targets: list[NDArray[np.float64]]
) -> float:
    total = 0.0
    for info, ii, tg in zip(infos, idx, targets, strict=True):
        cov = np.linalg.inv(info)
        var = np.diag(cov)[ii]
        total += float(np.sum(var / (tg / Z95) ** 2))
    return total


def design(
    v: PlanVehicle,
    space: Space,
    lim: Limits,
    purpose: str,
    autopilot: str = "px4",
    duration: float | None = None,
    speed_given: bool = False,
) -> Plan:
    """Plan a flight for ``purpose`` (:data:`PURPOSES`) in ``space`` within ``lim``: legs
    chosen greedily (module docstring) until every target is met or ``duration`` seconds (default
    at most :data:`MAX_BUDGET`) are planned. Raises :class:`PlanError` for limits that cannot
    hold a leg."""
    if purpose not in PURPOSES:
        raise PlanError("--for", f"must be one of {', '.join(PURPOSES)}, got {purpose!r}")
    speeds = check_limits(v, space, lim, speed_given)
    wind = np.asarray(lim.wind, dtype=np.float64)
    models = models_for(purpose, v, autopilot, lim.wind_speed > 0)
    vertical = v.z_axis and purpose in ("drag", "all")
    cands = candidates(v, space, lim, speeds, vertical)
    # the information of every candidate under every model (the fit fraction applied as a
    # weight: a leg is in the fitted part of identify's log with that probability)
    names: list[list[str]] = []
    cinfo: list[list[NDArray[np.float64]]] = []
    states = _many_states([leg.knots for leg in cands], v, wind)
    for m in models:
        per = []
        nm: list[str] = []
        for data in states:
            nm, info = _information(data, v, m, wind)
            per.append(m.fraction * info)
        names.append(nm)
        cinfo.append(per)
    idx = [[nm.index(q) for q in m.quantities] for nm, m in zip(names, models, strict=True)]
    targets = [np.asarray(m.targets) for m in models]
    infos = [_prior(nm) for nm in names]
    budget = MAX_BUDGET if duration is None else duration
    start = np.array([0.0, 0.0, -space.cruise])
    chosen: list[Leg] = []
    t_used = 0.0
    pos, yaw = start, 0.0
    transit_speed = min(lim.max_speed, 3.0)
    notes = [
        f"residual noise {v.noise:g} m/s^2 with a {v.noise_time:g} s correlation time "
        f"({v.noise_source})",
        f"identify holds out the last {100 * HOLDOUT:.0f} % of a single log: its half-widths "
        "are predicted on the first part",
    ]
    scale = 1.0
    result: Plan | None = None
    for _ in range(6):  # the greedy's information is approximate (identify's fit fraction as a
        # weight): where the exact prediction misses a target, go on with tighter ones
        goal = [tg * scale for tg in targets]
        while True:
            cur = _objective(infos, idx, goal)
            if duration is None and _all_met(infos, idx, goal):
                break
            best, best_gain, best_t = -1, 0.0, 0.0
            for j, leg in enumerate(cands):
                tr = 0.0
                turn = abs((leg.yaw - yaw + math.pi) % (2 * math.pi) - math.pi)
                if float(np.linalg.norm(leg.start - pos)) > 1e-6 or turn > 1e-6:  # as join_legs
                    tr = transit(pos, yaw, leg.start, leg.yaw, lim, transit_speed).duration
                cost = leg.duration + tr
                if t_used + cost > budget + 1e-9:
                    continue
                new = [inf + ci[j] for inf, ci in zip(infos, cinfo, strict=True)]
                gain = (cur - _objective(new, idx, goal)) / cost
                if gain > best_gain:
                    best, best_gain, best_t = j, gain, cost
            if best < 0:
                break
            leg = cands[best]
            chosen.append(leg)
            infos = [inf + ci[best] for inf, ci in zip(infos, cinfo, strict=True)]
            t_used += best_t
            pos, yaw = leg.end, leg.end_yaw
        if not chosen:
            break
        if duration is not None or t_used >= budget - 1e-9:
            break
        # identify's exact prediction on the joined flight (its fitted part); tune's own is
        # computed once, at the end (its pseudo-true point is a nonlinear fit)
        kn, _ = join_legs(chosen, lim, start, 0.0, transit_speed)
        _, data = _states(kn, v, wind)
        quick = [m for m in models if m.kind != "tune"]
        if all(q.met for q in _predictions(data, v, quick, wind)):
            break
        scale *= 0.85
    if chosen:
        result = evaluate(v, space, lim, purpose, models, chosen, start, notes)
    if not chosen:
        raise PlanError(
            "--duration",
            f"{budget:g} s holds no leg (the shortest takes "
            f"{min(c.duration for c in cands):.1f} s)",
        )
    assert result is not None
    return result


def _all_met(
    infos: list[NDArray[np.float64]], idx: list[list[int]], targets: list[NDArray[np.float64]]
) -> bool:
    for info, ii, tg in zip(infos, idx, targets, strict=True):
        var = np.diag(np.linalg.inv(info))[ii]
        if np.any(Z95 * np.sqrt(var) > tg):
            return False
    return True


def _predictions(
    data: DragData, v: PlanVehicle, models: list[Model], wind: NDArray[np.float64]
) -> list[Prediction]:
    t_end = float(data.t[-1])
    preds: list[Prediction] = []
    expected = _expected(v, wind)
    for m in models:
        if m.kind == "tune":
            preds += _tune_predictions(data, v, m, wind)
            continue
        upto = data.t[0] + (t_end - data.t[0]) * m.fraction if m.fraction < 1.0 else None
        nm, info = _information(data, v, m, wind, upto)
        cov = np.linalg.inv(info + _prior(nm))
        for q, tg in zip(m.quantities, m.targets, strict=True):
            i = nm.index(q)
            preds.append(
                Prediction(m.kind, q, expected.get(q, 0.0), Z95 * math.sqrt(cov[i, i]), tg)
            )
    return preds


def predict(
    v: PlanVehicle,
    table: NDArray[np.float64],
    purpose: str,
    wind: tuple[float, float, float],
    autopilot: str = "px4",
) -> list[Prediction]:
    """The predictions (as a plan's) for any reference ``table`` (rows of
    :func:`quadlog.core.knots.sample_knots`, on a :data:`PLAN_RATE` grid or not) flown in
    ``wind``: what identify and tune will give on a flight that was not planned."""
    w = np.asarray(wind, dtype=np.float64)
    sub = table[:: max(1, round((table[1, 0] - table[0, 0]) ** -1 / PLAN_RATE))]
    acc, vel, r, thrust = ideal_states(sub, v, w)
    data = DragData(sub[:, 0], acc, vel, r, thrust, None, "flight")
    models = models_for(purpose, v, autopilot, bool(np.hypot(w[0], w[1]) > 0))
    return _predictions(data, v, models, w)


def _heading_span(yaw: NDArray[np.float64]) -> float:
    """The smallest arc (deg) holding every heading (as identify's ``heading_span``)."""
    y = np.sort(np.mod(yaw, 2 * np.pi))
    if y.size < 2:
        return 0.0
    gaps = np.diff(np.r_[y, y[0] + 2 * np.pi])
    return float(np.degrees(2 * np.pi - np.max(gaps)))


def evaluate(
    v: PlanVehicle,
    space: Space,
    lim: Limits,
    purpose: str,
    models: list[Model],
    legs: list[Leg],
    start: NDArray[np.float64],
    notes: list[str] | None = None,
    start_yaw: float = 0.0,
) -> Plan:
    """The plan of ``legs`` flown in turn from ``start`` (transits added): its predictions on
    the whole trajectory (identify's on its fitted part) and its figures."""
    kn, flown = join_legs(legs, lim, start, start_yaw, min(lim.max_speed, 3.0))
    wind = np.asarray(lim.wind, dtype=np.float64)
    tab, data = _states(kn, v, wind)
    preds = _predictions(data, v, models, wind)
    air = np.linalg.norm(data.v - wind, axis=1)
    b3 = data.r[:, :, 2]
    tilt = float(np.degrees(np.max(np.arccos(np.clip(b3[:, 2], -1.0, 1.0)))))
    return Plan(
        vehicle=v,
        space=space,
        limits=lim,
        purpose=purpose,
        models=models,
        knots=kn,
        legs=flown,
        predictions=preds,
        heading_span=_heading_span(tab[:, 16]),
        airspeed=(float(np.min(air)), float(np.max(air))),
        ground_speed_max=float(np.max(np.linalg.norm(data.v, axis=1))),
        tilt_max=tilt,
        outside=space.outside(tab[:, 1:4]),
        notes=list(notes or []),
    )


def _tune_predictions(
    data: DragData, v: PlanVehicle, m: Model, wind: NDArray[np.float64]
) -> list[Prediction]:
    """tune's three drag terms at their pseudo-true values (:func:`tune_pseudo_true`): a term
    whose predicted interval reaches zero is predicted switched off (tune keeps only
    significant terms), and the others are predicted for the model without it."""
    pt = np.asarray(tune_pseudo_true(data, m.autopilot, wind))
    at = np.array([pt[0], max(pt[1], 1e-4), max(pt[2], 1e-4)])
    use = (True, True, True)
    nm, info = _information(data, v, m, wind, None, (at, use))
    cov = np.linalg.inv(info + _prior(nm))
    sd = {t: math.sqrt(cov[nm.index(t), nm.index(t)]) for t in TUNE_TERMS}
    on = [bool(pt[k] - Z95 * sd[t] > 0) for k, t in enumerate(TUNE_TERMS)]
    use = (on[0], on[1], on[2])
    if any(use) and not all(use):
        nm, info = _information(data, v, m, wind, None, (at, use))
        cov = np.linalg.inv(info + _prior(nm))
    targets = dict(zip(m.quantities, m.targets, strict=True))
    out = []
    for j, t in enumerate(TUNE_TERMS):
        tg = targets.get(t, math.inf)
        if use[j] and t in nm:
            i = nm.index(t)
            out.append(Prediction(m.kind, t, float(pt[j]), Z95 * math.sqrt(cov[i, i]), tg))
        else:
            out.append(Prediction(m.kind, t, float(pt[j]), Z95 * sd[t], tg, "switched off"))
    return out


def _expected(v: PlanVehicle, wind: NDArray[np.float64]) -> dict[str, float]:
    m, kx, ky = _tune_expected(v)
    out = {"d1": v.d[0], "d2": v.d[1], "d3": v.d[2], "mcoef": m, "k_x": kx, "k_y": ky}
    for i, c in enumerate("xyz"):
        out[f"wind_{c}[0]"] = float(wind[i])
    return out
