"""ROS 2 MCAP and ROS 1 bag writers: readable by mcap and rosbags, frames converted right."""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Reader as Reader1
from rosbags.rosbag2 import Reader as Reader2

# AnyReader.deserialize returns ``object`` (classes built from the file's definitions): the
# messages are read through the typestore's classes of the same definitions
from rosbags.typesys.stores import ros1_noetic as ros1
from rosbags.typesys.stores import ros2_humble as ros2

from quadlog.conventions import G
from quadlog.io import flightlog_from_ros_topics, read_quadlog_ros, write_bag, write_mcap
from quadlog.model.flightlog import FlightLog, LogMeta

MakeLog = Callable[..., FlightLog]

PER_SAMPLE_TOPICS = {
    "/quadlog/pose": "geometry_msgs/msg/PoseStamped",
    "/quadlog/velocity": "geometry_msgs/msg/TwistStamped",
    "/quadlog/imu": "sensor_msgs/msg/Imu",
    "/quadlog/thrust": "geometry_msgs/msg/WrenchStamped",
    "/quadlog/rotor_speeds": "sensor_msgs/msg/JointState",
    "/quadlog/setpoint": "trajectory_msgs/msg/MultiDOFJointTrajectory",
    "/quadlog/wind_truth": "geometry_msgs/msg/Vector3Stamped",
    "/quadlog/ground_truth/pose": "geometry_msgs/msg/PoseStamped",
    "/quadlog/ground_truth/velocity": "geometry_msgs/msg/TwistStamped",
    "/quadlog/desired_force": "geometry_msgs/msg/Vector3Stamped",
    "/quadlog/estimate/wind": "geometry_msgs/msg/Vector3Stamped",
    "/quadlog/estimate/disturbance": "geometry_msgs/msg/Vector3Stamped",
    "/quadlog/estimate/drag": "geometry_msgs/msg/Vector3Stamped",
    "/quadlog/estimate/observer_state": "geometry_msgs/msg/Vector3Stamped",
    "/quadlog/extra": "std_msgs/msg/Float64MultiArray",
}


@pytest.fixture(scope="module")
def log(make_log: MakeLog) -> FlightLog:
    return make_log(n=500, seed=3)


