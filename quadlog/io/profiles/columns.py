"""Column maps: a table's columns (a lab's CSV or Parquet export) into FlightLog columns.

A topic map with a ``[columns]`` table (``--map FILE``; :func:`quadlog.io.profiles.load_map`
reads it, ``datasets/maps/lab-mocap-zup.toml`` documents every key) names, per FlightLog
quantity, the column that holds it: a list-valued column (a JSON list per cell, or an Arrow
list) or a list of scalar columns, in the order of their axes::

    [columns]
    t = "time"                       # required
    position = "pos"                 # required: 3
    attitude = ["qx", "qy", "qz", "qw"]  # required: 4, in [frames] quaternion order
    velocity = "vel"                 # optional (derived from position when absent): 3
    angular_rate = "omega"           # optional: 3, in [frames] angular_rate's frame
    acceleration = "acc"             # optional (derived when absent): 3, body specific force
    thrust = "thrust_sp"             # optional: 1; times thrust_scale, or over hover_throttle
    thrust_scale = "hover_thr"       # optional: a column or a number
    hover_throttle = 0.42            # optional: a column or a number
    rotor_speeds = ["m1", "m2", "m3", "m4"]  # optional: rad/s
    wind = "wind"                    # optional: ground truth, world frame, 3

Conversions, each exact except where a derivative is needed:

- world vectors (position, world velocity, world angular rate, wind) by the signed
  permutation of the declared world frame (``ned``, ``enu``, a z-up ``nwu``, ...: any
  right-handed triple of axis letters, :func:`quadlog.conventions.world_matrix`) into NED;
  body vectors (body velocity, body rates, accelerometer) from ``frd``/``flu`` (or another
  triple) into FRD: sign flips and copies, bitwise exact;
- the attitude from ``[frames] quaternion`` order (``wxyz`` or the scalar-last ``xyzw`` of
  ROS, Eigen's coefficients and scipy) to scalar first, then ``q_ned_frd = q(T_w) q q(B_b)^-1``
  (:func:`quadlog.conventions.quat_to_ned_frd`; exact to rounding, about 1e-16);
- world-frame angular rates into body FRD rates, ``omega_b = R^T omega_w`` (to rounding);
- no accelerometer: the specific force ``f = R^T (dv/dt - g e3)`` with the smoothed
  derivative of :func:`quadlog.core.signal.derive_specific_force` over ``[derive]
  specific_force_window`` seconds; the columns are marked derived (``meta.derived``) and the
  log says so in plain words (``meta.extra["warnings"]``), and so does ``identify``;
- no velocity: d/dt of position over ``[derive] velocity_window`` seconds, marked derived;
- thrust: ``thrust x thrust_scale`` in ``[units] thrust`` (newton, mass_normalized or
  normalized), or ``m g thrust / hover_throttle`` newtons (PX4's ``MPC_THR_HOVER`` sense:
  the setpoint at which the vehicle hovers; needs the mass).
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from quadlog.conventions import (
    G,
    body_matrix,
    body_to_frd,
    quat_to_ned_frd,
    world_matrix,
    world_to_ned,
)
from quadlog.core.rotations import quat_to_rot
from quadlog.core.signal import derive_specific_force, derive_velocity
from quadlog.io.errors import LogReadError
from quadlog.io.profiles.thrust import THRUST_UNITS, thrust_columns
from quadlog.model.flightlog import FlightLog, LogMeta

if TYPE_CHECKING:  # pyarrow's tables only where a table is read
    from quadlog.io.containers.tabular import RawTable

__all__ = ["COLUMN_ROLES", "ColumnMap", "flightlog_from_table", "parse_column_map"]

COLUMN_ROLES: dict[str, int | None] = {
    "t": 1,
    "position": 3,
    "attitude": 4,
    "velocity": 3,
    "angular_rate": 3,
    "acceleration": 3,
    "thrust": 1,
    "thrust_scale": 1,
    "hover_throttle": 1,
    "rotor_speeds": None,  # any number of rotors
    "wind": 3,
}
"""The quantities a column map can name, with the number of values per sample."""

TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
QUAT_ORDERS = ("wxyz", "xyzw")
QUAT_RENORM_TOL = 1e-3
"""Largest ``| |q| - 1 |`` a column map normalises (a quaternion written with 6 digits);
beyond it the attitude column is refused."""

DEFAULT_SPECIFIC_FORCE_WINDOW = 0.1  # s: five samples at 50 Hz motion capture
DEFAULT_VELOCITY_WINDOW = 0.05  # s


@dataclasses.dataclass
class ColumnMap:
    """Which columns hold which quantity (``columns``: a name, a list of names, or a number
    for ``thrust_scale``/``hover_throttle``), with the frames, units and derivative windows."""

    columns: dict[str, Any]
    source: str
    world: str = "ned"
    body: str = "frd"
    velocity_frame: str = "world"
    angular_rate_frame: str = "body"
    quaternion: str = "wxyz"
    time_unit: str = "s"
    time_origin: str = "relative"  # "relative" or "unix" (then the start time is kept)
    thrust_units: str = "newton"
    specific_force_window: float = DEFAULT_SPECIFIC_FORCE_WINDOW
    velocity_window: float = DEFAULT_VELOCITY_WINDOW


def _frame(src: str, key: str, value: Any, kind: str) -> str:
    try:
        (world_matrix if kind == "world" else body_matrix)(value)
    except ValueError as err:
        raise LogReadError(src, f"{key}: {err}") from None
    out: str = value
    return out


def _choice(src: str, key: str, value: object, allowed: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in allowed:
        raise LogReadError(src, f"'{key}' must be one of {', '.join(allowed)}, got {value!r}")
    return value


def parse_column_map(src: str, data: dict[str, Any]) -> ColumnMap:
    """The ``[columns]`` table of a map (already parsed TOML ``data``) with the keys of
    ``[frames]``, ``[units]`` and ``[derive]`` that concern tables; errors name the map and
    the key."""
    cols = data["columns"]
    if not isinstance(cols, dict):
        raise LogReadError(src, f"[columns] must be a table, got {cols!r}")
    if extra := sorted(set(cols) - set(COLUMN_ROLES)):
        raise LogReadError(
            src,
            f"[columns] {', '.join(extra)}: unknown key; keys: {', '.join(COLUMN_ROLES)}",
        )
    for need in ("t", "position", "attitude"):
        if need not in cols:
            raise LogReadError(src, f'[columns] needs {need} = "column name"')
    for role, value in cols.items():
        width = COLUMN_ROLES[role]
        numeric_ok = role in ("thrust_scale", "hover_throttle")
        if numeric_ok and isinstance(value, int | float) and not isinstance(value, bool):
            if not (math.isfinite(value) and value > 0):
                raise LogReadError(src, f"columns.{role} must be a positive number, got {value!r}")
            continue
        if isinstance(value, str) and value:
            continue
        if (
            isinstance(value, list)
            and value
            and all(isinstance(v, str) and v for v in value)
            and (width is None or len(value) == width)
        ):
            continue
        want = "a column name" if width == 1 else "a column name or a list of column names"
        if width not in (1, None):
            want = f"a list-valued column's name or a list of {width} column names"
        if numeric_ok:
            want += " or a positive number"
        raise LogReadError(src, f"columns.{role} must be {want}, got {value!r}")
    if "thrust_scale" in cols and "hover_throttle" in cols:
        raise LogReadError(src, "[columns] gives thrust_scale and hover_throttle: give one")
    if ("thrust_scale" in cols or "hover_throttle" in cols) and "thrust" not in cols:
        raise LogReadError(src, "[columns] gives a thrust scale but no thrust column")
    frames = data.get("frames", {})
    units = data.get("units", {})
    derive = data.get("derive", {})
    if not isinstance(derive, dict):
        raise LogReadError(src, f"[derive] must be a table, got {derive!r}")
    if extra := sorted(set(derive) - {"specific_force_window", "velocity_window"}):
        raise LogReadError(src, f"[derive] {', '.join(extra)}: unknown key")
    windows = {}
    for key, default in (
        ("specific_force_window", DEFAULT_SPECIFIC_FORCE_WINDOW),
        ("velocity_window", DEFAULT_VELOCITY_WINDOW),
    ):
        w = derive.get(key, default)
        if isinstance(w, bool) or not isinstance(w, int | float) or not 0 <= w <= 10:
            raise LogReadError(src, f"derive.{key} must be 0 .. 10 seconds, got {w!r}")
        windows[key] = float(w)
    thrust_units = _choice(
        src,
        "units.thrust",
        units.get("thrust", "normalized" if "hover_throttle" in cols else "newton"),
        THRUST_UNITS,
    )
    if "hover_throttle" in cols and thrust_units != "normalized":
        raise LogReadError(
            src,
            "columns.hover_throttle divides a normalised setpoint: [units] thrust must be "
            f'"normalized", got {thrust_units!r}',
        )
    return ColumnMap(
        columns=dict(cols),
        source=src,
        world=_frame(src, "frames.world", frames.get("world", "ned"), "world"),
        body=_frame(src, "frames.body", frames.get("body", "frd"), "body"),
        velocity_frame=_choice(
            src, "frames.velocity", frames.get("velocity", "world"), ("world", "body")
        ),
        angular_rate_frame=_choice(
            src, "frames.angular_rate", frames.get("angular_rate", "body"), ("world", "body")
        ),
        quaternion=_choice(src, "frames.quaternion", frames.get("quaternion", "wxyz"), QUAT_ORDERS),
        time_unit=_choice(src, "units.time", units.get("time", "s"), tuple(TIME_UNITS)),
        time_origin=_choice(
            src, "units.time_origin", units.get("time_origin", "relative"), ("relative", "unix")
        ),
        thrust_units=thrust_units,
        **windows,
    )


def _values(table: RawTable, cmap: ColumnMap, role: str, width: int | None) -> NDArray[np.float64]:
    """The ``(n, width)`` values of ``role`` (``(n,)`` for width 1); errors name the map, the
    key and the column."""
    spec = cmap.columns[role]
    where = f"column map {cmap.source}: columns.{role}"

    def one(name: str) -> NDArray[np.float64]:
        if name not in table.names:
            have = ", ".join(table.names[:12]) + (", ..." if len(table.names) > 12 else "")
            raise LogReadError(
                table.path, f"{where} names column {name!r}, which the file lacks (it has: {have})"
            )
        return table.column(name)

    if isinstance(spec, int | float):
        return np.full(table.n_rows, float(spec))
    if isinstance(spec, str):
        arr = one(spec)
        if width == 1:
            if arr.ndim != 1:
                raise LogReadError(
                    table.path,
                    f"{where}: column {spec!r} holds lists, where one number is expected",
                )
            return arr
        if arr.ndim != 2:
            raise LogReadError(
                table.path,
                f"{where}: column {spec!r} holds one number per sample, where a list of "
                f"{width or 'rotor speeds'} is expected (or name {width or 'the'} columns)",
            )
        if width is not None and arr.shape[1] != width:
            raise LogReadError(
                table.path,
                f"{where}: column {spec!r} holds lists of {arr.shape[1]} numbers, where "
                f"{width} are expected",
            )
        return arr
    parts = []
    for name in spec:
        arr = one(name)
        if arr.ndim != 1:
            raise LogReadError(
                table.path, f"{where}: column {name!r} holds lists, where one number is expected"
            )
        parts.append(arr)
    return np.stack(parts, axis=1)


def flightlog_from_table(
    table: RawTable, cmap: ColumnMap, mass: float | None, vehicle: str | None = None
) -> FlightLog:
    """The FlightLog of a lab export through its column map (module docstring).

    Raises :class:`LogReadError` (one line naming the file, the map's key and the column) for
    a column the file lacks, a list of the wrong length, text where numbers are expected, an
    attitude that is not a unit quaternion, or a thrust the declared units cannot be.
    """
    path = table.path
    if table.n_rows < 2:
        raise LogReadError(path, f"the table has {table.n_rows} rows; a flight needs at least 2")
    warnings: list[str] = []
    derived: list[str] = []
    t_raw = _values(table, cmap, "t", 1) * TIME_UNITS[cmap.time_unit]
    t0 = float(t_raw[0])
    t = t_raw - t0
    pos = world_to_ned(_values(table, cmap, "position", 3), cmap.world)
    q_in = _values(table, cmap, "attitude", 4)
    if cmap.quaternion == "xyzw":
        q_in = q_in[:, [3, 0, 1, 2]]
    qn = np.linalg.norm(q_in, axis=1)
    dev = np.abs(qn - 1.0)
    k = int(np.argmax(dev))
    if not dev[k] <= QUAT_RENORM_TOL:
        raise LogReadError(
            path,
            f"column map {cmap.source}: columns.attitude at sample {k}: |q| = {qn[k]:.6g}, not "
            f"a unit quaternion (order {cmap.quaternion!r} declared in [frames] quaternion)",
        )
    if dev[k] > 1e-5:
        q_in = q_in / qn[:, None]
        warnings.append(f"attitude normalised (|q| was off 1 by up to {dev[k]:.2g})")
    q = quat_to_ned_frd(q_in, cmap.world, cmap.body)
    r = quat_to_rot(q)
    cols: dict[str, NDArray[np.float64]] = {"t": t}
    for j, a in enumerate("xyz"):
        cols[f"p_{a}"] = pos[:, j]
    if "velocity" in cmap.columns:
        v_in = _values(table, cmap, "velocity", 3)
        if cmap.velocity_frame == "world":
            v = world_to_ned(v_in, cmap.world)
        else:
            v = np.einsum("nij,nj->ni", r, body_to_frd(v_in, cmap.body))
    else:
        v = derive_velocity(t, pos, cmap.velocity_window)
        derived += ["v_x", "v_y", "v_z"]
        warnings.append(
            f"no velocity column: velocity derived from position (gradient, "
            f"{cmap.velocity_window:g} s moving average)"
        )
    for j, a in enumerate("xyz"):
        cols[f"v_{a}"] = v[:, j]
    for j, a in enumerate("wxyz"):
        cols[f"q_{a}"] = q[:, j]
    if "angular_rate" in cmap.columns:
        w_in = _values(table, cmap, "angular_rate", 3)
        if cmap.angular_rate_frame == "world":
            omega = np.einsum("nji,nj->ni", r, world_to_ned(w_in, cmap.world))
        else:
            omega = body_to_frd(w_in, cmap.body)
        for j, a in enumerate("xyz"):
            cols[f"omega_{a}"] = omega[:, j]
    if "acceleration" in cmap.columns:
        acc = body_to_frd(_values(table, cmap, "acceleration", 3), cmap.body)
    else:
        acc = derive_specific_force(t, v, q, cmap.specific_force_window)
        derived += ["acc_x", "acc_y", "acc_z"]
        warnings.append(
            "no accelerometer in the log: the specific force is derived from the velocity's "
            f"derivative ({cmap.specific_force_window:g} s moving average) and the attitude; "
            "it lags and smooths what an IMU would read and has no sensor offset, so drag and "
            "wind fitted from it are only as good as the motion capture's velocity"
        )
    for j, a in enumerate("xyz"):
        cols[f"acc_{a}"] = acc[:, j]
    if "rotor_speeds" in cmap.columns:
        rot = _values(table, cmap, "rotor_speeds", None)
        rot = rot[:, None] if rot.ndim == 1 else rot
        for j in range(rot.shape[1]):
            cols[f"rotor_speed_{j + 1}"] = rot[:, j]
    if "wind" in cmap.columns:
        wind = world_to_ned(_values(table, cmap, "wind", 3), cmap.world)
        for j, a in enumerate("xyz"):
            cols[f"wind_{a}"] = wind[:, j]
    report: dict[str, Any] = {"warnings": warnings}
    if "thrust" in cmap.columns:
        sp = _values(table, cmap, "thrust", 1)
        label = str(cmap.columns["thrust"])
        if "hover_throttle" in cmap.columns:
            hover = _values(table, cmap, "hover_throttle", 1)
            if mass is None:
                raise LogReadError(
                    path,
                    f"column map {cmap.source}: columns.hover_throttle gives thrust as a "
                    "multiple of the weight; give the vehicle mass (--mass KG or [vehicle] "
                    "mass in the map)",
                )
            if not np.all(hover > 0):
                i = int(np.flatnonzero(~(hover > 0))[0])
                raise LogReadError(
                    path,
                    f"column map {cmap.source}: columns.hover_throttle at sample {i} is "
                    f"{hover[i]:.6g}; a hover throttle is above 0",
                )
            cols["thrust"] = mass * G * sp / hover
        else:
            if "thrust_scale" in cmap.columns:
                sp = sp * _values(table, cmap, "thrust_scale", 1)
            cols.update(thrust_columns(sp, cmap.thrust_units, mass, path, label, cols, report))
    start_ns = round(t0 * 1e9) if cmap.time_origin == "unix" else 0
    meta = LogMeta(
        vehicle=vehicle,
        mass=mass,
        start_time_ns=start_ns,
        derived=derived,
        extra={
            "source": path,
            "format": table.format,
            "profile": f"columns:{cmap.source}",
            "profile_reason": f"column map {cmap.source}",
            "column_map": dataclasses.asdict(cmap),
            "time_offset_s": t0,
            "warnings": list(report["warnings"]),
        },
    )
    return FlightLog(cols, meta, source=path)
