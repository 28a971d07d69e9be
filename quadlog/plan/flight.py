"""The flight a plan is made of: the room it may use, the vehicle's limits, legs, and the ideal
states along them.

Numerics only. Local frame: NED metres with the origin at home (the take-off point on the
ground), so heights are ``-p_z``. A leg is a piece of reference trajectory between two rests
(or one hover); legs are joined by transits, and the whole flight is a list of knots of
:mod:`quadlog.core.knots` (the same reference the simulator flies from the scenario).

Ideal states (:func:`ideal_states`): the vehicle flying the reference exactly in a constant
wind, by differential flatness with drag: the thrust direction ``b3 = -t / |t|`` with ``t =
a - g e3 + R D R^T (v - w) + c |u| R u`` (``u = R^T (v - w)``, quadratic term on the airspeed
norm), ``R`` from ``b3`` and the reference yaw, solved by fixed-point iteration (drag depends
on ``R``); the accelerometer reads ``R^T (a - g e3)`` and the mass-normalised thrust is
``|t|``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray

from quadlog.conventions import G
from quadlog.core.knots import ACCEL_PEAK, KNOT_COLUMNS, REST_ACCEL, REST_SPEED

__all__ = [
    "CRUISE_MIN",
    "Leg",
    "Limits",
    "PlanVehicle",
    "Space",
    "chord_needed",
    "drag_accel",
    "ideal_states",
    "join_legs",
    "tilt_needed",
]

CRUISE_MIN = 1.0  # s at constant speed on every pass (the part the accelerations do not blur)


@dataclasses.dataclass(frozen=True)
class PlanVehicle:
    """What the planner knows of the vehicle: ``mass`` (kg), ``thrust_to_weight``, the expected
    drag ``d`` (1/s, body axes) and quadratic ``c`` (1/m, on the airspeed norm), the model
    identify will fit (``form``: ``linear`` or ``quadratic``), the residual noise ``noise``
    (m/s^2, standard deviation) with its correlation time ``noise_time`` (s), and where those
    came from (``noise_source``)."""

    name: str
    mass: float
    thrust_to_weight: float
    d: tuple[float, float, float]
    c: tuple[float, float, float] = (0.0, 0.0, 0.0)
    form: str = "linear"
    noise: float = 0.3
    noise_time: float = 0.02
    noise_source: str = "default"
    z_axis: bool = True  # identify fits d3 (the log has thrust or rotor speeds)
    calibrated_form: str | None = None  # the form of the calibrated file planned from
    form_note: str | None = None  # what of that form the plan leaves out

    @property
    def tilt_limit(self) -> float:
        """The steepest tilt (rad) at which 80 % of the maximum thrust still holds height."""
        return math.acos(min(1.0, 1.0 / (0.8 * self.thrust_to_weight)))


def drag_accel(v: PlanVehicle, airspeed: float) -> float:
    """The horizontal drag acceleration (m/s^2) at ``airspeed`` (m/s), the larger axis's."""
    return max(v.d[0], v.d[1]) * airspeed + max(v.c[0], v.c[1]) * airspeed * airspeed


def tilt_needed(v: PlanVehicle, airspeed: float, accel: float = 0.0) -> float:
    """The tilt (rad) that holds ``airspeed`` against drag while accelerating at ``accel``."""
    return math.atan((drag_accel(v, airspeed) + accel) / G)


def chord_needed(speed: float, accel: float) -> float:
    """The straight line (m) a pass at ``speed`` needs: from rest, :data:`CRUISE_MIN` at speed,
    to rest, with minimum-jerk accelerations peaking at ``accel``."""
    t_acc = ACCEL_PEAK * speed / accel
    return speed * t_acc + speed * CRUISE_MIN


