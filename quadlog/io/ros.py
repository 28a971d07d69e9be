"""The project's own ROS writers (ROS 2 MCAP, ROS 1 bag) and their readers.

A FlightLog (NED world, FRD body) is written as standard ROS messages in ENU world / FLU body
(REP-103), converted with the functions of :mod:`quadlog.conventions`. Every topic is stamped
``header.stamp = meta.start_time_ns + round(t * 1e9)``, and in MCAP ``log_time = publish_time``
equal that stamp. One message per sample on each of these topics (written only if the log has
the columns; frames in brackets):

=====================================  ==========================================  ============
topic                                  type                                        columns
=====================================  ==========================================  ============
``/quadlog/pose``                      geometry_msgs/PoseStamped [map]             p, q
``/quadlog/velocity``                  geometry_msgs/TwistStamped [map]            v, omega (1)
``/quadlog/imu``                       sensor_msgs/Imu [base_link]                 q, omega, acc
``/quadlog/thrust``                    geometry_msgs/WrenchStamped [base_link]     thrust (2)
``/quadlog/rotor_speeds``              sensor_msgs/JointState                      rotor_speed_i
``/quadlog/setpoint``                  trajectory_msgs/MultiDOFJointTrajectory     p_d v_d a_d
                                                                                   yaw_d
``/quadlog/wind_truth``                geometry_msgs/Vector3Stamped [map]          wind
``/quadlog/ground_truth/pose``         geometry_msgs/PoseStamped [map]             p_true q_true
``/quadlog/ground_truth/velocity``     geometry_msgs/TwistStamped [map]            v_true
``/quadlog/desired_force``             geometry_msgs/Vector3Stamped [map]          f_des (N)
``/quadlog/estimate/wind``             geometry_msgs/Vector3Stamped [map]          v_w_hat
``/quadlog/estimate/disturbance``      geometry_msgs/Vector3Stamped [map]          dist_hat (N)
``/quadlog/estimate/drag``             geometry_msgs/Vector3Stamped (3)            d_hat_1..3
``/quadlog/estimate/observer_state``   geometry_msgs/Vector3Stamped [ned_raw] (4)  obs_1..3
``/quadlog/extra``                     std_msgs/Float64MultiArray (5)              the rest
=====================================  ==========================================  ============

(1) ``twist.angular`` is the body rate in FLU (zero when the log has no omega).
(2) ``force = (0, 0, thrust)`` in FLU: the collective thrust acts along +z FLU = -b3 FRD.
(3) frame_id ``drag_coefficients``: the body-axis coefficients d1, d2, d3 (1/s), not converted.
(4) the observer's internal state, in NED as computed, not converted.
(5) every remaining column, unconverted (NED/FRD, SI), names in ``layout.dim[0].label``
    (comma-joined).

Metadata. MCAP: a metadata record ``quadlog`` holding every LogMeta field JSON-encoded under its
own key, plus ``frames``, ``software``, ``columns`` (JSON list of the FlightLog columns) and
``format``; a record ``scenario`` with ``toml`` when ``meta.extra['scenario_toml']`` exists; and
the full NED FlightLog as the attachment ``flightlog.parquet``, from which
:func:`read_quadlog_ros` restores the log exactly. ROS 1 bags have no metadata records: the
LogMeta JSON is one ``std_msgs/String`` on ``/quadlog/metadata`` and the column list (JSON) one
on ``/quadlog/columns``, both at the first stamp; reading a bag rebuilds the log from topics.
"""

from __future__ import annotations

import dataclasses
import json
import os
import struct
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from quadlog._version import software_version
from quadlog.conventions import (
    NS_PER_S,
    enu_to_ned,
    flu_to_frd,
    frd_to_flu,
    ned_to_enu,
    quat_enu_flu_to_ned_frd,
    quat_ned_frd_to_enu_flu,
)
from quadlog.errors import MetadataError, OutputError, QuadlogError
from quadlog.io.atomic import atomic_output, check_output_path
from quadlog.io.errors import LogReadError
from quadlog.io.tabular import (
    build_flightlog,
    check_input_file,
    flightlog_from_parquet_bytes,
    meta_from_json,
    parquet_bytes,
)
from quadlog.model.flightlog import REQUIRED_COLUMNS, FlightLog, LogMeta

__all__ = [
    "ATTACHMENT_MEDIA_TYPE",
    "ATTACHMENT_NAME",
    "FRAMES",
    "TOPIC_COLUMNS",
    "TOPIC_EXTRA",
    "TOPIC_META",
    "TOPIC_POSE",
    "flightlog_from_ros_topics",
    "read_quadlog_ros",
    "write_bag",
    "write_mcap",
]

MCAP_MAGIC = b"\x89MCAP0\r\n"
BAG_MAGIC = b"#ROSBAG V2.0"

FRAMES = "ENU/FLU (REP-103)"
FORMAT = "quadlog-ros/1"
ATTACHMENT_NAME = "flightlog.parquet"
ATTACHMENT_MEDIA_TYPE = "application/vnd.apache.parquet"
META_RECORD = "quadlog"
SCENARIO_RECORD = "scenario"

