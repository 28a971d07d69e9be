"""The quadlog profile: quadlog's own ROS logs (ROS 2 MCAP, ROS 1 bag), their topic table
(shared with the writers, :mod:`quadlog.io.writers.ros`) and how they are read back.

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
:func:`restore_exact` restores the log exactly. ROS 1 bags have no metadata records: the
LogMeta JSON is one ``std_msgs/String`` on ``/quadlog/metadata`` and the column list (JSON) one
on ``/quadlog/columns``, both at the first stamp; reading a bag rebuilds the log from topics.

This profile opens no file: the containers hand over the metadata records, the attachment
(its CRC checked) and the bag's String topics in the :class:`~quadlog.io.raw.RawLog`, and
:func:`quadlog.io.ingest.read_quadlog_ros` is the door that reads them.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from quadlog.conventions import (
    NS_PER_S,
    enu_to_ned,
    flu_to_frd,
    quat_enu_flu_to_ned_frd,
)
from quadlog.errors import MetadataError
from quadlog.io.containers.tabular import (
    flightlog_from_columns,
    flightlog_from_parquet_bytes,
    meta_from_json,
)
from quadlog.io.errors import LogReadError
from quadlog.io.raw import RawLog, Series
from quadlog.model.flightlog import REQUIRED_COLUMNS, FlightLog, LogMeta

if TYPE_CHECKING:
    from rosbags.typesys.store import MsgType

__all__ = [
    "ATTACHMENT_MEDIA_TYPE",
    "ATTACHMENT_NAME",
    "FRAMES",
    "IMU_COLUMNS",
    "MSGTYPES",
    "POSE_TOPICS",
    "SETPOINT_COLUMNS",
    "TEXT_TOPICS",
    "TOPIC_COLUMNS",
    "TOPIC_EXTRA",
    "TOPIC_META",
    "TOPIC_POSE",
    "TWIST_TOPICS",
    "VEC3_TOPICS",
    "WXYZ",
    "Messages",
    "Written",
    "column_names",
    "flightlog_from_quadlog_topics",
    "numeric_topics",
    "restore_exact",
    "written_from_raw",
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


WXYZ = ("w", "x", "y", "z")


def column_names(prefix: str, suffixes: Sequence[str] = _XYZ) -> tuple[str, ...]:
    return tuple(f"{prefix}_{s}" for s in suffixes)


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


POSE_TOPICS = (
    _PoseTopic(TOPIC_POSE, column_names("p"), column_names("q", WXYZ)),
    _PoseTopic("/quadlog/ground_truth/pose", column_names("p_true"), column_names("q_true", WXYZ)),
)


TWIST_TOPICS = (
    _TwistTopic(TOPIC_VELOCITY, column_names("v"), column_names("omega")),
    _TwistTopic(
        "/quadlog/ground_truth/velocity", column_names("v_true"), column_names("omega_true")
    ),
)


VEC3_TOPICS = (
    _Vec3Topic("/quadlog/wind_truth", column_names("wind"), FRAME_WORLD, world=True),
    _Vec3Topic("/quadlog/desired_force", column_names("f_des"), FRAME_WORLD, world=True),
    _Vec3Topic("/quadlog/estimate/wind", column_names("v_w_hat"), FRAME_WORLD, world=True),
    _Vec3Topic("/quadlog/estimate/disturbance", column_names("dist_hat"), FRAME_WORLD, world=True),
    _Vec3Topic(
        "/quadlog/estimate/drag", column_names("d_hat", "123"), "drag_coefficients", world=False
    ),
    _Vec3Topic(
        "/quadlog/estimate/observer_state", column_names("obs", "123"), "ned_raw", world=False
    ),
)


IMU_COLUMNS = (column_names("omega"), column_names("acc"))


SETPOINT_COLUMNS = (column_names("p_d"), column_names("v_d"), column_names("a_d"))


MSGTYPES: dict[str, str] = {
    **{t.topic: "geometry_msgs/msg/PoseStamped" for t in POSE_TOPICS},
    **{t.topic: "geometry_msgs/msg/TwistStamped" for t in TWIST_TOPICS},
    **{t.topic: "geometry_msgs/msg/Vector3Stamped" for t in VEC3_TOPICS},
    TOPIC_IMU: "sensor_msgs/msg/Imu",
    TOPIC_THRUST: "geometry_msgs/msg/WrenchStamped",
    TOPIC_ROTORS: "sensor_msgs/msg/JointState",
    TOPIC_SETPOINT: "trajectory_msgs/msg/MultiDOFJointTrajectory",
    TOPIC_EXTRA: "std_msgs/msg/Float64MultiArray",
    TOPIC_META: "std_msgs/msg/String",
    TOPIC_COLUMNS: "std_msgs/msg/String",
}


def _quat_yaw(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Yaw (ZYX Euler, radians in (-pi, pi]) of scalar-first quaternions."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out: NDArray[np.float64] = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return out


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

    def deserialize(self, data: bytes | memoryview, msgtype: str) -> object:
        return self._deserialize(data, msgtype)

    def header(self, seq: int, stamp_ns: int, frame_id: str) -> MsgType:
        stamp = self.Time(sec=stamp_ns // NS_PER_S, nanosec=stamp_ns % NS_PER_S)
        if self.ros1:
            return self.Header(seq=seq, stamp=stamp, frame_id=frame_id)
        return self.Header(stamp=stamp, frame_id=frame_id)

    def vec3(self, v: Sequence[float]) -> MsgType:
        return self.Vector3(x=v[0], y=v[1], z=v[2])

    def quat(self, q: Sequence[float]) -> MsgType:
        """A geometry_msgs Quaternion from scalar-first ``(w, x, y, z)``."""
        return self.Quaternion(x=q[1], y=q[2], z=q[3], w=q[0])


@dataclass
class Written:
    """What quadlog recorded beside its topics: the metadata, the column list, the exact table
    (MCAP only, its CRC checked by the container; None when the file has none)."""

    meta: LogMeta | None
    columns: list[str] | None
    attachment: bytes | None


def first_line(err: BaseException) -> str:
    """The first line of an exception's message (its type name when the message is empty)."""
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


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
    return LogReadError(source, f"topic {topic!r} has type {got!r}, expected {MSGTYPES[topic]!r}")


