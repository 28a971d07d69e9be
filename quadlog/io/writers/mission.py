"""Missions a ground station loads, a trajectory for offboard flight, and a simulator scenario,
written atomically (:func:`~quadlog.io.atomic.atomic_output`).

- QGroundControl ``.plan`` (JSON), as documented in the QGroundControl developer guide, "Plan
  File Format" (``fileType`` "Plan", ``version`` 1; ``mission`` version 2 with
  ``firmwareType`` (MAV_AUTOPILOT: 12 PX4, 3 ArduPilot), ``vehicleType`` (MAV_TYPE 2,
  quadrotor), ``cruiseSpeed``, ``hoverSpeed``, ``plannedHomePosition`` ``[lat, lon, alt]``
  and ``items`` of ``SimpleItem`` with ``command``, ``frame``, ``params`` (7, NaN as null),
  ``autoContinue``, ``doJumpId``; ``geoFence`` version 2 (the room as an inclusion polygon)
  and ``rallyPoints`` version 2).
- The plain-text mission ``QGC WPL 110`` (tab-separated, MAVLink's mission file format used
  by ArduPilot's Mission Planner, MAVProxy and MAVSDK): one line per item, ``INDEX CURRENT
  FRAME COMMAND P1 P2 P3 P4 LAT LON ALT AUTOCONTINUE``, item 0 the home position.
- A trajectory CSV: ``t`` and the reference's ``p_d``, ``v_d``, ``a_d`` (NED) and ``yaw_d``,
  after ``#`` comment lines that name the frames, units and origin.
- A quadlog scenario (TOML) with ``[trajectory] kind = "knots"``.

Commands (MAV_CMD) and frames (MAV_FRAME) used: NAV_WAYPOINT 16, NAV_RETURN_TO_LAUNCH 20,
NAV_TAKEOFF 22, CONDITION_YAW 115, DO_CHANGE_SPEED 178; GLOBAL 0, MISSION 2 (commands
without a position), GLOBAL_RELATIVE_ALT 3.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from quadlog.io.atomic import atomic_output

__all__ = [
    "CMD_CHANGE_SPEED",
    "CMD_CONDITION_YAW",
    "CMD_RTL",
    "CMD_TAKEOFF",
    "CMD_WAYPOINT",
    "FIRMWARE",
    "FRAME_GLOBAL",
    "FRAME_MISSION",
    "FRAME_RELATIVE_ALT",
    "TRAJECTORY_COLUMNS",
    "MissionItem",
    "qgc_plan",
    "wpl_text",
    "write_qgc_plan",
    "write_scenario",
    "write_trajectory_csv",
    "write_wpl",
]

CMD_WAYPOINT = 16
CMD_RTL = 20
CMD_TAKEOFF = 22
CMD_CONDITION_YAW = 115
CMD_CHANGE_SPEED = 178
FRAME_GLOBAL = 0
FRAME_MISSION = 2
FRAME_RELATIVE_ALT = 3
FIRMWARE = {"px4": 12, "ardupilot": 3}  # MAV_AUTOPILOT
VEHICLE_QUADROTOR = 2  # MAV_TYPE_QUADROTOR
TRAJECTORY_COLUMNS = (
    "t",
    "p_d_x",
    "p_d_y",
    "p_d_z",
    "v_d_x",
    "v_d_y",
    "v_d_z",
    "a_d_x",
    "a_d_y",
    "a_d_z",
    "yaw_d",
)


@dataclasses.dataclass(frozen=True)
class MissionItem:
    """One mission item: MAV_CMD ``command``, MAV_FRAME ``frame``, its seven ``params`` (NaN:
    unset; 5-7 are latitude, longitude and altitude for a positioned command)."""

    command: int
    frame: int
    params: tuple[float, float, float, float, float, float, float]
    autocontinue: bool = True


def _json_num(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


def qgc_plan(
    items: Sequence[MissionItem],
    home: tuple[float, float, float],
    autopilot: str,
    cruise_speed: float,
    hover_speed: float,
    fence: Sequence[tuple[float, float]] = (),
) -> dict[str, object]:
    """The ``.plan`` document (see the module docstring) of ``items`` round ``home`` (lat, lon
    deg, alt m AMSL); ``fence`` the room's corners (lat, lon) as an inclusion polygon."""
    out_items: list[dict[str, object]] = []
    for i, it in enumerate(items, start=1):
        positioned = it.frame != FRAME_MISSION
        entry: dict[str, object] = {
            "autoContinue": it.autocontinue,
            "command": it.command,
            "doJumpId": i,
            "frame": it.frame,
            "params": [_json_num(p) for p in it.params],
            "type": "SimpleItem",
        }
        if positioned:
            entry["Altitude"] = float(it.params[6])
            entry["AltitudeMode"] = 1  # relative to home
            entry["AMSLAltAboveTerrain"] = None
        out_items.append(entry)
    polygons: list[dict[str, object]] = []
    if fence:
        polygons.append(
            {"inclusion": True, "polygon": [[float(a), float(b)] for a, b in fence], "version": 1}
        )
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "quadlog",
        "geoFence": {"circles": [], "polygons": polygons, "version": 2},
        "rallyPoints": {"points": [], "version": 2},
        "mission": {
            "version": 2,
            "firmwareType": FIRMWARE[autopilot],
            "vehicleType": VEHICLE_QUADROTOR,
            "cruiseSpeed": float(cruise_speed),
            "hoverSpeed": float(hover_speed),
            "globalPlanAltitudeMode": 1,
            "plannedHomePosition": [float(home[0]), float(home[1]), float(home[2])],
            "items": out_items,
        },
    }