TOPIC_POSE = "/quadlog/pose"
TOPIC_VELOCITY = "/quadlog/velocity"
TOPIC_IMU = "/quadlog/imu"
TOPIC_THRUST = "/quadlog/thrust"
TOPIC_ROTORS = "/quadlog/rotor_speeds"
TOPIC_SETPOINT = "/quadlog/setpoint"
TOPIC_EXTRA = "/quadlog/extra"
TOPIC_META = "/quadlog/metadata"
TOPIC_COLUMNS = "/quadlog/columns"

FRAME_WORLD = "map"
FRAME_BODY = "base_link"

_XYZ = ("x", "y", "z")
_WXYZ = ("w", "x", "y", "z")


def _cols(prefix: str, suffixes: Sequence[str] = _XYZ) -> tuple[str, ...]:
    return tuple(f"{prefix}_{s}" for s in suffixes)


# -- the topic table (used by writer and reader alike) ----------------------------------------
@dataclass(frozen=True)
class _PoseTopic:
    topic: str
    position: tuple[str, ...]
    orientation: tuple[str, ...]


@dataclass(frozen=True)
class _TwistTopic:
    topic: str
    linear: tuple[str, ...]
    angular: tuple[str, ...] | None  # body rates (FRD columns, written FLU), optional


@dataclass(frozen=True)
class _Vec3Topic:
    topic: str
    columns: tuple[str, ...]
    frame_id: str
    world: bool  # True: NED <-> ENU conversion; False: values written as they are


_POSE_TOPICS = (
    _PoseTopic(TOPIC_POSE, _cols("p"), _cols("q", _WXYZ)),
    _PoseTopic("/quadlog/ground_truth/pose", _cols("p_true"), _cols("q_true", _WXYZ)),
)
_TWIST_TOPICS = (
    _TwistTopic(TOPIC_VELOCITY, _cols("v"), _cols("omega")),
    _TwistTopic("/quadlog/ground_truth/velocity", _cols("v_true"), _cols("omega_true")),
)
_VEC3_TOPICS = (
    _Vec3Topic("/quadlog/wind_truth", _cols("wind"), FRAME_WORLD, world=True),
    _Vec3Topic("/quadlog/desired_force", _cols("f_des"), FRAME_WORLD, world=True),
    _Vec3Topic("/quadlog/estimate/wind", _cols("v_w_hat"), FRAME_WORLD, world=True),
    _Vec3Topic("/quadlog/estimate/disturbance", _cols("dist_hat"), FRAME_WORLD, world=True),
    _Vec3Topic("/quadlog/estimate/drag", _cols("d_hat", "123"), "drag_coefficients", world=False),
    _Vec3Topic("/quadlog/estimate/observer_state", _cols("obs", "123"), "ned_raw", world=False),
)
_IMU = (_cols("omega"), _cols("acc"))
_SETPOINT = (_cols("p_d"), _cols("v_d"), _cols("a_d"))

_MSGTYPES: dict[str, str] = {
    **{t.topic: "geometry_msgs/msg/PoseStamped" for t in _POSE_TOPICS},
    **{t.topic: "geometry_msgs/msg/TwistStamped" for t in _TWIST_TOPICS},
    **{t.topic: "geometry_msgs/msg/Vector3Stamped" for t in _VEC3_TOPICS},
    TOPIC_IMU: "sensor_msgs/msg/Imu",
    TOPIC_THRUST: "geometry_msgs/msg/WrenchStamped",
    TOPIC_ROTORS: "sensor_msgs/msg/JointState",
    TOPIC_SETPOINT: "trajectory_msgs/msg/MultiDOFJointTrajectory",
    TOPIC_EXTRA: "std_msgs/msg/Float64MultiArray",
    TOPIC_META: "std_msgs/msg/String",
    TOPIC_COLUMNS: "std_msgs/msg/String",
}


def _rotor_columns(names: Sequence[str]) -> list[str]:
    out: list[str] = []
    have = set(names)
    while f"rotor_speed_{len(out) + 1}" in have:
        out.append(f"rotor_speed_{len(out) + 1}")
    return out


def _yaw_quat_ned(yaw: NDArray[np.float64]) -> NDArray[np.float64]:
    """Yaw-only attitude (rotation about NED z), scalar first."""
    half = 0.5 * yaw
    zero = np.zeros_like(yaw)
    return np.stack([np.cos(half), zero, zero, np.sin(half)], axis=-1)