TEXT_TOPICS = (TOPIC_META, TOPIC_COLUMNS)
"""The ROS 1 bag's String topics (metadata, column list) a reader hands over as text."""


def written_from_raw(raw: RawLog) -> Written:
    """What quadlog recorded, from what the container handed over: the MCAP metadata record
    ``quadlog`` and the ``flightlog.parquet`` attachment, or the bag's two String topics."""
    source = raw.path
    meta: LogMeta | None = None
    columns: list[str] | None = None
    if raw.format == "mcap":
        record = raw.metadata_records.get(META_RECORD)
        if record is not None:
            meta = meta_from_record(record, source)
            if "columns" in record:
                columns = columns_from_json(record["columns"], source)
        return Written(meta, columns, raw.attachments.get(ATTACHMENT_NAME))
    if TOPIC_META in raw.texts:
        meta = meta_from_json(raw.texts[TOPIC_META], source, f"topic {TOPIC_META}")
    if TOPIC_COLUMNS in raw.texts:
        columns = columns_from_json(raw.texts[TOPIC_COLUMNS], source)
    return Written(meta, columns, None)


def numeric_topics(scanned: RawLog) -> list[str]:
    """quadlog's numeric topics the file has, each checked to have the type the writer gives
    it and one connection; LogReadError when ``/quadlog/pose`` is missing."""
    source = scanned.path
    present = []
    for topic in MSGTYPES:
        if topic in TEXT_TOPICS:
            continue
        info = scanned.topic_info(topic)
        if info is None:
            continue
        if info.msgtype != MSGTYPES[topic]:
            raise _wrong_type(source, topic, info.msgtype)
        if info.connections > 1:
            msg = f"topic {topic!r} has {info.connections} connections; quadlog writes one"
            raise LogReadError(source, msg)
        present.append(topic)
    if TOPIC_POSE not in present:
        raise LogReadError(source, f"no messages on {TOPIC_POSE}; not a quadlog ROS log")
    return present


