"""The project's own ROS writers: a FlightLog as ROS 2 MCAP or ROS 1 bag, on the topic table
of :mod:`quadlog.io.profiles.quadlog` (which documents the layout, frames and metadata, and
reads the files back). Both write atomically and refuse an output that is one of the inputs.
"""

from __future__ import annotations

import dataclasses
import json
import os
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from quadlog._version import software_version
from quadlog.conventions import (
    NS_PER_S,
    frd_to_flu,
    ned_to_enu,
    quat_ned_frd_to_enu_flu,
)
from quadlog.errors import OutputError
from quadlog.io.atomic import atomic_output, check_output_path
from quadlog.io.profiles.quadlog import (
    ATTACHMENT_MEDIA_TYPE,
    ATTACHMENT_NAME,
    FORMAT,
    FRAME_BODY,
    FRAME_WORLD,
    FRAMES,
    IMU_COLUMNS,
    META_RECORD,
    MSGTYPES,
    POSE_TOPICS,
    SCENARIO_RECORD,
    SETPOINT_COLUMNS,
    TOPIC_COLUMNS,
    TOPIC_EXTRA,
    TOPIC_IMU,
    TOPIC_META,
    TOPIC_ROTORS,
    TOPIC_SETPOINT,
    TOPIC_THRUST,
    TWIST_TOPICS,
    VEC3_TOPICS,
    WXYZ,
    Messages,
    column_names,
)
from quadlog.io.writers.tabular import parquet_bytes
from quadlog.model.flightlog import FlightLog, LogMeta

if TYPE_CHECKING:
    from rosbags.typesys.store import MsgType

__all__ = ["write_bag", "write_mcap"]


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
        return MSGTYPES[self.topic]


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

    def pose(h: MsgType, r: list[float]) -> MsgType:
        position = m.Point(x=r[0], y=r[1], z=r[2])
        return m.PoseStamped(header=h, pose=m.Pose(position=position, orientation=m.quat(r[3:])))

    for pt in POSE_TOPICS:
        if _has(log, pt.position) and _has(log, pt.orientation):
            pos = ned_to_enu(_stack(log, pt.position))
            quat = quat_ned_frd_to_enu_flu(_stack(log, pt.orientation))
            out.append(_TopicData(pt.topic, FRAME_WORLD, np.hstack([pos, quat]), pose))
            used.update(pt.position + pt.orientation)

    def twist(h: MsgType, r: list[float]) -> MsgType:
        return m.TwistStamped(header=h, twist=m.Twist(linear=m.vec3(r), angular=m.vec3(r[3:])))

    for tt in TWIST_TOPICS:
        if _has(log, tt.linear):
            ang = np.zeros((n, 3))
            if tt.angular is not None and _has(log, tt.angular):
                ang = frd_to_flu(_stack(log, tt.angular))
                used.update(tt.angular)
            lin = ned_to_enu(_stack(log, tt.linear))
            out.append(_TopicData(tt.topic, FRAME_WORLD, np.hstack([lin, ang]), twist))
            used.update(tt.linear)

    cov = np.zeros(9, dtype=np.float64)

    def imu(h: MsgType, r: list[float]) -> MsgType:
        return m.Imu(
            header=h,
            orientation=m.quat(r),
            orientation_covariance=cov,
            angular_velocity=m.vec3(r[4:]),
            angular_velocity_covariance=cov,
            linear_acceleration=m.vec3(r[7:]),
            linear_acceleration_covariance=cov,
        )

    omega_c, acc_c = IMU_COLUMNS
    if _has(log, omega_c) and _has(log, acc_c):
        quat = quat_ned_frd_to_enu_flu(_stack(log, column_names("q", WXYZ)))
        gyro = frd_to_flu(_stack(log, omega_c))
        accel = frd_to_flu(_stack(log, acc_c))
        out.append(_TopicData(TOPIC_IMU, FRAME_BODY, np.hstack([quat, gyro, accel]), imu))
        used.update(omega_c + acc_c)

    def wrench(h: MsgType, r: list[float]) -> MsgType:
        force = m.Vector3(x=0.0, y=0.0, z=r[0])  # +z FLU = -b3 FRD
        return m.WrenchStamped(header=h, wrench=m.Wrench(force=force, torque=zero))

    if "thrust" in log:
        out.append(_TopicData(TOPIC_THRUST, FRAME_BODY, _stack(log, ["thrust"]), wrench))
        used.add("thrust")

    rotors = _rotor_columns(log.columns)
    names = [f"rotor_{i + 1}" for i in range(len(rotors))]
    empty = np.zeros(0, dtype=np.float64)

    def joints(h: MsgType, r: list[float]) -> MsgType:
        speed = np.array(r, dtype=np.float64)
        return m.JointState(header=h, name=names, position=empty, velocity=speed, effort=empty)

    if rotors:
        out.append(_TopicData(TOPIC_ROTORS, FRAME_BODY, _stack(log, rotors), joints))
        used.update(rotors)

    dt0 = m.Duration(sec=0, nanosec=0)

    def setpoint(h: MsgType, r: list[float]) -> MsgType:
        point = m.MultiDOFJointTrajectoryPoint(
            transforms=[m.Transform(translation=m.vec3(r), rotation=m.quat(r[3:]))],
            velocities=[m.Twist(linear=m.vec3(r[7:]), angular=zero)],
            accelerations=[m.Twist(linear=m.vec3(r[10:]), angular=zero)],
            time_from_start=dt0,
        )
        return m.MultiDOFJointTrajectory(header=h, joint_names=[FRAME_BODY], points=[point])

    pd_c, vd_c, ad_c = SETPOINT_COLUMNS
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

    def vector(h: MsgType, r: list[float]) -> MsgType:
        return m.Vector3Stamped(header=h, vector=m.vec3(r))

    for vt in VEC3_TOPICS:
        if _has(log, vt.columns):
            vals = _stack(log, vt.columns)
            vals = ned_to_enu(vals) if vt.world else vals
            out.append(_TopicData(vt.topic, vt.frame_id, vals, vector))
            used.update(vt.columns)

    rest = [c for c in log.columns if c not in used]
    label = ",".join(rest)
    dim = [m.MultiArrayDimension(label=label, size=len(rest), stride=len(rest))]
    layout = m.MultiArrayLayout(dim=dim, data_offset=0)

    def extra(h: MsgType, r: list[float]) -> MsgType:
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