@pytest.fixture(scope="module")
def mcap_path(log: FlightLog, tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("mcap") / "flight.mcap"
    write_mcap(log, path)
    return path


@pytest.fixture(scope="module")
def bag_path(log: FlightLog, tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("bag") / "flight.bag"
    write_bag(log, path)
    return path


def stamps_of(log: FlightLog) -> np.ndarray:
    return log.meta.start_time_ns + np.rint(log.t * 1e9).astype(np.int64)


def assert_matches_original(back: FlightLog, log: FlightLog, tol: float = 1e-9) -> None:
    """Reconstruction from topics equals the NED original (quaternions up to sign)."""
    assert set(back.columns) == set(log.columns)
    assert back.meta.to_dict() == log.meta.to_dict()
    np.testing.assert_allclose(back.t, log.t, rtol=0, atol=tol)
    for prefix in ("q", "q_true"):
        qa, qb = back.vec(prefix, ("w", "x", "y", "z")), log.vec(prefix, ("w", "x", "y", "z"))
        sign = np.sign(np.sum(qa * qb, axis=1, keepdims=True))
        np.testing.assert_allclose(qa * sign, qb, rtol=0, atol=tol)
    dyaw = np.angle(np.exp(1j * (back["yaw_d"] - log["yaw_d"])))
    np.testing.assert_allclose(dyaw, 0.0, atol=tol)
    skip = {"t", "yaw_d"} | {f"q{s}_{c}" for s in ("", "_true") for c in "wxyz"}
    for name in log.columns:
        if name not in skip:
            np.testing.assert_allclose(back[name], log[name], rtol=1e-15, atol=tol, err_msg=name)


# -- MCAP -------------------------------------------------------------------------------------
def test_mcap_opens_in_mcap_reader_with_ros2_decoder(mcap_path: Path, log: FlightLog) -> None:
    counts: Counter[str] = Counter()
    stamps = stamps_of(log).tolist()
    with mcap_path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == "ros2"
        assert header.library.startswith("quadlog ")
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert schema is not None
            assert schema.encoding == "ros2msg"
            assert channel.message_encoding == "cdr"
            assert schema.name == PER_SAMPLE_TOPICS[channel.topic]
            i = counts[channel.topic]
            assert message.log_time == message.publish_time == stamps[i]
            if hasattr(decoded, "header"):
                stamp = decoded.header.stamp
                assert stamp.sec * 1_000_000_000 + stamp.nanosec == stamps[i]
            counts[channel.topic] += 1
        summary = reader.get_summary()
        assert summary is not None
        assert summary.chunk_indexes
        assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
        records = {r.name: dict(r.metadata) for r in reader.iter_metadata()}
        attachments = {a.name: a for a in reader.iter_attachments()}
    assert counts == dict.fromkeys(PER_SAMPLE_TOPICS, len(log))
    meta = records["quadlog"]
    for key, value in log.meta.to_dict().items():
        assert json.loads(meta[key]) == value
    assert meta["frames"] == "ENU/FLU (REP-103)"
    assert meta["software"].startswith("quadlog ")
    assert json.loads(meta["columns"]) == log.columns
    assert records["scenario"] == {"toml": log.meta.extra["scenario_toml"]}
    att = attachments["flightlog.parquet"]
    assert att.media_type == "application/vnd.apache.parquet"
    assert att.data[:4] == b"PAR1"


def test_mcap_opens_in_rosbags_reader_and_anyreader(mcap_path: Path, log: FlightLog) -> None:
    with Reader2(mcap_path) as reader:
        topics = {name: (info.msgtype, info.msgcount) for name, info in reader.topics.items()}
        assert topics == {t: (typ, len(log)) for t, typ in PER_SAMPLE_TOPICS.items()}
        assert reader.message_count == len(PER_SAMPLE_TOPICS) * len(log)
    seen: Counter[str] = Counter()
    with AnyReader([mcap_path]) as reader:
        for conn, stamp, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == "/quadlog/pose" and seen[conn.topic] == 0:
                assert stamp == log.meta.start_time_ns
                pose = cast(ros2.geometry_msgs__msg__PoseStamped, msg)
                pos = pose.pose.position
                # NED (north, east, down) -> ENU (east, north, up)
                assert (pos.x, pos.y, pos.z) == (log["p_y"][0], log["p_x"][0], -log["p_z"][0])
                assert pose.header.frame_id == "map"
            if conn.topic == "/quadlog/rotor_speeds" and seen[conn.topic] == 0:
                joints = cast(ros2.sensor_msgs__msg__JointState, msg)
                assert list(joints.name) == ["rotor_1", "rotor_2", "rotor_3", "rotor_4"]
                np.testing.assert_array_equal(
                    joints.velocity, [log[f"rotor_speed_{i}"][0] for i in range(1, 5)]
                )
            if conn.topic == "/quadlog/extra" and seen[conn.topic] == 0:
                extra = cast(ros2.std_msgs__msg__Float64MultiArray, msg)
                assert extra.layout.dim[0].label == "custom_signal"
                assert extra.data[0] == log["custom_signal"][0]
            seen[conn.topic] += 1
    assert seen == dict.fromkeys(PER_SAMPLE_TOPICS, len(log))


def test_mcap_attachment_restores_exactly(mcap_path: Path, log: FlightLog) -> None:
    back = read_quadlog_ros(mcap_path)
    assert back.equals(log)
    assert back.columns == log.columns


def test_mcap_topics_reconstruct_the_ned_log(mcap_path: Path, log: FlightLog) -> None:
    back = flightlog_from_ros_topics(mcap_path)
    assert back.columns == log.columns
    assert_matches_original(back, log)


def hover_north_log() -> FlightLog:
    """Level, nose north, flying north at 1 m/s, 3 m above ground: the ENU values are known."""
    n = 3
    one, zero = np.ones(n), np.zeros(n)
    cols = {
        "t": np.arange(n) * 0.01,
        "p_x": one * 1.0, "p_y": one * 2.0, "p_z": one * -3.0,
        "v_x": one, "v_y": zero, "v_z": zero,
        "q_w": one, "q_x": zero, "q_y": zero, "q_z": zero,
        "omega_x": one * 0.1, "omega_y": one * 0.2, "omega_z": one * 0.3,
        "acc_x": zero, "acc_y": zero, "acc_z": one * -G,
        "thrust": one * 7.5,
        "p_d_x": one, "p_d_y": zero, "p_d_z": zero,
        "v_d_x": zero, "v_d_y": one, "v_d_z": zero,
        "a_d_x": zero, "a_d_y": zero, "a_d_z": one,
        "yaw_d": one * (np.pi / 2),  # nose east
        "wind_x": one * 2.0, "wind_y": zero, "wind_z": zero,
    }  # fmt: skip
    return FlightLog(cols, LogMeta(start_time_ns=5_000_000_000))


def test_known_enu_flu_values_in_the_messages(tmp_path: Path) -> None:
    path = tmp_path / "hover.mcap"
    write_mcap(hover_north_log(), path)
    first: dict[str, Any] = {}
    with path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, channel, _, msg in reader.iter_decoded_messages():
            first.setdefault(channel.topic, msg)

    def v(m: Any) -> list[float]:
        return [m.x, m.y, m.z]

    def q(m: Any) -> list[float]:
        return [m.w, m.x, m.y, m.z]

    s = np.sqrt(0.5)
    pose = first["/quadlog/pose"].pose
    np.testing.assert_allclose(v(pose.position), [2.0, 1.0, 3.0])
    np.testing.assert_allclose(q(pose.orientation), [s, 0, 0, s], atol=1e-15)  # yaw +90 in ENU
    twist = first["/quadlog/velocity"].twist
    np.testing.assert_allclose(v(twist.linear), [0.0, 1.0, 0.0])  # north = ENU +y
    np.testing.assert_allclose(v(twist.angular), [0.1, -0.2, -0.3])
    imu = first["/quadlog/imu"]
    assert imu.header.frame_id == "base_link"
    np.testing.assert_allclose(v(imu.linear_acceleration), [0.0, 0.0, G])  # hover: +g up in FLU
    np.testing.assert_allclose(v(imu.angular_velocity), [0.1, -0.2, -0.3])
    np.testing.assert_allclose(q(imu.orientation), [s, 0, 0, s], atol=1e-15)
    wrench = first["/quadlog/thrust"].wrench
    np.testing.assert_allclose(v(wrench.force), [0.0, 0.0, 7.5])
    np.testing.assert_allclose(v(wrench.torque), [0.0, 0.0, 0.0])
    point = first["/quadlog/setpoint"].points[0]
    assert list(first["/quadlog/setpoint"].joint_names) == ["base_link"]
    np.testing.assert_allclose(v(point.transforms[0].translation), [0.0, 1.0, 0.0])
    np.testing.assert_allclose(q(point.transforms[0].rotation), [1, 0, 0, 0], atol=1e-15)
    np.testing.assert_allclose(v(point.velocities[0].linear), [1.0, 0.0, 0.0])
    np.testing.assert_allclose(v(point.accelerations[0].linear), [0.0, 0.0, -1.0])
    np.testing.assert_allclose(v(first["/quadlog/wind_truth"].vector), [0.0, 2.0, 0.0])
    stamp = first["/quadlog/pose"].header.stamp
    assert (stamp.sec, stamp.nanosec) == (5, 0)
    assert "/quadlog/rotor_speeds" not in first  # only topics the log has columns for
    assert "/quadlog/extra" not in first


def test_reconstruction_without_optional_columns(tmp_path: Path) -> None:
    """A minimal log (no omega, no yaw_d) does not gain zero columns from the topics."""
    full = hover_north_log()
    keep = [c for c in full.columns if not c.startswith(("omega", "acc", "yaw"))]
    log = FlightLog({c: full[c] for c in keep}, full.meta)
    for suffix in (".mcap", ".bag"):
        path = tmp_path / f"min{suffix}"
        (write_mcap if suffix == ".mcap" else write_bag)(log, path)
        back = flightlog_from_ros_topics(path)
        assert back.columns == log.columns, suffix
        assert_matches_original_simple(back, log)


def assert_matches_original_simple(back: FlightLog, log: FlightLog) -> None:
    for name in log.columns:
        np.testing.assert_allclose(back[name], log[name], rtol=0, atol=1e-9, err_msg=name)


# -- ROS 1 bag --------------------------------------------------------------------------------
def test_bag_readable_by_rosbags(bag_path: Path, log: FlightLog) -> None:
    assert bag_path.read_bytes().startswith(b"#ROSBAG V2.0\n")
    with Reader1(bag_path) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        types = {c.topic: c.msgtype for c in reader.connections}
        assert counts == {
            **dict.fromkeys(PER_SAMPLE_TOPICS, len(log)),
            "/quadlog/metadata": 1,
            "/quadlog/columns": 1,
        }
        assert {t: types[t] for t in PER_SAMPLE_TOPICS} == PER_SAMPLE_TOPICS
        assert reader.start_time == log.meta.start_time_ns
        meta_conn = next(c for c in reader.connections if c.topic == "/quadlog/metadata")
        assert meta_conn.msgdef.data.startswith("string data")
    raw = bag_path.read_bytes()
    assert b"type=geometry_msgs/PoseStamped" in raw  # ROS 1 type names in the file
    assert b"compression=lz4" in raw
    seen: Counter[str] = Counter()
    with AnyReader([bag_path]) as reader:
        for conn, _, data in reader.messages():
            msg = reader.deserialize(data, conn.msgtype)
            if conn.topic == "/quadlog/metadata":
                assert cast(ros1.std_msgs__msg__String, msg).data == log.meta.to_json()
            if conn.topic == "/quadlog/pose":
                pose = cast(ros1.geometry_msgs__msg__PoseStamped, msg)
                assert pose.header.seq == seen[conn.topic]
            seen[conn.topic] += 1
    assert seen["/quadlog/pose"] == len(log)


def test_bag_topics_reconstruct_the_ned_log(bag_path: Path, log: FlightLog) -> None:
    back = read_quadlog_ros(bag_path)
    assert back.columns == log.columns
    assert_matches_original(back, log)
    assert flightlog_from_ros_topics(bag_path).columns == log.columns


def test_own_topics_come_through_the_one_reader_path(
    bag_path: Path, mcap_path: Path, log: FlightLog, monkeypatch: pytest.MonkeyPatch
) -> None:
    """quadlog's own bag (and an MCAP read from its topics) is decoded by the containers' one
    path, the compiled walk, not message by message: the bag reader hands over only its two
    String messages (metadata, column list) as text, and the log is the one that was written."""
    import quadlog.io.containers.bag as bag

    calls: list[str] = []
    real = bag.string_data

    def counting(data: bytes | memoryview) -> str:
        calls.append(bag.STRING_TYPE)
        return real(data)

    monkeypatch.setattr(bag, "string_data", counting)
    back = read_quadlog_ros(bag_path)
    assert calls == ["std_msgs/msg/String"] * 2
    assert back.columns == log.columns
    assert_matches_original(back, log)
    calls.clear()
    assert flightlog_from_ros_topics(mcap_path).columns == log.columns
    assert calls == []


def _edited_bag(src: Path, dst: Path, edit: Callable[[str, int, bytes], bytes | None]) -> Path:
    """A copy of ``src`` with each message's payload through ``edit(topic, index, data)``
    (None drops the message)."""
    from rosbags.rosbag1 import Writer

    counts: Counter[str] = Counter()
    with Reader1(src) as reader, Writer(dst) as writer:
        conns = {
            c.id: writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, md5sum=c.digest)
            for c in reader.connections
        }
        for conn, stamp, data in reader.messages():
            out = edit(conn.topic, counts[conn.topic], data)
            counts[conn.topic] += 1
            if out is not None:
                writer.write(conns[conn.id], stamp, out)
    return dst


def test_a_damaged_message_in_an_own_bag_is_refused_not_dropped(
    bag_path: Path, tmp_path: Path
) -> None:
    """A message of quadlog's own bag that does not decode makes the file damaged (one line,
    naming the topic): its column is never silently left out."""
    from quadlog.io import LogReadError, open_log

    def cut_thrust(topic: str, i: int, data: bytes) -> bytes:
        return data[:20] if topic == "/quadlog/thrust" and i == 7 else data

    bad = _edited_bag(bag_path, tmp_path / "cut.bag", cut_thrust)
    for read in (read_quadlog_ros, flightlog_from_ros_topics, open_log):
        with pytest.raises(LogReadError, match=r"damaged quadlog log.*/quadlog/thrust") as err:
            read(bad)
        assert "\n" not in str(err.value)

    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)

    def fewer_rotors(topic: str, i: int, data: bytes) -> bytes:
        if topic != "/quadlog/rotor_speeds" or i != 3:
            return data
        msg = cast(
            ros1.sensor_msgs__msg__JointState,
            ts.deserialize_ros1(data, "sensor_msgs/msg/JointState"),
        )
        msg.velocity = msg.velocity[:2]
        msg.name = msg.name[:2]
        return bytes(ts.serialize_ros1(msg, "sensor_msgs/msg/JointState"))

    bad = _edited_bag(bag_path, tmp_path / "rotors.bag", fewer_rotors)
    with pytest.raises(LogReadError, match=r"array lengths vary.*rotor_speeds"):
        read_quadlog_ros(bad)

    def no_columns(topic: str, i: int, data: bytes) -> bytes | None:
        return None if topic == "/quadlog/columns" else data

    bad = _edited_bag(bag_path, tmp_path / "nocols.bag", no_columns)
    with pytest.raises(LogReadError, match="no column list"):
        read_quadlog_ros(bad)