def write_qgc_plan(path: str | os.PathLike[str], document: dict[str, object]) -> None:
    """Write a ``.plan`` document (:func:`qgc_plan`) as indented JSON."""
    text = json.dumps(document, indent=4, allow_nan=False) + "\n"
    with atomic_output(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def _wpl_num(x: float) -> str:
    if not math.isfinite(x):
        return "0"  # WPL has no "unset": 0, as Mission Planner writes
    return repr(float(x))


def wpl_text(items: Sequence[MissionItem], home: tuple[float, float, float]) -> str:
    """The ``QGC WPL 110`` text: item 0 the home position (absolute altitude, current), then
    ``items`` numbered from 1."""
    lines = ["QGC WPL 110"]
    rows = [MissionItem(CMD_WAYPOINT, FRAME_GLOBAL, (0, 0, 0, 0, *home)), *items]
    for i, it in enumerate(rows):
        fields = [str(i), "1" if i == 0 else "0", str(it.frame), str(it.command)]
        fields += [_wpl_num(p) for p in it.params]
        fields.append("1" if it.autocontinue else "0")
        lines.append("\t".join(fields))
    return "\n".join(lines) + "\n"


def write_wpl(
    path: str | os.PathLike[str], items: Sequence[MissionItem], home: tuple[float, float, float]
) -> None:
    """Write the ``QGC WPL 110`` mission (:func:`wpl_text`)."""
    text = wpl_text(items, home)
    with atomic_output(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_trajectory_csv(
    path: str | os.PathLike[str],
    table: NDArray[np.float64],
    home: tuple[float, float, float] | None,
    comments: Sequence[str] = (),
) -> None:
    """Write the sampled reference ``table`` (rows of :func:`quadlog.core.knots.sample_knots`)
    as ``t, p_d_*, v_d_*, a_d_*, yaw_d`` with a commented header naming frames and units."""
    head = [
        "# quadlog plan trajectory: the reference to fly (offboard or motion-capture room)",
        "# frame: local NED (x north, y east, z down) with the origin at home on the ground; "
        "yaw_d is the heading from north towards east",
        "# units: t s; p_d_* m; v_d_* m/s; a_d_* m/s^2; yaw_d rad",
    ]
    if home is not None:
        head.append(
            f"# home: lat {home[0]:.8f} deg, lon {home[1]:.8f} deg, alt {home[2]:.3f} m AMSL"
        )
    head += [f"# {c}" for c in comments]
    cols = np.column_stack([table[:, 0:10], table[:, 16]])
    body = "\n".join(",".join(repr(float(x)) for x in row) for row in cols)
    text = "\n".join([*head, ",".join(TRAJECTORY_COLUMNS), body]) + "\n"
    with atomic_output(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def _toml_str(s: str) -> str:
    return json.dumps(s, ensure_ascii=False).replace("\x7f", "\\u007f")


def write_scenario(
    path: str | os.PathLike[str],
    *,
    scenario_id: str,
    title: str,
    vehicle: str,
    knots: NDArray[np.float64],
    wind: tuple[float, float, float],
    method: str = "drag_utilization",
    rate: float = 100.0,
    extra: str = "",
) -> None:
    """Write a quadlog scenario that flies ``knots`` (``[trajectory] kind = "knots"``) with
    ``vehicle`` (a bundled name or a path) in the constant ``wind`` (m/s NED); ``extra`` is
    TOML appended as it is (e.g. a ``[plant]`` table)."""
    dur = float(knots[-1, 0] - knots[0, 0])
    rows = ",\n".join(
        "  [" + ", ".join(repr(float(x)) for x in row) + "]" for row in np.asarray(knots)
    )
    text = (
        f"id = {_toml_str(scenario_id)}\n"
        f"title = {_toml_str(title)}\n"
        f"vehicle = {_toml_str(vehicle)}\n"
        f"methods = [{_toml_str(method)}]\n"
        f"duration = {dur!r}\n"
        f"metric_start = {min(5.0, 0.1 * dur)!r}\n"
        "runs = 1\n\n"
        "[trajectory]\n"
        'kind = "knots"\n'
        "# rows: t s, p m (NED), v m/s, a m/s^2, yaw rad, yaw rate rad/s (quadlog.core.knots)\n"
        f"rate = {float(rate)!r}\n"
        f"knots = [\n{rows},\n]\n\n"
        "[wind]\n"
        f'kind = "{"constant" if any(wind) else "none"}"\n'
        + (
            f"velocity = [{float(wind[0])!r}, {float(wind[1])!r}, {float(wind[2])!r}]\n"
            if any(wind)
            else ""
        )
        + (f"\n{extra.strip()}\n" if extra.strip() else "")
    )
    with atomic_output(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
