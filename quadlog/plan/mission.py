"""A plan as a ground station's mission: waypoints with speeds and headings, in geodetic
coordinates round a home position.

Numerics only. Local NED metres are mapped to latitude and longitude on the tangent plane at
home with the WGS-84 radii of curvature there (north: the meridian radius ``M``, east: the
prime-vertical radius ``N cos(lat)``): a flat-earth approximation whose horizontal error grows
as the square of the distance ``r`` from home, about ``r^2 (1 + |tan(lat)|) / (2 a)``
(:func:`tangent_error`): below a millimetre within 60 m at mid latitudes, about 4 cm at 500 m
and 16 cm at 1 km at 47 deg (not for plans beyond 1 km). Altitudes are relative to home
(``MAV_FRAME_GLOBAL_RELATIVE_ALT``).

A waypoint mission is flown by the autopilot's own position controller, not on the planned
reference: each pass is a waypoint at both ends with the pass's speed set before it, and the
heading set by ``CONDITION_YAW`` before each waypoint. The autopilot's accelerations and corner
handling differ from the planned minimum-jerk profile, so the flight it gives is close to the
plan, not the plan itself; the trajectory CSV and the scenario carry the reference exactly.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray

from quadlog.plan.design import Plan

__all__ = [
    "WGS84_A",
    "WGS84_E2",
    "Waypoint",
    "check_home",
    "ned_to_geodetic",
    "tangent_error",
    "waypoints",
]

WGS84_A = 6378137.0  # m, semi-major axis
WGS84_E2 = 6.69437999014e-3  # first eccentricity squared


def check_home(lat: float, lon: float, alt: float) -> str | None:
    """Why ``(lat, lon, alt)`` (deg, deg, m above mean sea level) is not a place on the globe
    a vehicle can take off from, or None."""
    if not all(math.isfinite(x) for x in (lat, lon, alt)):
        return f"{lat:g},{lon:g},{alt:g} is not three finite numbers"
    if not -90.0 <= lat <= 90.0:
        return f"latitude {lat:g} deg is outside -90 .. 90"
    if abs(lat) > 89.0:
        return f"latitude {lat:g} deg is within 1 deg of a pole (the tangent plane fails there)"
    if not -180.0 <= lon <= 180.0:
        return f"longitude {lon:g} deg is outside -180 .. 180"
    if not -500.0 <= alt <= 10000.0:
        return f"altitude {alt:g} m is outside -500 .. 10000 m above mean sea level"
    return None


def ned_to_geodetic(
    home: tuple[float, float, float], ned: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``(n, 3)`` rows ``[lat, lon, alt_relative]`` (deg, deg, m above home) of local NED points
    ``ned`` (m) round ``home`` (lat, lon deg; alt m), on the tangent plane (module docstring)."""
    lat0 = math.radians(home[0])
    s2 = math.sin(lat0) ** 2
    m = WGS84_A * (1 - WGS84_E2) / (1 - WGS84_E2 * s2) ** 1.5
    n = WGS84_A / math.sqrt(1 - WGS84_E2 * s2)
    p = np.atleast_2d(np.asarray(ned, dtype=np.float64))
    lat = home[0] + np.degrees(p[:, 0] / m)
    lon = home[1] + np.degrees(p[:, 1] / (n * math.cos(lat0)))
    lon = (lon + 180.0) % 360.0 - 180.0
    out: NDArray[np.float64] = np.stack([lat, lon, -p[:, 2]], axis=1)
    return out


def tangent_error(lat: float, distance: float) -> float:
    """The order (m) of the tangent plane's horizontal error ``distance`` (m) from a home at
    latitude ``lat`` (deg): the second-order terms the plane leaves out."""
    return distance**2 * (1.0 + abs(math.tan(math.radians(lat)))) / (2.0 * WGS84_A)


@dataclasses.dataclass(frozen=True)
class Waypoint:
    """A point to fly to (local NED, m) at ``speed`` (m/s, ground) with heading ``yaw`` (deg
    from north, clockwise seen from above), held ``hold`` seconds on arrival; ``kind`` the leg's."""

    ned: tuple[float, float, float]
    speed: float
    yaw: float
    hold: float
    kind: str


def waypoints(plan: Plan) -> list[Waypoint]:
    """The plan's rests as waypoints: a hover's point (held for its time), a transit's end,
    and every turning point of a pass or a climb, each with the speed flown to it and the
    heading there."""
    out: list[Waypoint] = []
    for leg, _ in plan.legs:
        kn = leg.knots
        if leg.kind == "hover":
            p = kn[0, 1:4]
            yaw = math.degrees(float(kn[0, 10])) % 360.0
            out.append(
                Waypoint((float(p[0]), float(p[1]), float(p[2])), 1.0, yaw, leg.duration, leg.kind)
            )
            continue
        speed = max(leg.speed, 0.5)
        for i in range(1, kn.shape[0]):
            if float(np.linalg.norm(kn[i, 4:7])) > 1e-9:
                continue  # speed is held through this knot: no waypoint
            yaw = math.degrees(float(kn[i, 10])) % 360.0
            p = kn[i, 1:4]
            out.append(Waypoint((float(p[0]), float(p[1]), float(p[2])), speed, yaw, 0.0, leg.kind))
    return out