def _quat_yaw(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Yaw (ZYX Euler, radians in (-pi, pi]) of scalar-first quaternions."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out: NDArray[np.float64] = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return out


# -- message construction ---------------------------------------------------------------------
class Messages:
    """Message classes of one typestore and its serialiser, ROS 1 or ROS 2."""

    def __init__(self, ros1: bool) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.ros1 = ros1
        self.store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        types = self.store.types
        self.Header = types["std_msgs/msg/Header"]
        self.Time = types["builtin_interfaces/msg/Time"]
        self.Duration = types["builtin_interfaces/msg/Duration"]
        self.Point = types["geometry_msgs/msg/Point"]
        self.Quaternion = types["geometry_msgs/msg/Quaternion"]
        self.Pose = types["geometry_msgs/msg/Pose"]
        self.PoseStamped = types["geometry_msgs/msg/PoseStamped"]
        self.Vector3 = types["geometry_msgs/msg/Vector3"]
        self.Vector3Stamped = types["geometry_msgs/msg/Vector3Stamped"]
        self.Twist = types["geometry_msgs/msg/Twist"]
        self.TwistStamped = types["geometry_msgs/msg/TwistStamped"]
        self.Wrench = types["geometry_msgs/msg/Wrench"]
        self.WrenchStamped = types["geometry_msgs/msg/WrenchStamped"]
        self.Transform = types["geometry_msgs/msg/Transform"]
        self.Imu = types["sensor_msgs/msg/Imu"]
        self.JointState = types["sensor_msgs/msg/JointState"]
        self.MultiDOFJointTrajectory = types["trajectory_msgs/msg/MultiDOFJointTrajectory"]
        self.MultiDOFJointTrajectoryPoint = types[
            "trajectory_msgs/msg/MultiDOFJointTrajectoryPoint"
        ]
        self.Float64MultiArray = types["std_msgs/msg/Float64MultiArray"]
        self.MultiArrayLayout = types["std_msgs/msg/MultiArrayLayout"]
        self.MultiArrayDimension = types["std_msgs/msg/MultiArrayDimension"]
        self.String = types["std_msgs/msg/String"]
        self._serialize: Callable[[object, str], memoryview] = (
            self.store.serialize_ros1 if ros1 else self.store.serialize_cdr
        )
        self._deserialize: Callable[[bytes | memoryview, str], Any] = (
            self.store.deserialize_ros1 if ros1 else self.store.deserialize_cdr
        )

    def serialize(self, msg: object, msgtype: str) -> bytes:
        return bytes(self._serialize(msg, msgtype))

    def deserialize(self, data: bytes | memoryview, msgtype: str) -> Any:
        return self._deserialize(data, msgtype)

    def header(self, seq: int, stamp_ns: int, frame_id: str) -> Any:
        stamp = self.Time(sec=stamp_ns // NS_PER_S, nanosec=stamp_ns % NS_PER_S)
        if self.ros1:
            return self.Header(seq=seq, stamp=stamp, frame_id=frame_id)
        return self.Header(stamp=stamp, frame_id=frame_id)

    def vec3(self, v: Sequence[float]) -> Any:
        return self.Vector3(x=v[0], y=v[1], z=v[2])

    def quat(self, q: Sequence[float]) -> Any:
        """A geometry_msgs Quaternion from scalar-first ``(w, x, y, z)``."""
        return self.Quaternion(x=q[1], y=q[2], z=q[3], w=q[0])


@dataclass
class _TopicData:
    """One per-sample topic: per-message float64 field values and how to build a message.

    ``build(header, row)`` makes the message of one sample from its ``header`` (None for
    headerless types) and its row of ``values`` (plain floats).
    """

    topic: str
    frame_id: str | None
    values: NDArray[np.float64]
    build: Callable[[Any, list[float]], Any]

    @property
    def msgtype(self) -> str:
        return _MSGTYPES[self.topic]


# Distinctive probe values used to find where each field lands in a serialised message.
_SEC_PROBE = 0x3A5B7C1D
_NSEC_PROBE = 0x2F1E0D0C
_SEQ_PROBE = 0x1D2C3B4A


def _float_probe(k: int) -> float:
    return 98765.4321 + 1.0009765625 * k


def _offset(template: bytes, pattern: bytes) -> int | None:
    return template.find(pattern) if template.count(pattern) == 1 else None


def _serialize_topic(m: Messages, td: _TopicData, stamps: NDArray[np.int64]) -> list[bytes]:
    """Serialised messages of one topic, one per sample.

    Every quadlog topic has a fixed layout (constant strings and array lengths), so one
    message is serialised by the typestore with probe values, the byte offset of each field is
    located, and all samples are filled in with numpy. Samples 0, n/2 and n-1 are then
    serialised by the typestore and compared byte for byte; on any difference (or if a probe
    is not found exactly once) every message is serialised by the typestore instead.
    """
    n = len(stamps)
    msgtype = td.msgtype
    stamp_list = stamps.tolist()

    def one(i: int) -> bytes:
        hdr = None if td.frame_id is None else m.header(i, stamp_list[i], td.frame_id)
        return m.serialize(td.build(hdr, td.values[i].tolist()), msgtype)

    fast = _serialize_fast(m, td, stamps)
    if fast is not None and all(fast[i] == one(i) for i in sorted({0, n // 2, n - 1})):
        return fast
    return [one(i) for i in range(n)]  # pragma: no cover - fallback for unexpected layouts


def _serialize_fast(m: Messages, td: _TopicData, stamps: NDArray[np.int64]) -> list[bytes] | None:
    n, k = td.values.shape
    probes = [_float_probe(j) for j in range(k)]
    hdr = None
    if td.frame_id is not None:
        hdr = m.header(_SEQ_PROBE, _SEC_PROBE * NS_PER_S + _NSEC_PROBE, td.frame_id)
    template = m.serialize(td.build(hdr, probes), td.msgtype)
    fields: list[tuple[int, NDArray[Any]]] = []
    for j, probe in enumerate(probes):
        off = _offset(template, struct.pack("<d", probe))
        if off is None:
            return None
        fields.append((off, td.values[:, j].astype("<f8")))
    if td.frame_id is not None:
        ints = [
            (_SEC_PROBE, "<i4" if not m.ros1 else "<u4", stamps // NS_PER_S),
            (_NSEC_PROBE, "<u4", stamps % NS_PER_S),
        ]
        if m.ros1:
            ints.append((_SEQ_PROBE, "<u4", np.arange(n)))
        for probe_int, dtype, arr in ints:
            off = _offset(template, struct.pack("<I", probe_int))
            if off is None:
                return None
            fields.append((off, arr.astype(dtype)))
    buf = np.tile(np.frombuffer(template, dtype=np.uint8), (n, 1))
    for off, arr in fields:
        size = arr.dtype.itemsize
        buf[:, off : off + size] = arr.view(np.uint8).reshape(n, size)
    return [row.tobytes() for row in buf]


def _stack(log: FlightLog, names: Sequence[str]) -> NDArray[np.float64]:
    return np.stack([log[c] for c in names], axis=1)


def _has(log: FlightLog, names: Sequence[str] | None) -> bool:
    return names is not None and all(c in log for c in names)


def _topics_of(log: FlightLog, m: Messages) -> list[_TopicData]:
    """The per-sample topics ``log`` has columns for, with values already in ENU/FLU."""
    n = len(log)
    out: list[_TopicData] = []
    used: set[str] = {"t"}
    zero = m.vec3((0.0, 0.0, 0.0))

    def pose(h: Any, r: list[float]) -> Any:
        position = m.Point(x=r[0], y=r[1], z=r[2])
        return m.PoseStamped(header=h, pose=m.Pose(position=position, orientation=m.quat(r[3:])))

    for pt in _POSE_TOPICS:
        if _has(log, pt.position) and _has(log, pt.orientation):
            pos = ned_to_enu(_stack(log, pt.position))
            quat = quat_ned_frd_to_enu_flu(_stack(log, pt.orientation))
            out.append(_TopicData(pt.topic, FRAME_WORLD, np.hstack([pos, quat]), pose))
            used.update(pt.position + pt.orientation)

    def twist(h: Any, r: list[float]) -> Any:
        return m.TwistStamped(header=h, twist=m.Twist(linear=m.vec3(r), angular=m.vec3(r[3:])))

    for tt in _TWIST_TOPICS:
        if _has(log, tt.linear):
            ang = np.zeros((n, 3))
            if tt.angular is not None and _has(log, tt.angular):
                ang = frd_to_flu(_stack(log, tt.angular))
                used.update(tt.angular)
            lin = ned_to_enu(_stack(log, tt.linear))
            out.append(_TopicData(tt.topic, FRAME_WORLD, np.hstack([lin, ang]), twist))
            used.update(tt.linear)

    cov = np.zeros(9, dtype=np.float64)

    def imu(h: Any, r: list[float]) -> Any:
        return m.Imu(
            header=h,
            orientation=m.quat(r),
            orientation_covariance=cov,
            angular_velocity=m.vec3(r[4:]),
            angular_velocity_covariance=cov,
            linear_acceleration=m.vec3(r[7:]),
            linear_acceleration_covariance=cov,
        )

    omega_c, acc_c = _IMU
    if _has(log, omega_c) and _has(log, acc_c):
        quat = quat_ned_frd_to_enu_flu(_stack(log, _cols("q", _WXYZ)))
        gyro = frd_to_flu(_stack(log, omega_c))
        accel = frd_to_flu(_stack(log, acc_c))
        out.append(_TopicData(TOPIC_IMU, FRAME_BODY, np.hstack([quat, gyro, accel]), imu))
        used.update(omega_c + acc_c)

    def wrench(h: Any, r: list[float]) -> Any:
        force = m.Vector3(x=0.0, y=0.0, z=r[0])  # +z FLU = -b3 FRD
        return m.WrenchStamped(header=h, wrench=m.Wrench(force=force, torque=zero))

    if "thrust" in log:
        out.append(_TopicData(TOPIC_THRUST, FRAME_BODY, _stack(log, ["thrust"]), wrench))
        used.add("thrust")

    rotors = _rotor_columns(log.columns)
    names = [f"rotor_{i + 1}" for i in range(len(rotors))]
    empty = np.zeros(0, dtype=np.float64)

    def joints(h: Any, r: list[float]) -> Any:
        speed = np.array(r, dtype=np.float64)
        return m.JointState(header=h, name=names, position=empty, velocity=speed, effort=empty)

    if rotors:
        out.append(_TopicData(TOPIC_ROTORS, FRAME_BODY, _stack(log, rotors), joints))
        used.update(rotors)

    dt0 = m.Duration(sec=0, nanosec=0)

    def setpoint(h: Any, r: list[float]) -> Any:
        point = m.MultiDOFJointTrajectoryPoint(
            transforms=[m.Transform(translation=m.vec3(r), rotation=m.quat(r[3:]))],
            velocities=[m.Twist(linear=m.vec3(r[7:]), angular=zero)],
            accelerations=[m.Twist(linear=m.vec3(r[10:]), angular=zero)],
            time_from_start=dt0,
        )
        return m.MultiDOFJointTrajectory(header=h, joint_names=[FRAME_BODY], points=[point])

    pd_c, vd_c, ad_c = _SETPOINT
    if _has(log, pd_c) and _has(log, vd_c) and _has(log, ad_c):
        yaw = log["yaw_d"] if "yaw_d" in log else np.zeros(n)
        vals = np.hstack(
            [
                ned_to_enu(_stack(log, pd_c)),
                quat_ned_frd_to_enu_flu(_yaw_quat_ned(yaw)),
                ned_to_enu(_stack(log, vd_c)),
                ned_to_enu(_stack(log, ad_c)),
            ]
        )
        out.append(_TopicData(TOPIC_SETPOINT, FRAME_WORLD, vals, setpoint))
        used.update(pd_c + vd_c + ad_c)
        if "yaw_d" in log:
            used.add("yaw_d")

    def vector(h: Any, r: list[float]) -> Any:
        return m.Vector3Stamped(header=h, vector=m.vec3(r))

    for vt in _VEC3_TOPICS:
        if _has(log, vt.columns):
            vals = _stack(log, vt.columns)
            vals = ned_to_enu(vals) if vt.world else vals
            out.append(_TopicData(vt.topic, vt.frame_id, vals, vector))
            used.update(vt.columns)

    rest = [c for c in log.columns if c not in used]
    label = ",".join(rest)
    dim = [m.MultiArrayDimension(label=label, size=len(rest), stride=len(rest))]
    layout = m.MultiArrayLayout(dim=dim, data_offset=0)

    def extra(h: Any, r: list[float]) -> Any:
        return m.Float64MultiArray(layout=layout, data=np.array(r, dtype=np.float64))

    if rest:
        out.append(_TopicData(TOPIC_EXTRA, None, _stack(log, rest), extra))
    return out


@dataclass
class _Planned:
    topic: str
    msgtype: str
    data: list[bytes]


def _plan(log: FlightLog, m: Messages, stamps: NDArray[np.int64]) -> list[_Planned]:
    """Serialise every per-sample topic the log has columns for."""
    return [
        _Planned(td.topic, td.msgtype, _serialize_topic(m, td, stamps)) for td in _topics_of(log, m)
    ]


def _stamps(log: FlightLog, path: str | os.PathLike[str]) -> NDArray[np.int64]:
    start = int(log.meta.start_time_ns)
    t_ns = np.rint(log.t * 1e9)
    if start + t_ns[0] < 0:
        raise OutputError(str(path), "time stamps before 1970 (start_time_ns + t < 0)")
    if start + t_ns[-1] >= 2**31 * NS_PER_S:
        raise OutputError(str(path), "time stamps beyond 2038 do not fit a ROS time")
    stamps = start + t_ns.astype(np.int64)
    if np.any(np.diff(stamps) <= 0):
        raise OutputError(str(path), "samples closer than 1 ns cannot be stamped apart")
    return stamps


def _meta_record(log: FlightLog) -> dict[str, str]:
    record = {
        f.name: json.dumps(getattr(log.meta, f.name), sort_keys=True, allow_nan=False)
        for f in dataclasses.fields(LogMeta)
    }
    record["frames"] = FRAMES
    record["software"] = f"quadlog {software_version()}"
    record["columns"] = json.dumps(log.columns)
    record["format"] = FORMAT
    return record


# -- writers ----------------------------------------------------------------------------------
def write_mcap(log: FlightLog, path: str | os.PathLike[str]) -> None:
    """Write ``log`` as a ROS 2 MCAP file (profile ``ros2``, ``ros2msg`` schemas, CDR messages).

    Chunked and zstd-compressed; written atomically (nothing is left at ``path`` on failure).
    See the module docstring for topics, frames, metadata and the ``flightlog.parquet``
    attachment that keeps the exact NED table.
    """
    from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

    check_output_path(path)
    m = Messages(ros1=False)
    stamps = _stamps(log, path)
    planned = _plan(log, m, stamps)
    attachment = parquet_bytes(log)
    first = int(stamps[0])
    with atomic_output(path) as tmp, tmp.open("wb") as fh:
        # mcap's Writer only opens a path when given a ``str``; hand it the open file instead.
        writer = Writer(fh, chunk_size=1 << 20, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library=f"quadlog {software_version()}; {LIBRARY_IDENTIFIER}")
        schema_ids: dict[str, int] = {}
        channels: list[tuple[int, list[bytes]]] = []
        for plan in planned:
            if plan.msgtype not in schema_ids:
                text = m.store.generate_msgdef(plan.msgtype, ros_version=2)[0]
                schema_ids[plan.msgtype] = writer.register_schema(
                    name=plan.msgtype, encoding="ros2msg", data=text.encode()
                )
            cid = writer.register_channel(
                topic=plan.topic, message_encoding="cdr", schema_id=schema_ids[plan.msgtype]
            )
            channels.append((cid, plan.data))
        writer.add_metadata(META_RECORD, _meta_record(log))
        toml = log.meta.extra.get("scenario_toml")
        if isinstance(toml, str):
            writer.add_metadata(SCENARIO_RECORD, {"toml": toml})
        add = writer.add_message
        for i, stamp in enumerate(stamps.tolist()):
            for cid, data in channels:
                add(channel_id=cid, log_time=stamp, data=data[i], publish_time=stamp, sequence=i)
        writer.add_attachment(
            create_time=0,
            log_time=first,
            name=ATTACHMENT_NAME,
            media_type=ATTACHMENT_MEDIA_TYPE,
            data=attachment,
        )
        writer.finish()  # type: ignore[no-untyped-call]


def write_bag(log: FlightLog, path: str | os.PathLike[str]) -> None:
    """Write ``log`` as a ROS 1 bag (v2.0, lz4 chunks) with the same topics as :func:`write_mcap`.

    ROS 1 type names (``geometry_msgs/PoseStamped``, ...). The LogMeta JSON is a single
    ``std_msgs/String`` on ``/quadlog/metadata`` and the column list one on
    ``/quadlog/columns``, both at the first stamp. Written atomically.
    """
    from rosbags.rosbag1 import Writer

    check_output_path(path)
    m = Messages(ros1=True)
    stamps = _stamps(log, path)
    planned = _plan(log, m, stamps)
    first = int(stamps[0])
    singles = [
        (TOPIC_META, m.serialize(m.String(data=log.meta.to_json()), "std_msgs/msg/String")),
        (TOPIC_COLUMNS, m.serialize(m.String(data=json.dumps(log.columns)), "std_msgs/msg/String")),
    ]
    with atomic_output(path) as tmp:
        writer = Writer(tmp)
        writer.set_compression(Writer.CompressionFormat.LZ4)
        with writer:
            for topic, payload in singles:
                conn = writer.add_connection(
                    topic, "std_msgs/msg/String", typestore=m.store, latching=1
                )
                writer.write(conn, first, payload)
            conns = [
                (writer.add_connection(p.topic, p.msgtype, typestore=m.store), p.data)
                for p in planned
            ]
            write = writer.write
            for i, stamp in enumerate(stamps.tolist()):
                for conn, data in conns:
                    write(conn, stamp, data[i])


# -- reading ----------------------------------------------------------------------------------
@dataclass
class _RosContents:
    """What a reader found: messages per topic (stamp, decoded message) and metadata."""

    topics: dict[str, list[tuple[int, Any]]]
    meta: LogMeta | None
    columns: list[str] | None
    attachment: bytes | None


def first_line(err: BaseException) -> str:
    """The first line of an exception's message (its type name when the message is empty)."""
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


def check_mcap_complete(path: Path) -> None:
    size = path.stat().st_size
    with path.open("rb") as fh:
        if size < 2 * len(MCAP_MAGIC) + 9:
            raise LogReadError(str(path), "truncated MCAP file (shorter than header + footer)")
        fh.seek(-len(MCAP_MAGIC), os.SEEK_END)
        if fh.read() != MCAP_MAGIC:
            raise LogReadError(str(path), "truncated MCAP file (no closing magic; unfinished?)")


def meta_from_record(record: dict[str, str], source: str) -> LogMeta:
    names = {f.name for f in dataclasses.fields(LogMeta)}
    data: dict[str, Any] = {}
    for key in names & set(record):
        try:
            data[key] = json.loads(record[key])
        except (ValueError, RecursionError) as err:
            msg = f"metadata record 'quadlog' key {key!r} is not valid JSON"
            raise LogReadError(source, msg) from err
    try:
        return LogMeta.from_dict(data)
    except MetadataError as err:
        raise LogReadError(
            source, f"metadata record 'quadlog', key {err.key!r}: {err.reason}"
        ) from None


def columns_from_json(text: str, source: str) -> list[str]:
    try:
        cols = json.loads(text)
    except ValueError as err:
        raise LogReadError(source, "column list is not valid JSON") from err
    if not isinstance(cols, list) or not all(isinstance(c, str) for c in cols):
        raise LogReadError(source, "column list is not a JSON list of names")
    return cols


def _wrong_type(source: str, topic: str, got: str) -> LogReadError:
    return LogReadError(source, f"topic {topic!r} has type {got!r}, expected {_MSGTYPES[topic]!r}")


def _verified_attachment(fh: Any, reader: Any, source: str) -> bytes | None:
    """The data of the ``flightlog.parquet`` attachment once its CRC is checked, or None when
    the file has none (or no summary to find it by, or no CRC to check it with: the log is
    then rebuilt from its topics, never restored from bytes nobody vouched for).

    The ``mcap`` library skips attachment CRCs when reading (mcap 1.6
    ``records.Attachment.read``), so the record is read and checked here: the CRC covers
    everything in the record after its opcode and length, up to the CRC itself.
    """
    summary = reader.get_summary()
    if summary is None:
        return None
    size = os.fstat(fh.fileno()).st_size
    for idx in summary.attachment_indexes:
        if idx.name != ATTACHMENT_NAME:
            continue
        if idx.offset < 0 or idx.length < 9 + 32 or idx.offset + idx.length > size:
            raise LogReadError(
                source, f"attachment {ATTACHMENT_NAME!r}: index points outside the file"
            )
        fh.seek(idx.offset)
        rec = fh.read(idx.length)
        body = memoryview(rec)[9:]
        if rec[0] != 0x09 or int.from_bytes(rec[1:9], "little") != len(body):
            raise LogReadError(
                source, f"attachment {ATTACHMENT_NAME!r}: index points at another record"
            )
        stored = int.from_bytes(body[-4:], "little")
        if stored == 0:
            return None
        if zlib.crc32(body[:-4]) != stored:
            raise LogReadError(
                source,
                f"attachment {ATTACHMENT_NAME!r} fails its CRC check (the file is damaged)",
            )
        pos = 16  # log_time, create_time
        for _ in range(2):  # name, media type
            pos += 4 + int.from_bytes(body[pos : pos + 4], "little")
        n = int.from_bytes(body[pos : pos + 8], "little")
        if pos + 8 + n + 4 != len(body):
            raise LogReadError(source, f"attachment {ATTACHMENT_NAME!r}: its lengths do not add up")
        return bytes(body[pos + 8 : pos + 8 + n])
    return None


def _read_mcap(path: Path, with_messages: bool) -> _RosContents:
    from mcap.reader import make_reader

    source = str(path)
    check_mcap_complete(path)
    m = Messages(ros1=False)
    topics: dict[str, list[tuple[int, Any]]] = {}
    meta: LogMeta | None = None
    columns: list[str] | None = None
    attachment: bytes | None = None
    with path.open("rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        for record in reader.iter_metadata():
            if record.name == META_RECORD:
                meta = meta_from_record(dict(record.metadata), source)
                if "columns" in record.metadata:
                    columns = columns_from_json(record.metadata["columns"], source)
        attachment = _verified_attachment(fh, reader, source)
        if with_messages:
            wanted = set(_MSGTYPES)
            for schema, channel, message in reader.iter_messages(topics=sorted(wanted)):
                if schema is None or schema.name != _MSGTYPES[channel.topic]:
                    got = schema.name if schema is not None else "no schema"
                    raise _wrong_type(source, channel.topic, got)
                msg_obj = m.deserialize(message.data, schema.name)
                topics.setdefault(channel.topic, []).append((message.log_time, msg_obj))
    return _RosContents(topics, meta, columns, attachment)


def _read_bag(path: Path) -> _RosContents:
    from rosbags.rosbag1 import Reader

    source = str(path)
    m = Messages(ros1=True)
    topics: dict[str, list[tuple[int, Any]]] = {}
    with Reader(path) as reader:
        conns = [c for c in reader.connections if c.topic in _MSGTYPES]
        for conn in conns:
            if conn.msgtype != _MSGTYPES[conn.topic]:
                raise _wrong_type(source, conn.topic, conn.msgtype)
        if conns:
            for conn, stamp, raw in reader.messages(connections=conns):
                topics.setdefault(conn.topic, []).append((stamp, m.deserialize(raw, conn.msgtype)))
    meta = None
    columns = None
    if TOPIC_META in topics:
        meta = meta_from_json(topics.pop(TOPIC_META)[0][1].data, source, f"topic {TOPIC_META}")
    if TOPIC_COLUMNS in topics:
        columns = columns_from_json(topics.pop(TOPIC_COLUMNS)[0][1].data, source)
    return _RosContents(topics, meta, columns, None)


def _read_contents(path: str | os.PathLike[str], with_messages: bool = True) -> _RosContents:
    p = check_input_file(path)
    from quadlog.io.detect import detect_format

    kind = detect_format(p)
    if kind not in ("mcap", "ros1bag"):
        raise LogReadError(str(path), f"not an MCAP file or ROS 1 bag (the content is {kind})")
    try:
        if kind == "mcap":
            return _read_mcap(p, with_messages)
        return _read_bag(p)
    except QuadlogError:
        raise
    except Exception as err:  # a reader leaks nothing but LogReadError (lz4 raises RuntimeError)
        what = "MCAP file" if kind == "mcap" else "ROS 1 bag"
        raise LogReadError(str(path), f"corrupt or truncated {what} ({first_line(err)})") from err


def _v3(v: Any) -> tuple[float, float, float]:
    return (v.x, v.y, v.z)


def _q4(q: Any) -> tuple[float, float, float, float]:
    return (q.w, q.x, q.y, q.z)


def _header_stamp(msg: Any) -> int:
    return int(msg.header.stamp.sec) * NS_PER_S + int(msg.header.stamp.nanosec)


def _rebuild(contents: _RosContents, source: str) -> FlightLog:
    """Columns (NED/FRD) from decoded topics, aligned on the stamps of ``/quadlog/pose``."""
    topics = contents.topics
    if TOPIC_POSE not in topics:
        raise LogReadError(source, f"no messages on {TOPIC_POSE}; not a quadlog ROS log")
    pose_msgs = [msg for _, msg in topics[TOPIC_POSE]]
    stamps = np.array([_header_stamp(msg) for msg in pose_msgs], dtype=np.int64)
    meta = contents.meta if contents.meta is not None else LogMeta(start_time_ns=int(stamps[0]))
    cols: dict[str, NDArray[np.float64]] = {
        "t": (stamps - int(meta.start_time_ns)).astype(np.float64) / 1e9
    }

    def msgs_of(topic: str) -> list[Any] | None:
        entries = topics.get(topic)
        if entries is None:
            return None
        msgs = [msg for _, msg in entries]
        if hasattr(msgs[0], "header"):
            own = np.array([_header_stamp(msg) for msg in msgs], dtype=np.int64)
        else:  # Float64MultiArray has no header: use the record time
            own = np.array([stamp for stamp, _ in entries], dtype=np.int64)
        if own.shape != stamps.shape or not np.array_equal(own, stamps):
            n_own, n_pose = len(own), len(stamps)
            msg = f"topic {topic!r} is not stamped like {TOPIC_POSE} ({n_own} vs {n_pose} messages)"
            raise LogReadError(source, msg)
        return msgs

    def put(names: Sequence[str], values: NDArray[np.float64]) -> None:
        for j, name in enumerate(names):
            cols[name] = np.ascontiguousarray(values[:, j])

    for pt in _POSE_TOPICS:
        msgs = pose_msgs if pt.topic == TOPIC_POSE else msgs_of(pt.topic)
        if msgs is not None:
            put(pt.position, enu_to_ned(np.array([_v3(x.pose.position) for x in msgs])))
            q = np.array([_q4(x.pose.orientation) for x in msgs])
            put(pt.orientation, quat_enu_flu_to_ned_frd(q))

    listed = set(contents.columns) if contents.columns is not None else None
    for tt in _TWIST_TOPICS:
        msgs = msgs_of(tt.topic)
        if msgs is not None:
            put(tt.linear, enu_to_ned(np.array([_v3(x.twist.linear) for x in msgs])))
            # twist.angular is zero when the log had no rates: restore it only when the
            # writer's column list says so.
            if tt.angular is not None and listed is not None and set(tt.angular) <= listed:
                put(tt.angular, flu_to_frd(np.array([_v3(x.twist.angular) for x in msgs])))

    msgs = msgs_of(TOPIC_IMU)
    if msgs is not None:
        put(_IMU[0], flu_to_frd(np.array([_v3(x.angular_velocity) for x in msgs])))
        put(_IMU[1], flu_to_frd(np.array([_v3(x.linear_acceleration) for x in msgs])))

    msgs = msgs_of(TOPIC_THRUST)
    if msgs is not None:
        cols["thrust"] = np.array([x.wrench.force.z for x in msgs], dtype=np.float64)

    msgs = msgs_of(TOPIC_ROTORS)
    if msgs is not None:
        speeds = np.array([np.asarray(x.velocity, dtype=np.float64) for x in msgs])
        put([f"rotor_speed_{i + 1}" for i in range(speeds.shape[1])], speeds)

    msgs = msgs_of(TOPIC_SETPOINT)
    if msgs is not None:
        pts = [x.points[0] for x in msgs]
        put(_SETPOINT[0], enu_to_ned(np.array([_v3(p.transforms[0].translation) for p in pts])))
        put(_SETPOINT[1], enu_to_ned(np.array([_v3(p.velocities[0].linear) for p in pts])))
        put(_SETPOINT[2], enu_to_ned(np.array([_v3(p.accelerations[0].linear) for p in pts])))
        if listed is None or "yaw_d" in listed:
            q = quat_enu_flu_to_ned_frd(np.array([_q4(p.transforms[0].rotation) for p in pts]))
            cols["yaw_d"] = _quat_yaw(q)

    for vt in _VEC3_TOPICS:
        msgs = msgs_of(vt.topic)
        if msgs is not None:
            vals = np.array([_v3(x.vector) for x in msgs])
            put(vt.columns, enu_to_ned(vals) if vt.world else vals)

    msgs = msgs_of(TOPIC_EXTRA)
    if msgs is not None:
        names = msgs[0].layout.dim[0].label.split(",") if msgs[0].layout.dim else []
        data = np.array([np.asarray(x.data, dtype=np.float64) for x in msgs])
        if data.ndim != 2 or data.shape[1] != len(names):
            raise LogReadError(source, f"topic {TOPIC_EXTRA!r}: data does not match its labels")
        put(names, data)

    if contents.columns is not None:
        missing = [c for c in contents.columns if c not in cols]
        if missing:
            raise LogReadError(source, f"columns listed but not found on any topic: {missing}")
        cols = {c: cols[c] for c in contents.columns}
    for name in REQUIRED_COLUMNS:
        if name not in cols:
            raise LogReadError(source, f"no topic provides required column {name!r}")
    return build_flightlog(cols, meta, source)


def flightlog_from_ros_topics(path: str | os.PathLike[str]) -> FlightLog:
    """Rebuild a FlightLog from the ROS topics alone (ENU/FLU -> NED/FRD), MCAP or ROS 1 bag.

    Ignores the MCAP attachment. ``t`` is ``(stamp - meta.start_time_ns) / 1e9`` (within 1 ns
    of the original), ``yaw_d`` comes back wrapped to (-pi, pi], quaternions with a
    non-negative scalar part; everything else equals the original up to rounding of the
    frame conversion (about 1e-16 relative). Columns come back in the writer's order.
    """
    return _rebuild(_read_contents(path), str(path))


def read_quadlog_ros(path: str | os.PathLike[str]) -> FlightLog:
    """Read a file written by :func:`write_mcap` or :func:`write_bag`.

    MCAP: the ``flightlog.parquet`` attachment restores the log exactly (bitwise, with its
    metadata); without it the log is rebuilt from the topics. Bag: rebuilt from the topics and
    the ``/quadlog/metadata`` message (see :func:`flightlog_from_ros_topics`).
    """
    source = str(path)
    contents = _read_contents(path, with_messages=False)
    if contents.attachment is not None:
        log = flightlog_from_parquet_bytes(contents.attachment, source)
        if contents.meta is not None and log.meta.to_dict() == LogMeta().to_dict():
            log.meta = contents.meta
        return log
    if not contents.topics:  # an MCAP without the attachment: read the messages too
        contents = _read_contents(path, with_messages=True)
    return _rebuild(contents, source)
