"""The ROS profile: a ROS log's raw topics (:class:`~quadlog.io.raw.RawLog`) into FlightLog
columns, through a :class:`~quadlog.io.profiles.maps.TopicMap` (a built-in profile detected from
the topics, or a user's map) and the explicit alignment of :mod:`quadlog.io.align`: frames
converted to NED/FRD, every role interpolated onto one time base, gaps masked, thrust taken
from the best source, and every choice recorded in ``meta.extra``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from quadlog.conventions import body_to_frd, quat_to_ned_frd, world_to_ned
from quadlog.core.rotations import quat_to_rot
from quadlog.io.align import (
    AlignSettings,
    by_rows,
    clean_stamps,
    derive_velocity,
    gap_mask,
    interp_linear,
    slerp,
)
from quadlog.io.errors import LogReadError
from quadlog.io.profiles.maps import ROLES, TopicMap
from quadlog.io.profiles.thrust import thrust_columns
from quadlog.io.raw import RawLog, Series
from quadlog.model.flightlog import FlightLog, LogMeta

__all__ = ["build_flightlog", "used_fields"]

_XYZ = ("x", "y", "z")
_WXYZ = ("w", "x", "y", "z")


Rows = NDArray[np.int64] | None


def _every_row(rows: NDArray[np.int64], n: int) -> bool:
    """True when ``rows`` is ``0, 1, ..., n - 1`` (nothing dropped or reordered)."""
    return rows.shape[0] == n and (n == 0 or (rows[0] == 0 and bool(np.all(np.diff(rows) == 1))))


def _side_by_side(cols: Sequence[NDArray[np.generic]]) -> NDArray[np.float64] | None:
    """The 1-D float64 ``cols`` as one read-only ``(n, k)`` view when they lie side by side in
    one buffer (the compiled decoder writes a message's values as one row), else None."""
    c0 = cols[0]
    if c0.ndim != 1 or c0.dtype != np.float64 or c0.base is None:
        return None
    addr = c0.__array_interface__["data"][0]
    for j, c in enumerate(cols):
        same = c.ndim == 1 and c.dtype == c0.dtype and c.shape == c0.shape
        if not same or c.strides != c0.strides or c.__array_interface__["data"][0] != addr + 8 * j:
            return None
    if len(cols) > 1 and abs(c0.strides[0]) < 8 * len(cols):
        return None  # the rows would overlap
    view: NDArray[np.float64] = np.lib.stride_tricks.as_strided(
        c0, shape=(c0.shape[0], len(cols)), strides=(c0.strides[0], 8), writeable=False
    )
    return view


def _stacked(s: Series, names: list[str], rows: Rows) -> NDArray[np.float64]:
    """Fields as the columns of one ``(n, k)`` array, only ``rows`` of them (None: all)."""
    cols = [s.field(name) for name in names]
    if rows is not None and _every_row(rows, cols[0].shape[0]):
        rows = None  # a strided copy, not a gather
    side = _side_by_side(cols)
    if side is not None:  # neighbours in the decoder's rows: one (n, k) view, no copy
        return side if rows is None else side[rows]
    n = cols[0].shape[0] if rows is None else rows.shape[0]
    out = np.empty((n, len(cols)))
    for j, c in enumerate(cols):
        out[:, j] = c if rows is None else c[rows]
    return out


def _vec(s: Series, prefix: str, rows: Rows = None) -> NDArray[np.float64]:
    return _stacked(s, [f"{prefix}.{a}" for a in _XYZ], rows)


def _quat(s: Series, prefix: str, rows: Rows = None) -> NDArray[np.float64]:
    return _stacked(s, [f"{prefix}.{a}" for a in _WXYZ], rows)


def _pose_fields(s: Series, rows: Rows = None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    t = s.msgtype
    if t == "geometry_msgs/msg/PoseStamped":
        return _vec(s, "pose.position", rows), _quat(s, "pose.orientation", rows)
    if t in ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseWithCovarianceStamped"):
        return _vec(s, "pose.pose.position", rows), _quat(s, "pose.pose.orientation", rows)
    if t == "geometry_msgs/msg/TransformStamped":
        return _vec(s, "transform.translation", rows), _quat(s, "transform.rotation", rows)
    raise LogReadError(
        s.topic,
        f"pose topic has type {t}; expected PoseStamped, Odometry, "
        "PoseWithCovarianceStamped or TransformStamped",
    )


def _velocity_fields(s: Series, rows: Rows = None) -> tuple[NDArray[np.float64], str]:
    """Velocity vectors and their default frame ("world" or "body")."""
    t = s.msgtype
    if t == "geometry_msgs/msg/TwistStamped":
        return _vec(s, "twist.linear", rows), "world"
    if t == "geometry_msgs/msg/TwistWithCovarianceStamped":
        return _vec(s, "twist.twist.linear", rows), "world"
    if t == "geometry_msgs/msg/Vector3Stamped":
        return _vec(s, "vector", rows), "world"
    if t == "nav_msgs/msg/Odometry":
        return _vec(s, "twist.twist.linear", rows), "body"  # REP-105: twist in child_frame_id
    raise LogReadError(
        s.topic, f"velocity topic has type {t}; expected TwistStamped, Vector3Stamped or Odometry"
    )


def _thrust_field(s: Series, body: str) -> NDArray[np.float64]:
    """Collective thrust along the body 'up' axis (+z FLU, -z FRD), in the source's units."""
    t = s.msgtype
    up = 1.0 if body == "flu" else -1.0
    if t == "geometry_msgs/msg/WrenchStamped":
        return up * s.field("wrench.force.z")
    if t == "geometry_msgs/msg/Vector3Stamped":
        return up * s.field("vector.z")
    if t == "mavros_msgs/msg/AttitudeTarget":
        return s.field("thrust")
    if t in ("std_msgs/msg/Float64", "std_msgs/msg/Float32"):
        return s.field("data")
    raise LogReadError(
        s.topic,
        f"thrust topic has type {t}; expected WrenchStamped, "
        "Vector3Stamped, AttitudeTarget or Float64",
    )


def _rotate(q: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
    """``R(q) v`` row by row (attitudes scalar first)."""
    out: NDArray[np.float64] = np.einsum("nij,nj->ni", quat_to_rot(q), v)
    return out


def _yaw_ned(q: NDArray[np.float64]) -> NDArray[np.float64]:
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _indexed(s: Series, base: str) -> list[str]:
    out = []
    i = 0
    while f"{base}[{i}]" in s.fields:
        out.append(f"{base}[{i}]")
        i += 1
    return out


_USED_FIELDS: dict[str, tuple[str, ...]] = {
    "pose": (
        "pose.position.",
        "pose.orientation.",
        "pose.pose.position.",
        "pose.pose.orientation.",
        "transform.",
    ),
    "velocity": ("twist.linear.", "twist.twist.linear.", "vector."),
    "imu": ("angular_velocity.", "linear_acceleration."),
    "thrust": ("wrench.force.z", "vector.z", "thrust", "data"),
    "setpoint": (
        "points[0].transforms[0].",
        "points[0].velocities[0].linear.",
        "points[0].accelerations[0].linear.",
        "pose.position.",
        "pose.orientation.",
    ),
    "rotor_speeds": ("velocity[", "angular_velocities["),
    "wind": ("vector.",),
}
"""Field prefixes each role reads: a message with NaN/inf in one of them is dropped (and said)."""


def used_fields(tmap: TopicMap) -> dict[str, list[str]]:
    """Per topic of ``tmap``, the prefixes of the fields :func:`build_flightlog` reads.

    A velocity source of type Odometry also needs its own orientation (body-frame twist).
    """
    out: dict[str, list[str]] = {}
    for role, topic in tmap.topics.items():
        prefixes = out.setdefault(topic, [])
        extra = _USED_FIELDS["pose"] if role == "velocity" else ()
        for p in (*_USED_FIELDS.get(role, ()), *extra):
            if p not in prefixes:
                prefixes.append(p)
    return out


class _Aligner:
    def __init__(self, raw: RawLog, tmap: TopicMap, settings: AlignSettings) -> None:
        self.raw = raw
        self.tmap = tmap
        self.settings = settings
        self.report: dict[str, Any] = {"sources": {}, "warnings": []}
        self.t0: int | None = None

    def series(self, role: str) -> Series:
        topic = self.tmap.topics[role]
        s = self.raw.series.get(topic)
        if s is None:
            have = ", ".join(t.topic for t in self.raw.topics) or "none"
            raise LogReadError(
                self.raw.path, f"topic {topic!r} ({role}) not in the log; topics: {have}"
            )
        if len(s) < 2:
            raise LogReadError(
                self.raw.path, f"topic {topic!r} ({role}) has {len(s)} message(s); need at least 2"
            )
        return s

    def stamps(self, s: Series) -> NDArray[np.int64]:
        if self.settings.stamps == "log_time" or s.stamp_source != "header":
            return s.log_time_ns
        st = s.stamp_ns
        if np.all(st == 0):
            self.report["warnings"].append(
                f"{s.topic}: header stamps are all zero; using log times"
            )
            return s.log_time_ns
        return st

    def clean(self, role: str, s: Series) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        assert self.t0 is not None
        prefixes = _USED_FIELDS.get(role, ())
        used = [k for k in s.fields if k.startswith(prefixes)]
        good = np.ones(len(s), dtype=bool)
        for k in used:
            a = np.asarray(s.fields[k])
            if a.dtype.kind == "f":
                good &= np.isfinite(a)
        n_bad = int(np.count_nonzero(~good))
        rows = np.flatnonzero(good)
        cs = clean_stamps(self.stamps(s)[rows], self.t0)
        cs = type(cs)(cs.t, rows[cs.index], cs.n_out_of_order, cs.n_duplicates)
        info = {
            "topic": s.topic,
            "type": s.msgtype,
            "messages": len(s),
            "out_of_order": cs.n_out_of_order,
            "duplicates_dropped": cs.n_duplicates,
            "non_finite_dropped": n_bad,
            "frame_id": s.frame_id,
        }
        if n_bad:
            first = int(np.flatnonzero(~good)[0])
            self.report["warnings"].append(
                f"{s.topic}: {n_bad} message(s) with NaN/inf values dropped "
                f"(first: message {first})"
            )
            if n_bad > len(s) // 2:
                raise LogReadError(
                    self.raw.path,
                    f"topic {s.topic!r}: {n_bad} of {len(s)} messages hold NaN/inf values "
                    f"(first: message {first})",
                )
        if cs.n_out_of_order:
            self.report["warnings"].append(
                f"{s.topic}: {cs.n_out_of_order} out-of-order stamp(s) sorted into place"
            )
        if cs.n_duplicates:
            self.report["warnings"].append(
                f"{s.topic}: {cs.n_duplicates} sample(s) with a repeated stamp dropped (first kept)"
            )
        if cs.t.shape[0] >= 2:
            info["rate_hz"] = float(1.0 / np.median(np.diff(cs.t)))
        self.report["sources"][role] = info
        return cs.t, cs.index


def build_flightlog(
    raw: RawLog,
    tmap: TopicMap,
    settings: AlignSettings | None = None,
    mass: float | None = None,
    *,
    consume: bool = False,
) -> FlightLog:
    """Align a decoded RawLog with a topic map into a FlightLog (NED/FRD, SI).

    With ``consume`` the series of ``raw`` are dropped from it once their last role is
    aligned (a RawLog nobody else holds: its arrays are freed as the FlightLog is built).
    """
    st = settings or AlignSettings.from_table(tmap.align)
    mass = mass if mass is not None else tmap.mass
    al = _Aligner(raw, tmap, st)
    order = [r for r in ROLES if r in tmap.topics]

    def release(role: str) -> None:
        topic = tmap.topics[role]
        if consume and all(tmap.topics[r] != topic for r in order[order.index(role) + 1 :]):
            raw.series.pop(topic, None)

    pose = al.series("pose")
    al.t0 = int(np.min(al.stamps(pose)))
    tp, ip = al.clean("pose", pose)
    if tp.shape[0] < 2:
        raise LogReadError(raw.path, f"pose topic {pose.topic!r} has fewer than 2 distinct stamps")
    pw, pb = tmap.frames_of("pose")
    pos_src, quat_src = _pose_fields(pose, ip)
    pos_src = world_to_ned(pos_src, pw)
    qn = np.linalg.norm(quat_src, axis=1)
    bad = np.flatnonzero(~np.isfinite(qn) | (np.abs(qn - 1.0) > 1e-3))
    if bad.size:
        raise LogReadError(
            raw.path,
            f"topic {pose.topic!r}: quaternion at message {int(ip[bad[0]])} "
            f"is not unit length (|q| = {qn[bad[0]]:.6g})",
        )
    q_src = by_rows(lambda q, m: quat_to_ned_frd(q / m[:, None], pw, pb), quat_src, qn)

    if st.rate is not None:
        if not (st.rate > 0 and math.isfinite(st.rate)):
            raise LogReadError(raw.path, f"align rate must be positive, got {st.rate}")
        t = np.arange(tp[0], tp[-1] + 0.5 / st.rate, 1.0 / st.rate)
        t = t[t <= tp[-1]]
    else:
        t = tp.copy()
    keep = np.ones(t.shape[0], dtype=bool)
    m_pose, thr = gap_mask(tp, t, st.max_gap)
    keep &= m_pose
    al.report["sources"]["pose"]["gap_threshold_s"] = thr

    span = tp[-1] - tp[0]

    def optional(role: str) -> tuple[Series, NDArray[np.float64], NDArray[np.int64]] | None:
        nonlocal keep
        if role not in tmap.topics:
            return None
        s = al.series(role)
        ts, idx = al.clean(role, s)
        if ts.shape[0] < 2:
            al.report["warnings"].append(f"{s.topic}: fewer than 2 samples, not used")
            return None
        cover = (min(ts[-1], tp[-1]) - max(ts[0], tp[0])) / span if span > 0 else 0.0
        if cover < st.min_coverage:
            al.report["warnings"].append(
                f"{s.topic} ({role}) covers {100 * max(cover, 0):.0f} % of the pose span; not used"
            )
            del al.report["sources"][role]
            return None
        m, thr_r = gap_mask(ts, t, st.max_gap)
        al.report["sources"][role]["gap_threshold_s"] = thr_r
        keep &= m
        return s, ts, idx

    cols: dict[str, NDArray[np.float64]] = {}
    cols["p"] = interp_linear(tp, pos_src, t)
    q_t = slerp(tp, q_src, t)
    cols["q"] = q_t
    derived: list[str] = []
    del pose, pos_src, quat_src, q_src, qn
    release("pose")

    def velocity(vel: tuple[Series, NDArray[np.float64], NDArray[np.int64]]) -> None:
        s, ts, idx = vel
        vw, vb = tmap.frames_of("velocity")
        v_src, default_frame = _velocity_fields(s, idx)
        frame = tmap.velocity_frame or default_frame
        if frame == "body":
            if s.msgtype == "nav_msgs/msg/Odometry":
                q_own = _quat(s, "pose.pose.orientation", idx)
                v_world = by_rows(
                    lambda q, v: _rotate(quat_to_ned_frd(q, vw, vb), body_to_frd(v, vb)),
                    q_own,
                    v_src,
                )
                cols["v"] = interp_linear(ts, v_world, t)
            else:
                vb_t = interp_linear(ts, body_to_frd(v_src, vb), t)
                cols["v"] = by_rows(_rotate, q_t, vb_t)
        else:
            cols["v"] = interp_linear(ts, world_to_ned(v_src, vw), t)
        al.report["sources"]["velocity"]["frame"] = frame

    def imu(src: tuple[Series, NDArray[np.float64], NDArray[np.int64]]) -> None:
        s, ts, idx = src
        _, ib = tmap.frames_of("imu")
        cols["omega"] = interp_linear(ts, body_to_frd(_vec(s, "angular_velocity", idx), ib), t)
        cols["acc"] = interp_linear(ts, body_to_frd(_vec(s, "linear_acceleration", idx), ib), t)

    def thrust(src: tuple[Series, NDArray[np.float64], NDArray[np.int64]]) -> None:
        s, ts, idx = src
        _, tb = tmap.frames_of("thrust")
        cols["thrust_src"] = interp_linear(ts, _thrust_field(s, tb)[idx], t)

    def setpoint(src: tuple[Series, NDArray[np.float64], NDArray[np.int64]]) -> None:
        s, ts, idx = src
        sw, sb = tmap.frames_of("setpoint")
        if s.msgtype == "trajectory_msgs/msg/MultiDOFJointTrajectory":
            base = "points[0]"
            cols["p_d"] = interp_linear(
                ts, world_to_ned(_vec(s, f"{base}.transforms[0].translation", idx), sw), t
            )
            if f"{base}.velocities[0].linear.x" in s.fields:
                cols["v_d"] = interp_linear(
                    ts, world_to_ned(_vec(s, f"{base}.velocities[0].linear", idx), sw), t
                )
            if f"{base}.accelerations[0].linear.x" in s.fields:
                cols["a_d"] = interp_linear(
                    ts, world_to_ned(_vec(s, f"{base}.accelerations[0].linear", idx), sw), t
                )
            qd = _quat(s, f"{base}.transforms[0].rotation", idx)
        elif s.msgtype == "geometry_msgs/msg/PoseStamped":
            cols["p_d"] = interp_linear(ts, world_to_ned(_vec(s, "pose.position", idx), sw), t)
            qd = _quat(s, "pose.orientation", idx)
        else:
            raise LogReadError(
                s.topic,
                f"setpoint topic has type {s.msgtype}; expected "
                "MultiDOFJointTrajectory or PoseStamped",
            )
        qdn = np.linalg.norm(qd, axis=1)
        if np.all(qdn > 0.5):
            cols["yaw_d"] = np.unwrap(
                _yaw_ned(slerp(ts, quat_to_ned_frd(qd / qdn[:, None], sw, sb), t))
            )

    def rotor_speeds(src: tuple[Series, NDArray[np.float64], NDArray[np.int64]]) -> None:
        s, ts, idx = src
        names = _indexed(s, "velocity") or _indexed(s, "angular_velocities")
        if names:
            cols["rotors"] = np.stack(
                [interp_linear(ts, s.field(n)[idx], t) for n in names], axis=1
            )

    def wind(src: tuple[Series, NDArray[np.float64], NDArray[np.int64]]) -> None:
        s, ts, idx = src
        ww, _ = tmap.frames_of("wind")
        cols["wind"] = interp_linear(ts, world_to_ned(_vec(s, "vector", idx), ww), t)

    steps = (
        ("velocity", velocity),
        ("imu", imu),
        ("thrust", thrust),
        ("setpoint", setpoint),
        ("rotor_speeds", rotor_speeds),
        ("wind", wind),
    )
    for role, step in steps:
        found = optional(role)
        if found is not None:
            step(found)
        del found
        if role in tmap.topics:
            release(role)

    n_dropped = int(np.count_nonzero(~keep))
    if n_dropped:
        al.report["warnings"].append(
            f"{n_dropped} of {t.shape[0]} time-base samples dropped: outside a source's span or "
            "inside a gap longer than its threshold"
        )
    if np.count_nonzero(keep) < 2:
        raise LogReadError(raw.path, "the sources have fewer than 2 common samples after alignment")
    t = t[keep]
    for k in list(cols):
        cols[k] = cols[k][keep]
    if "v" not in cols:
        cols["v"] = derive_velocity(t, cols["p"], st.velocity_window)
        derived += ["v_x", "v_y", "v_z"]
        al.report["warnings"].append(
            f"no velocity source: velocity derived from position (gradient, {st.velocity_window} s "
            "moving average)"
        )
    if "p_d" in cols and "v_d" not in cols:
        cols["v_d"] = derive_velocity(t, cols["p_d"], st.velocity_window)
        derived += ["v_d_x", "v_d_y", "v_d_z"]
    if "v_d" in cols and "a_d" not in cols:
        cols["a_d"] = derive_velocity(t, cols["v_d"], st.velocity_window)
        derived += ["a_d_x", "a_d_y", "a_d_z"]

    out: dict[str, NDArray[np.float64]] = {"t": t - t[0]}
    for key in ("p", "v"):
        for j, a in enumerate(_XYZ):
            out[f"{key}_{a}"] = cols[key][:, j]
    for j, a in enumerate(_WXYZ):
        out[f"q_{a}"] = cols["q"][:, j]
    for key in ("omega", "acc", "p_d", "v_d", "a_d", "wind"):
        if key in cols:
            for j, a in enumerate(_XYZ):
                out[f"{key}_{a}"] = cols[key][:, j]
    if "yaw_d" in cols:
        out["yaw_d"] = cols["yaw_d"]
    if "rotors" in cols:
        for j in range(cols["rotors"].shape[1]):
            out[f"rotor_speed_{j + 1}"] = cols["rotors"][:, j]
    if "thrust_src" in cols:
        out.update(
            thrust_columns(
                cols["thrust_src"],
                tmap.thrust_units,
                mass,
                raw.path,
                tmap.topics["thrust"],
                out,
                al.report,
            )
        )
    t_shift = float(t[0])
    meta = LogMeta(
        vehicle=tmap.vehicle_name,
        mass=mass,
        start_time_ns=int(al.t0 + round(t_shift * 1e9)),
        derived=derived,
        extra={
            "source": raw.path,
            "format": raw.format,
            "profile": tmap.profile,
            "profile_reason": tmap.reason,
            "topic_map": tmap.to_dict(),
            "alignment": {"settings": st.to_dict(), **al.report},
            "reader_warnings": list(raw.warnings),
        },
    )
    return FlightLog(out, meta, source=raw.path)
