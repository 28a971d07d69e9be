"""Flights to compare a plan with, as legs of :mod:`quadlog.plan.flight`: ArduPilot's
drive-and-drift pattern and a one-heading speed sweep (a flight like the PX4 logs whose
heading spans under 20 deg).

Numerics only. The drive-and-drift pattern as ArduPilot's drag-estimation Lua script flies it
onboard (restated from issue 25's description of it): a level drift to terminal velocity to
measure the wind (the reference velocity is the wind itself: airspeed zero, no tilt), then at
four headings relative to the wind (into it, across it both ways, with it) a drive at a fixed
lean (30 deg: the terminal airspeed where the drag equals ``g tan(30 deg)``) and a drift back
to the wind's velocity. The nose points into the wind throughout, so the four drives are along
body +x, +y, -x and -y. It needs the room of the drives (hundreds of metres at a 5-inch's
20 m/s terminal airspeed) and at least 1 m/s of wind (its first drift measures it).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from quadlog.conventions import G
from quadlog.core.knots import ACCEL_PEAK
from quadlog.plan.flight import Leg, PlanVehicle, knot

__all__ = ["MIN_WIND", "drive_and_drift", "one_heading", "terminal_airspeed"]

MIN_WIND = 1.0  # m/s: the pattern's first drift measures the wind; it refuses below this


def terminal_airspeed(v: PlanVehicle, lean: float) -> float:
    """The airspeed (m/s) at which the horizontal drag balances a ``lean`` (rad) tilt."""
    a = G * math.tan(lean)
    dh, ch = max(v.d[0], v.d[1]), max(v.c[0], v.c[1])
    if ch > 0:
        return (-dh + math.sqrt(dh * dh + 4 * ch * a)) / (2 * ch)
    return a / dh


def _knots(
    phases: list[tuple[float, NDArray[np.float64]]],
    start: NDArray[np.float64],
    yaw: float,
) -> NDArray[np.float64]:
    """Knots through ``(duration, velocity at its end)`` phases, positions integrated (a
    change of velocity over T moves ``(v0 + v1) T / 2``)."""
    rows = [knot(0.0, start, np.zeros(3), yaw)]
    t, p, vel = 0.0, start.copy(), np.zeros(3)
    for dur, v1 in phases:
        p = p + 0.5 * (vel + v1) * dur
        t += dur
        vel = v1
        rows.append(knot(t, p, v1, yaw))
    return np.stack(rows)


def drive_and_drift(
    v: PlanVehicle,
    wind: tuple[float, float, float],
    height: float = 5.0,
    lean_deg: float = 30.0,
    drift_s: float = 10.0,
    drive_s: float = 8.0,
    ramp_s: float = 3.0,
) -> list[Leg]:
    """The pattern (module docstring) as one leg per phase group: the first drift, then per
    heading a drive (ramp into it, hold ``drive_s``, ramp back) and a drift. Raises
    ValueError in less than :data:`MIN_WIND` of wind, as the script does."""
    w = np.asarray(wind, dtype=np.float64)
    speed = math.hypot(w[0], w[1])
    if speed < MIN_WIND:
        msg = f"the drive-and-drift pattern needs at least {MIN_WIND:g} m/s of wind, got {speed:g}"
        raise ValueError(msg)
    into = -w / speed  # unit vector into the wind
    into[2] = 0.0
    yaw = math.atan2(into[1], into[0])
    u = terminal_airspeed(v, math.radians(lean_deg))
    start = np.array([0.0, 0.0, -height])
    wv = np.array([w[0], w[1], 0.0])
    legs: list[Leg] = []
    kn = _knots([(ramp_s, wv), (drift_s, wv)], start, yaw)
    legs.append(Leg("drift", kn, 0.0, speed, yaw, "drift to terminal velocity: the wind"))
    for k in range(4):
        ang = yaw + k * math.pi / 2
        e = np.array([math.cos(ang), math.sin(ang), 0.0])
        drive = wv + u * e
        kn = _knots(
            [(ramp_s, drive), (drive_s, drive), (ramp_s, wv), (drift_s, wv)],
            legs[-1].knots[-1, 1:4],
            yaw,
        )
        kn[0, 4:7] = wv
        legs.append(
            Leg(
                "drive",
                kn,
                ang,
                float(np.linalg.norm(drive)),
                yaw,
                f"drive at {lean_deg:g} deg lean ({u:.1f} m/s airspeed) "
                f"{['into', 'right of', 'with', 'left of'][k]} the wind, then drift back",
            )
        )
    return legs


def one_heading(
    speeds: tuple[float, ...] = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0),
    height: float = 5.0,
    cruise_s: float = 5.0,
    accel: float = 2.0,
) -> list[Leg]:
    """Out and back along north at each speed, the nose north throughout: the heading never
    changes (a flight like PX4 log61: speeds 1-8 m/s at one heading)."""
    legs: list[Leg] = []
    pos = np.array([0.0, 0.0, -height])
    e = np.array([1.0, 0.0, 0.0])
    for s in speeds:
        ta = ACCEL_PEAK * s / accel
        kn = _knots(
            [
                (ta, s * e),
                (cruise_s, s * e),
                (ta, 0 * e),
                (ta, -s * e),
                (cruise_s, -s * e),
                (ta, 0 * e),
            ],
            pos,
            0.0,
        )
        legs.append(Leg("pass", kn, 0.0, s, 0.0, f"out and back north at {s:g} m/s, nose north"))
        pos = kn[-1, 1:4]
    return legs