def _check_decoded(raw: RawLog, present: Sequence[str]) -> None:
    """quadlog wrote every message of its topics: one that does not decode, or a count that
    is not the file's own, is a damaged file, not a topic to leave out."""
    source = raw.path
    for w in raw.warnings:
        if "could not be decoded" in w or "message counts differ" in w:
            raise LogReadError(source, f"damaged quadlog log: {w}")
    missing = [t for t in present if t not in raw.series]
    if missing:
        raise LogReadError(source, f"damaged quadlog log: no messages decoded on {missing}")
    varying = sorted(set(raw.metadata.get("skipped_fields") or {}) & set(present))
    if varying:
        fields = {t: raw.metadata["skipped_fields"][t] for t in varying}
        raise LogReadError(
            source, f"damaged quadlog log: array lengths vary between messages: {fields}"
        )


def _rebuild(raw: RawLog, written: Written, source: str) -> FlightLog:
    """Columns (NED/FRD) from the decoded topics, aligned on the stamps of ``/quadlog/pose``."""
    series = raw.series
    pose = series.get(TOPIC_POSE)
    if pose is None or len(pose) == 0:
        raise LogReadError(source, f"no messages on {TOPIC_POSE}; not a quadlog ROS log")
    stamps = pose.stamp_ns
    meta = written.meta if written.meta is not None else LogMeta(start_time_ns=int(stamps[0]))
    cols: dict[str, NDArray[np.float64]] = {
        "t": (stamps - int(meta.start_time_ns)).astype(np.float64) / 1e9
    }

    def of(topic: str) -> Series | None:
        s = series.get(topic)
        if s is None:
            return None
        if s.stamp_ns.shape != stamps.shape or not np.array_equal(s.stamp_ns, stamps):
            n_own, n_pose = len(s), len(stamps)
            msg = f"topic {topic!r} is not stamped like {TOPIC_POSE} ({n_own} vs {n_pose} messages)"
            raise LogReadError(source, msg)
        return s

    def fields(s: Series, names: Sequence[str]) -> NDArray[np.float64]:
        try:
            return np.column_stack([s.field(name) for name in names])
        except KeyError as err:
            raise LogReadError(source, str(err.args[0])) from None

    def vec(s: Series, prefix: str, axes: Sequence[str] = _XYZ) -> NDArray[np.float64]:
        return fields(s, [f"{prefix}.{a}" for a in axes])

    def indexed(s: Series, name: str) -> list[str]:
        k = 0
        while f"{name}[{k}]" in s.fields:
            k += 1
        return [f"{name}[{i}]" for i in range(k)]

    def put(names: Sequence[str], values: NDArray[np.float64]) -> None:
        for j, name in enumerate(names):
            cols[name] = np.ascontiguousarray(values[:, j])

    for pt in POSE_TOPICS:
        s = of(pt.topic)
        if s is not None:
            put(pt.position, enu_to_ned(vec(s, "pose.position")))
            put(pt.orientation, quat_enu_flu_to_ned_frd(vec(s, "pose.orientation", WXYZ)))

    listed = set(written.columns) if written.columns is not None else None
    for tt in TWIST_TOPICS:
        s = of(tt.topic)
        if s is not None:
            put(tt.linear, enu_to_ned(vec(s, "twist.linear")))
            # twist.angular is zero when the log had no rates: restore it only when the
            # writer's column list says so.
            if tt.angular is not None and listed is not None and set(tt.angular) <= listed:
                put(tt.angular, flu_to_frd(vec(s, "twist.angular")))

    s = of(TOPIC_IMU)
    if s is not None:
        put(IMU_COLUMNS[0], flu_to_frd(vec(s, "angular_velocity")))
        put(IMU_COLUMNS[1], flu_to_frd(vec(s, "linear_acceleration")))

    s = of(TOPIC_THRUST)
    if s is not None:
        cols["thrust"] = vec(s, "wrench.force", ("z",))[:, 0]

    s = of(TOPIC_ROTORS)
    if s is not None:
        speeds = indexed(s, "velocity")
        if not speeds:
            raise LogReadError(source, f"topic {TOPIC_ROTORS!r}: no rotor speeds in its messages")
        put([f"rotor_speed_{i + 1}" for i in range(len(speeds))], fields(s, speeds))

    s = of(TOPIC_SETPOINT)
    if s is not None:
        pt0 = "points[0]"
        put(SETPOINT_COLUMNS[0], enu_to_ned(vec(s, f"{pt0}.transforms[0].translation")))
        put(SETPOINT_COLUMNS[1], enu_to_ned(vec(s, f"{pt0}.velocities[0].linear")))
        put(SETPOINT_COLUMNS[2], enu_to_ned(vec(s, f"{pt0}.accelerations[0].linear")))
        if listed is None or "yaw_d" in listed:
            q = quat_enu_flu_to_ned_frd(vec(s, f"{pt0}.transforms[0].rotation", WXYZ))
            cols["yaw_d"] = _quat_yaw(q)

    for vt in VEC3_TOPICS:
        s = of(vt.topic)
        if s is not None:
            vals = vec(s, "vector")
            put(vt.columns, enu_to_ned(vals) if vt.world else vals)

    s = of(TOPIC_EXTRA)
    if s is not None:
        # the writer's label is every column no other topic carries, in the log's order
        data = indexed(s, "data")
        if written.columns is None:
            msg = f"topic {TOPIC_EXTRA!r}: no column list ({TOPIC_COLUMNS}) to name its data"
            raise LogReadError(source, msg)
        names = [c for c in written.columns if c not in cols]
        if len(names) != len(data):
            raise LogReadError(source, f"topic {TOPIC_EXTRA!r}: data does not match its labels")
        put(names, fields(s, data))

    if written.columns is not None:
        missing = [c for c in written.columns if c not in cols]
        if missing:
            raise LogReadError(source, f"columns listed but not found on any topic: {missing}")
        cols = {c: cols[c] for c in written.columns}
    for name in REQUIRED_COLUMNS:
        if name not in cols:
            raise LogReadError(source, f"no topic provides required column {name!r}")
    return flightlog_from_columns(cols, meta, source)