@dataclasses.dataclass(frozen=True)
class Space:
    """The room: a box ``x`` by ``y`` (m, north by east, centred on home) or a cylinder of
    ``radius`` (m) round home, ``z`` (m) high above home; the reference keeps ``margin`` (m)
    from every wall (room for the tracking error)."""

    x: float
    y: float
    z: float
    radius: float | None = None
    margin: float = 1.0

    @property
    def low(self) -> float:
        """The lowest height (m) the legs fly at."""
        return min(2.0, self.z / 3.0)

    @property
    def high(self) -> float:
        return self.z - min(self.margin, self.z / 5.0)

    @property
    def cruise(self) -> float:
        """The height (m) of the horizontal legs."""
        return 0.5 * (self.low + self.high)

    def half_chord(self, course: float) -> float:
        """The distance (m) from the centre to the inner wall along ``course`` (rad)."""
        if self.radius is not None:
            return self.radius - self.margin
        c, s = abs(math.cos(course)), abs(math.sin(course))
        hx, hy = self.x / 2 - self.margin, self.y / 2 - self.margin
        return min(hx / c if c > 1e-12 else math.inf, hy / s if s > 1e-12 else math.inf)

    def longest(self) -> float:
        """The longest straight line (m) through the centre inside the margins."""
        if self.radius is not None:
            return 2.0 * (self.radius - self.margin)
        return 2.0 * math.hypot(self.x / 2 - self.margin, self.y / 2 - self.margin)

    def describe(self) -> str:
        if self.radius is not None:
            return f"a cylinder of radius {self.radius:g} m, {self.z:g} m high"
        return f"a {self.x:g} x {self.y:g} x {self.z:g} m box"

    def outside(self, p: NDArray[np.float64], tol: float = 1e-6) -> float:
        """How far (m) the farthest point of ``p`` (n, 3, NED) lies outside the room (0: in)."""
        h = -p[:, 2]
        out = np.maximum(np.maximum(h - self.z, -h), 0.0)
        if self.radius is not None:
            out = np.maximum(out, np.hypot(p[:, 0], p[:, 1]) - self.radius)
        else:
            out = np.maximum(out, np.abs(p[:, 0]) - self.x / 2)
            out = np.maximum(out, np.abs(p[:, 1]) - self.y / 2)
        worst = float(np.max(out)) if out.size else 0.0
        return worst if worst > tol else 0.0


@dataclasses.dataclass(frozen=True)
class Limits:
    """The flight's limits: ground ``max_speed`` (m/s), ``max_tilt`` (rad), the acceleration of
    the transitions ``accel`` (m/s^2), ``yaw_rate`` (rad/s), the expected wind (m/s NED)."""

    max_speed: float
    max_tilt: float
    accel: float
    yaw_rate: float
    wind: tuple[float, float, float]

    @property
    def wind_speed(self) -> float:
        return math.hypot(self.wind[0], self.wind[1])


@dataclasses.dataclass(frozen=True)
class Leg:
    """One leg: ``kind`` (``hover``, ``pass``, ``climb``, ``transit``, ``drift``, ``drive``),
    its knots (rows of :data:`quadlog.core.knots.KNOT_COLUMNS`, times from 0), course (rad,
    direction of travel), ground speed (m/s), yaw (rad, at the start), and why it is there."""

    kind: str
    knots: NDArray[np.float64]
    course: float
    speed: float
    yaw: float
    reason: str

    @property
    def duration(self) -> float:
        return float(self.knots[-1, 0] - self.knots[0, 0])

    @property
    def start(self) -> NDArray[np.float64]:
        out: NDArray[np.float64] = self.knots[0, 1:4]
        return out

    @property
    def end(self) -> NDArray[np.float64]:
        out: NDArray[np.float64] = self.knots[-1, 1:4]
        return out

    @property
    def end_yaw(self) -> float:
        return float(self.knots[-1, 10])


def knot(
    t: float, p: NDArray[np.float64], v: NDArray[np.float64], yaw: float, yaw_rate: float = 0.0
) -> NDArray[np.float64]:
    """One knot row (zero acceleration)."""
    row = np.zeros(KNOT_COLUMNS)
    row[0] = t
    row[1:4] = p
    row[4:7] = v
    row[10] = yaw
    row[11] = yaw_rate
    return row


def transit(
    start: NDArray[np.float64],
    yaw0: float,
    end: NDArray[np.float64],
    yaw1: float,
    lim: Limits,
    speed: float,
) -> Leg:
    """Rest to rest along a straight line, turning from ``yaw0`` to ``yaw1`` (the shorter way)
    on the way; its peak speed at most ``speed`` and peak acceleration at most ``lim.accel``."""
    length = float(np.linalg.norm(end - start))
    dyaw = (yaw1 - yaw0 + math.pi) % (2 * math.pi) - math.pi
    t = max(
        math.sqrt(REST_ACCEL * length / lim.accel) if length > 0 else 0.0,
        REST_SPEED * length / speed if length > 0 else 0.0,
        REST_SPEED * abs(dyaw) / lim.yaw_rate,
        1.0,
    )
    zero = np.zeros(3)
    kn = np.stack([knot(0.0, start, zero, yaw0), knot(t, end, zero, yaw0 + dyaw)])
    d = end - start
    course = math.atan2(d[1], d[0]) if length > 0 else 0.0
    return Leg("transit", kn, course, length * REST_SPEED / t, yaw0, "transit between legs")