def test_the_containers_hand_over_what_the_profile_interprets(
    mcap_path: Path, bag_path: Path, tmp_path: Path
) -> None:
    """The MCAP reader hands over every metadata record and the named attachment's data, as
    mcap's own reader gives them; the bag reader the two String topics, as rosbags decodes
    them. A flipped byte of the attachment is refused by its CRC, a record that states no CRC
    is not handed over (and a warning says so): the profile then rebuilds from the topics."""
    from quadlog.io import LogReadError
    from quadlog.io.containers.bag import read_bag
    from quadlog.io.containers.mcap import read_mcap

    raw = read_mcap(mcap_path, (), attachments=("flightlog.parquet", "no such"))
    with mcap_path.open("rb") as fh:
        reader = make_reader(fh)
        records = {r.name: dict(r.metadata) for r in reader.iter_metadata()}
        (att,) = list(reader.iter_attachments())
        idx = reader.get_summary().attachment_indexes[0]  # type: ignore[union-attr]
    assert raw.metadata_records == records and "quadlog" in records
    assert list(raw.attachments) == ["flightlog.parquet"]
    assert raw.attachments["flightlog.parquet"] == att.data and not raw.series
    assert read_mcap(mcap_path, ()).attachments == {}  # only what is asked for

    data = bytearray(mcap_path.read_bytes())
    data[idx.offset + idx.length - 40] ^= 0x10
    flipped = tmp_path / "flipped.mcap"
    flipped.write_bytes(bytes(data))
    with pytest.raises(LogReadError, match=r"attachment 'flightlog\.parquet' fails its CRC"):
        read_mcap(flipped, (), attachments=("flightlog.parquet",))
    assert read_mcap(flipped, ()).metadata_records == records  # not asked for: not checked
    data = bytearray(mcap_path.read_bytes())
    data[idx.offset + idx.length - 4 : idx.offset + idx.length] = bytes(4)
    no_crc = tmp_path / "nocrc.mcap"
    no_crc.write_bytes(bytes(data))
    raw = read_mcap(no_crc, (), attachments=("flightlog.parquet",))
    assert raw.attachments == {} and any("states no CRC" in w for w in raw.warnings)
    assert read_quadlog_ros(no_crc).columns == flightlog_from_ros_topics(mcap_path).columns

    texts = read_bag(bag_path, (), texts=("/quadlog/metadata", "/quadlog/columns", "/nope")).texts
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    with Reader1(bag_path) as bag:
        conns = [c for c in bag.connections if c.topic in texts]
        want = {
            c.topic: cast(ros1.std_msgs__msg__String, ts.deserialize_ros1(d, c.msgtype)).data
            for c, _, d in bag.messages(connections=conns)
        }
    assert texts == want and set(texts) == {"/quadlog/metadata", "/quadlog/columns"}
    assert json.loads(texts["/quadlog/columns"]) == read_quadlog_ros(bag_path).columns
    with pytest.raises(LogReadError, match=r"topic '/quadlog/pose' has type .*PoseStamped"):
        read_bag(bag_path, (), texts=("/quadlog/pose",))