def restore_exact(raw: RawLog) -> FlightLog | None:
    """The log exactly as written, from the ``flightlog.parquet`` attachment the container
    handed over (CRC checked) with the metadata record; None when there is none."""
    written = written_from_raw(raw)
    if written.attachment is None:
        return None
    log = flightlog_from_parquet_bytes(written.attachment, raw.path)
    if written.meta is not None and log.meta.to_dict() == LogMeta().to_dict():
        log.meta = written.meta
    return log


def flightlog_from_quadlog_topics(raw: RawLog) -> FlightLog:
    """Rebuild a FlightLog from quadlog's decoded ROS topics (ENU/FLU -> NED/FRD), MCAP or
    ROS 1 bag, with what the writer recorded beside them (:func:`written_from_raw`).

    ``raw`` holds the series of :func:`numeric_topics` (and, for a bag, the texts of
    :data:`TEXT_TOPICS`). ``t`` is ``(stamp - meta.start_time_ns) / 1e9`` (within 1 ns of
    the original), ``yaw_d`` comes back wrapped to (-pi, pi], quaternions with a non-negative
    scalar part; everything else equals the original up to rounding of the frame conversion
    (about 1e-16 relative). Columns come back in the writer's order.
    """
    _check_decoded(raw, numeric_topics(raw))
    return _rebuild(raw, written_from_raw(raw), raw.path)