def join_legs(
    legs: list[Leg], lim: Limits, start: NDArray[np.float64], start_yaw: float, speed: float
) -> tuple[NDArray[np.float64], list[tuple[Leg, float]]]:
    """The knots of the whole flight (times from 0): from rest at ``start``, each leg in turn
    with a transit (:func:`transit`, peak speed ``speed``) to its start where it does not begin
    where the previous one ended; and the legs flown (transits included) with their start
    times."""
    rows: list[NDArray[np.float64]] = []
    flown: list[tuple[Leg, float]] = []
    t = 0.0
    pos = np.asarray(start, dtype=np.float64)
    yaw = start_yaw
    for leg in legs:
        gap = float(np.linalg.norm(leg.start - pos))
        turn = abs((leg.yaw - yaw + math.pi) % (2 * math.pi) - math.pi)
        if gap > 1e-6 or turn > 1e-6:
            tr = transit(pos, yaw, leg.start, leg.yaw, lim, speed)
            kn = tr.knots.copy()
            kn[:, 0] += t
            rows.append(kn if not rows else kn[1:])
            flown.append((dataclasses.replace(tr, knots=kn), t))
            t = float(kn[-1, 0])
            yaw = float(kn[-1, 10])  # yaw0 + the shorter turn: the leg's yaw + 2 pi k
        kn = leg.knots.copy()
        kn[:, 0] += t - kn[0, 0]
        # the leg's yaw moved by the whole turns that make it continue from where the vehicle
        # points (a leg that turned a full turn ends 2 pi past its start; unwinding that
        # would spin the vehicle back round at several times the yaw-rate limit)
        wind = 2 * math.pi * round((yaw - float(kn[0, 10])) / (2 * math.pi))
        if wind != 0.0:
            kn[:, 10] += wind
            wound = leg.knots.copy()
            wound[:, 10] += wind
            leg = dataclasses.replace(leg, knots=wound, yaw=leg.yaw + wind)
        rows.append(kn if not rows else kn[1:])
        flown.append((leg, t))
        t = float(kn[-1, 0])
        pos = leg.end
        yaw = leg.end_yaw
    return np.concatenate(rows), flown


def ideal_states(
    table: NDArray[np.float64],
    v: PlanVehicle,
    wind: NDArray[np.float64] | tuple[float, float, float],
    iterations: int = 50,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``(acc, vel, r, thrust)`` of the vehicle flying the sampled reference ``table``
    (:func:`quadlog.core.knots.sample_knots` rows) exactly in the constant ``wind`` (m/s NED):
    body specific force (n, 3), world velocity (n, 3), attitude (n, 3, 3) and mass-normalised
    thrust (n,), as the module docstring derives them."""
    w = np.asarray(wind, dtype=np.float64)
    vel = table[:, 4:7]
    acc_w = table[:, 7:10].copy()
    acc_w[:, 2] -= G  # a - g e3
    yaw = table[:, 16]
    dd = np.asarray(v.d, dtype=np.float64)
    cc = np.asarray(v.c, dtype=np.float64)
    vrel = vel - w
    r = _attitude(acc_w, yaw)
    drag_b = np.zeros_like(vrel)
    for _ in range(iterations):  # a contraction by about |D| / g per step
        u = np.einsum("nji,nj->ni", r, vrel)
        un = np.linalg.norm(u, axis=1, keepdims=True)
        drag_b = dd * u + cc * un * u  # mass-normalised drag (body), opposite to the force
        t = acc_w + np.einsum("nij,nj->ni", r, drag_b)
        r_new = _attitude(t, yaw)
        done = float(np.max(np.abs(r_new - r))) < 1e-13
        r = r_new
        if done:
            break
    u = np.einsum("nji,nj->ni", r, vrel)
    un = np.linalg.norm(u, axis=1, keepdims=True)
    drag_b = dd * u + cc * un * u
    thrust = np.linalg.norm(acc_w + np.einsum("nij,nj->ni", r, drag_b), axis=1)
    acc_b = np.einsum("nji,nj->ni", r, acc_w)
    return acc_b, vel, r, thrust


def _attitude(t: NDArray[np.float64], yaw: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotations (n, 3, 3) with ``b3 = -t / |t|`` and heading ``yaw`` (the geometric
    controller's construction: ``b2 = b3 x b1c / |.|``, ``b1 = b2 x b3``)."""
    b3 = -t / np.sqrt(np.einsum("ni,ni->n", t, t))[:, None]
    cy, sy = np.cos(yaw), np.sin(yaw)
    # b2 = b3 x (cos yaw, sin yaw, 0), normalised; b1 = b2 x b3
    b2 = np.stack([-b3[:, 2] * sy, b3[:, 2] * cy, b3[:, 0] * sy - b3[:, 1] * cy], axis=1)
    b2 /= np.sqrt(np.einsum("ni,ni->n", b2, b2))[:, None]
    b1 = np.stack(
        [
            b2[:, 1] * b3[:, 2] - b2[:, 2] * b3[:, 1],
            b2[:, 2] * b3[:, 0] - b2[:, 0] * b3[:, 2],
            b2[:, 0] * b3[:, 1] - b2[:, 1] * b3[:, 0],
        ],
        axis=1,
    )
    out: NDArray[np.float64] = np.stack([b1, b2, b3], axis=2)
    return out
