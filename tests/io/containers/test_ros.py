"""ROS log readers (MCAP, ROS 1 bag, rosbag2): counts, edge cases, decoding, fast path.

Real files come from ``../shared/data`` (skipped when absent); the project's own writers and
rosbags' serialisers provide synthetic inputs in ``tmp_path``.
"""

from __future__ import annotations

import hashlib
import json
import sqlite3
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader
from rosbags.typesys import Stores, get_typestore

from quadlog.io.containers import _decode as rd
from quadlog.io.containers.bag import read_bag, scan_bag
from quadlog.io.containers.mcap import read_mcap, scan_mcap
from quadlog.io.containers.rosbag2 import read_rosbag2, scan_rosbag2
from quadlog.io.errors import LogReadError
from quadlog.io.raw import RawLog
from tests.paths import SHARED_DATA

DATA = SHARED_DATA
NO_DATA = "../shared/data (the project's shared test logs) is not present"
BLACKBIRD = DATA / "flights/blackbird/mcap/clover_yawForward_5p0_test_zstd"
BLACKBIRD_MCAP = BLACKBIRD / "clover_yawForward_5p0_test_zstd.mcap"
VARIANTS = DATA / "bags/mcap_variants"
TRUNCATED = VARIANTS / "waypoint_example_chunked_zstd_truncated.mcap"
ROTORS_BAG = DATA / "bags/ros1_rotors/waypoint_example.bag"

Reader = Callable[..., RawLog]


def need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(NO_DATA)
    return path


# -- the units under ../shared/data and what each must do ---------------------------------------
def _units() -> list[tuple[str, Path]]:
    """(reader kind, path) for every file and directory under bags/ and the Blackbird MCAPs.

    A rosbag2 directory is one unit (its metadata.yaml and storage files are not units of
    their own, but a .db3 or .mcap storage file is also read alone).
    """
    if not DATA.is_dir():
        return []
    out: list[tuple[str, Path]] = []
    roots = [DATA / "bags", DATA / "flights/blackbird/mcap"]
    bag2_dirs = {p.parent for root in roots for p in root.rglob("metadata.yaml")}
    for p in sorted(x for root in roots for x in [root, *root.rglob("*")]):
        if p.is_dir():
            out.append(("rosbag2", p))
        elif p.suffix == ".bag":
            out.append(("bag", p))
        elif p.suffix == ".mcap":
            out.append(("mcap", p))
        elif p.name != "metadata.yaml" or p.parent not in bag2_dirs:
            out.append(("rosbag2", p))  # .db3 storage files, and everything else
    return out


UNITS = _units()
READERS: dict[str, tuple[Reader, Reader]] = {
    "mcap": (scan_mcap, read_mcap),
    "bag": (scan_bag, read_bag),
    "rosbag2": (scan_rosbag2, read_rosbag2),
}

# Units that must be refused, with a word the reason must contain.
REFUSED = {
    "bags/ros1_rosbagjs/empty-file.bag": "file is empty",
}
# Units listed by a scan (their topics and counts, as `quadlog info` shows them) whose messages
# cannot be decoded: reading them is refused with a reason naming the encoding and the ones
# quadlog decodes.
DECODE_REFUSED = {
    "bags/ros2_rosbag2/rosbag2_tests/resources/mcap/wrong_rmw_test": "wrong_format",
    "bags/ros2_rosbag2/rosbag2_tests/resources/sqlite3/wrong_rmw_test": "wrong_format",
    "bags/ros2_rosbag2/rosbag2_tests/resources/mcap/wrong_rmw_test/wrong_rmw_test_0.mcap": (
        "wrong_format"
    ),
}


def _expected_refusal(rel: str, path: Path) -> str | None:
    if rel in REFUSED:
        return REFUSED[rel]
    if path.is_dir() and not (path / "metadata.yaml").exists():
        return "no metadata.yaml"
    if path.is_file() and path.suffix not in (".bag", ".mcap", ".db3"):
        return "not a rosbag2 bag"
    return None


def _mcap_counts(path: Path) -> dict[str, int]:
    """Per-topic counts from the file's own statistics (mcap library), else from its stream."""
    with path.open("rb") as fh:
        try:
            summary = make_reader(fh).get_summary()
        except Exception:  # truncated: no footer
            summary = None
        if summary is not None and summary.statistics is not None:
            out: Counter[str] = Counter()
            for cid, ch in summary.channels.items():
                out[ch.topic] += summary.statistics.channel_message_counts.get(cid, 0)
            return dict(out)
        fh.seek(0)
        topics: dict[int, str] = {}
        counts: Counter[str] = Counter()
        try:
            for rec in StreamReader(fh).records:
                if isinstance(rec, Channel):
                    topics[rec.id] = rec.topic
                elif isinstance(rec, Message):
                    counts[topics[rec.channel_id]] += 1
        except Exception:  # the end of a truncated file
            pass
        return {t: counts[t] for t in topics.values()}


def _bag_counts(path: Path) -> dict[str, int]:
    from rosbags.rosbag1 import Reader

    out: Counter[str] = Counter()
    with Reader(path) as reader:
        for conn in reader.connections:
            out[conn.topic] += conn.msgcount
    return dict(out)


def _metadata_counts(path: Path) -> dict[str, int]:
    from ruamel.yaml import YAML

    info = YAML(typ="safe").load((path / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"
    ]
    out: Counter[str] = Counter()
    for entry in info["topics_with_message_count"]:
        out[entry["topic_metadata"]["name"]] += entry["message_count"]
    return dict(out)


def _sqlite_counts(path: Path) -> dict[str, int]:
    db = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro&immutable=1", uri=True)
    try:
        names = dict(db.execute("SELECT id, name FROM topics"))
        counts = dict(db.execute("SELECT topic_id, COUNT(*) FROM messages GROUP BY topic_id"))
    finally:
        db.close()
    return {name: counts.get(tid, 0) for tid, name in names.items()}


def _own_counts(kind: str, path: Path) -> dict[str, int]:
    if kind == "bag":
        return _bag_counts(path)
    if kind == "mcap" or path.suffix == ".mcap":
        return _mcap_counts(path)
    if path.suffix == ".db3":
        return _sqlite_counts(path)
    return _metadata_counts(path)


@pytest.mark.slow
@pytest.mark.data
@pytest.mark.parametrize(
    ("kind", "path"),
    UNITS or [pytest.param("", Path(), marks=pytest.mark.skip(reason=NO_DATA))],
    ids=[p.relative_to(DATA).as_posix() for _, p in UNITS] or None,
)
def test_every_shared_file_loads_with_its_own_counts_or_is_refused(kind: str, path: Path) -> None:
    rel = path.relative_to(DATA).as_posix()
    scan, read = READERS[kind]
    refusal = _expected_refusal(rel, path)
    if refusal is not None:
        for fn in (scan, read):
            with pytest.raises(LogReadError) as info:
                fn(path)
            assert path.name in str(info.value)
            assert refusal in info.value.reason
            assert "\n" not in str(info.value)
        return
    expected = _own_counts(kind, path)
    if rel in DECODE_REFUSED:
        assert {t.topic: t.count for t in scan(path).topics} == expected
        with pytest.raises(LogReadError) as info:
            read(path)
        assert DECODE_REFUSED[rel] in info.value.reason and "supported: cdr" in info.value.reason
        assert "\n" not in str(info.value)
        return
    scanned = scan(path)
    log = read(path)
    for raw in (scanned, log):
        assert {t.topic: t.count for t in raw.topics} == expected
        assert raw.duration_s >= 0.0
    assert sum(expected.values()) == log.message_count()
    # every message counted was read, and every decoded series has all of them
    assert log.metadata["messages_read"] == {
        t: n for t, n in expected.items() if t in log.metadata["messages_read"]
    }
    for topic, series in log.series.items():
        assert len(series) == expected[topic], topic
        assert len(series.log_time_ns) == len(series)
        assert series.msgtype.count("/") == 2  # pkg/msg/Type, ROS 1 too
    undecoded = [t.topic for t in log.topics if t.topic not in log.series]
    if undecoded:  # one warning names them all
        named = [w for w in log.warnings if "could not be decoded" in w]
        assert len(named) == 1 and all(t in named[0] for t in undecoded)


@pytest.mark.data
def test_rosbag2_qos_mismatch_bags_are_read_completely() -> None:
    """rosbags' reader matches storage connections by QoS and misses these; ours does not."""
    from rosbags.rosbag2 import Reader

    dirs = [
        DATA / "bags/ros2_rosbag2/rosbag2_py/test/resources" / d
        for d in ("mcap/convert_a", "sqlite3/convert_a", "mcap/talker", "sqlite3/talker")
    ] + [DATA / "bags/ros2_rosbag2/rosbag2_transport/test/resources/sqlite3/rewriter_b"]
    need(dirs[0])
    missed = 0
    for d in dirs:
        stated = _metadata_counts(d)
        with Reader(d) as reader:
            theirs = sum(1 for _ in reader.messages())
        log = read_rosbag2(d)
        assert log.metadata["messages_read"] == stated, d
        assert not [w for w in log.warnings if "differ" in w]
        for topic, series in log.series.items():
            assert len(series) == stated[topic]
        missed += sum(stated.values()) - theirs
    assert missed >= 20 + 150  # the quirk this path exists for is real


@pytest.mark.data
def test_truncated_mcap_reads_its_readable_prefix_with_a_warning() -> None:
    need(TRUNCATED)
    for fn in (scan_mcap, read_mcap):
        log = fn(TRUNCATED)
        assert log.message_count() == 2338
        (warning,) = [w for w in log.warnings if "truncated" in w]
        lost = int(warning.split("the last ")[1].split(" bytes")[0])
        assert 0 < lost < TRUNCATED.stat().st_size
        assert "readable prefix" in warning
    assert sum(len(s) for s in log.series.values()) == 2338
    # the prefix decodes to the same values as the complete file
    full = read_mcap(VARIANTS / "waypoint_example_chunked_zstd.mcap")
    for topic, series in log.series.items():
        ref = full.series[topic]
        n = len(series)
        assert np.array_equal(series.stamp_ns, ref.stamp_ns[:n])
        for name, values in series.fields.items():
            assert np.array_equal(values, ref.fields[name][:n], equal_nan=True)


@pytest.mark.data
@pytest.mark.parametrize(
    ("reader", "rel"),
    [
        (read_bag, "bags/ros1_rosbagjs/no-messages.bag"),
        (read_rosbag2, "bags/ros2_rosbag2/ros2bag/test/resources/empty_bag"),
        (read_rosbag2, "bags/ros2_rosbag2/ros2bag/test/resources/empty_bag/empty_bag_0.db3"),
        (scan_rosbag2, "bags/ros2_rosbag2/ros2bag/test/resources/empty_bag"),
    ],
)
def test_empty_bags_have_zero_duration_not_negative(reader: Reader, rel: str) -> None:
    log = reader(need(DATA / rel))
    assert log.duration_s == 0.0
    assert log.start_ns is None and log.end_ns is None
    assert log.message_count() == 0
    assert all(len(s) == 0 for s in log.series.values())


@pytest.mark.data
def test_bag_with_several_connections_per_topic_sums_them() -> None:
    log = scan_bag(need(DATA / "bags/ros1_rosbagjs/example.bag"))
    rosout = log.topic_info("/rosout")
    tf = log.topic_info("/tf")
    assert rosout is not None and (rosout.count, rosout.connections) == (10, 3)
    assert tf is not None and (tf.count, tf.connections) == (2688, 2)
    assert tf.msgtype == "tf/msg/tfMessage"


@pytest.mark.data
def test_same_flight_decodes_identically_from_bag_ros1_mcap_and_rosbag2() -> None:
    """waypoint_example as ROS 1 bag, ros1-profile MCAPs (first 12 s), rosbag2 zstd messages."""
    bag = read_bag(need(ROTORS_BAG))
    zstdmsg = VARIANTS / "waypoint_example_ros2_mcap_zstdmsg"
    before = _fingerprint(zstdmsg)
    rosbag2 = read_rosbag2(zstdmsg)
    # opened read-only, nothing created (test_inputs_are_opened_read_only's check for this
    # bag, made here where it is read anyway: reading it takes ~2.5 s of CPU)
    assert _fingerprint(zstdmsg) == before
    variants = [
        read_mcap(VARIANTS / f"waypoint_example_{v}.mcap")
        for v in ("chunked_lz4", "chunked_zstd", "chunked_none", "unchunked")
    ] + [read_mcap(VARIANTS / "waypoint_example_chunked_lz4_noindex_nosummary.mcap")]
    for topic in ("/ground_truth/pose", "/ground_truth/twist", "/motors"):
        ref = bag.series[topic]
        assert ref.stamp_source == "header"
        for other in [rosbag2, *variants]:
            s = other.series[topic]
            n = len(s)
            assert n > 1000
            assert s.msgtype == ref.msgtype
            assert np.array_equal(s.stamp_ns, ref.stamp_ns[:n])
            assert np.array_equal(s.log_time_ns, ref.log_time_ns[:n])
            assert list(s.fields) == list(ref.fields)
            for name in ref.fields:
                assert np.array_equal(s.fields[name], ref.fields[name][:n]), (topic, name)
    pose = bag.series["/ground_truth/pose"]
    from rosbags.highlevel import AnyReader

    with AnyReader([ROTORS_BAG]) as reader:
        conns = [c for c in reader.connections if c.topic == "/ground_truth/pose"]
        conn, _, data = next(reader.messages(connections=conns))
        first: Any = reader.deserialize(data, conn.msgtype)
    assert pose.frame_id == first.header.frame_id != ""
    assert pose.fields["pose.orientation.w"][0] == first.pose.orientation.w
    assert list(pose.fields)[:3] == ["pose.position.x", "pose.position.y", "pose.position.z"]
    z = pose.field("pose.position.z")
    assert 0.09 < z.min() < 0.11 and 1.05 < z.max() < 1.1  # MANIFEST: z [0.1, 1.09] m


# -- decoded values -----------------------------------------------------------------------------
@pytest.mark.data
def test_blackbird_values_match_an_independent_decoder() -> None:
    """mcap_ros2's own CDR decoder agrees with ours on every field of every message."""
    from mcap_ros2.decoder import DecoderFactory

    log = read_mcap(need(BLACKBIRD_MCAP))
    got: dict[str, list[Any]] = {t: [] for t in log.series}
    with BLACKBIRD_MCAP.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, channel, _, msg in reader.iter_decoded_messages():
            got[channel.topic].append(msg)
    imu = log.series["/blackbird/imu"]
    msgs = got["/blackbird/imu"]
    assert imu.field("linear_acceleration.z").tolist() == [m.linear_acceleration.z for m in msgs]
    assert imu.field("orientation_covariance[4]").tolist() == [
        m.orientation_covariance[4] for m in msgs
    ]
    pose = log.series["/blackbird/pose"]
    msgs = got["/blackbird/pose"]
    assert pose.field("pose.orientation.w").tolist() == [m.pose.orientation.w for m in msgs]
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in msgs]
    assert pose.stamp_ns.tolist() == stamps
    assert pose.frame_id == msgs[0].header.frame_id
    thrust = log.series["/blackbird/thrust"]
    assert thrust.field("vector.z").tolist() == [m.vector.z for m in got["/blackbird/thrust"]]
    assert np.median(thrust.field("vector.z")) < -5.0  # body z down: thrust [0, 0, -T]


@pytest.fixture(scope="module")
def own_files(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, Path, Path]:
    from quadlog.io import write_bag, write_mcap
    from quadlog.sim import load_scenario, simulate

    log = simulate(load_scenario("test3"), "wso", seed=0, duration=2.0).log
    tmp = tmp_path_factory.mktemp("own")
    write_mcap(log, tmp / "flight.mcap")
    write_bag(log, tmp / "flight.bag")
    return log, tmp / "flight.mcap", tmp / "flight.bag"


def test_own_mcap_and_bag_decode_to_the_logs_values(own_files: tuple[Any, Path, Path]) -> None:
    from quadlog.conventions import ned_to_enu

    log, mcap_path, bag_path = own_files
    stamps = log.meta.start_time_ns + np.rint(log.t * 1e9).astype(np.int64)
    enu = ned_to_enu(log.p)
    for raw in (read_mcap(mcap_path), read_bag(bag_path)):
        pose = raw.series["/quadlog/pose"]
        assert pose.msgtype == "geometry_msgs/msg/PoseStamped"
        assert pose.frame_id == "map"
        assert np.array_equal(pose.field("pose.position.x"), enu[:, 0])
        assert np.array_equal(pose.field("pose.position.z"), enu[:, 2])
        assert np.max(np.abs(pose.stamp_ns - stamps)) <= 1
        assert pose.stamp_source == "header"
        rotors = raw.series["/quadlog/rotor_speeds"]
        assert np.array_equal(rotors.field("velocity[3]"), log["rotor_speed_4"])
        setpoint = raw.series["/quadlog/setpoint"]
        name = "points[0].transforms[0].translation.x"
        p_d = np.stack([log["p_d_x"], log["p_d_y"], log["p_d_z"]], axis=1)
        assert np.array_equal(setpoint.field(name), ned_to_enu(p_d)[:, 0])
        thrust = raw.series["/quadlog/thrust"]
        assert np.array_equal(thrust.field("wrench.force.z"), log["thrust"])
        assert not raw.warnings


# -- the fast path ------------------------------------------------------------------------------
def _topic_payloads(path: Path, topic: str) -> tuple[rd.RawMessages, Any, rd.Kind]:
    """Raw payloads of one topic (read independently of our reader) and its resolved type."""
    lib = rd.TypeLibrary()
    if path.suffix == ".bag":
        from rosbags.rosbag1 import Reader

        with Reader(path) as reader:
            conns = [c for c in reader.connections if c.topic == topic]
            items = list(reader.messages(connections=conns))
            resolved = lib.resolve(conns[0].msgtype, "ros1msg", conns[0].msgdef.data, True)
        payloads = [data for _, _, data in items]
        raw = rd.RawMessages.from_payloads(payloads, [stamp for _, stamp, _ in items])
        return raw, resolved, "ros1"
    with path.open("rb") as fh:
        found = [(s, m) for s, _, m in make_reader(fh).iter_messages(topics=[topic])]
    schema = found[0][0]
    assert schema is not None
    resolved = lib.resolve(schema.name, schema.encoding, schema.data.decode(), False)
    raw = rd.RawMessages.from_payloads([m.data for _, m in found], [m.log_time for _, m in found])
    return raw, resolved, "cdr"


def _assert_fast_equals_general(raw: rd.RawMessages, resolved: Any, kind: rd.Kind) -> rd.Decoded:
    fast = rd.decode_fast(resolved, kind, raw)
    assert fast is not None and fast.fast
    general = rd.decode_general(resolved, kind, list(raw.payloads()))
    assert not general.fast
    assert rd.same(fast, general)
    return fast


@pytest.mark.data
@pytest.mark.parametrize(
    "topic", ["/blackbird/pose", "/blackbird/vel", "/blackbird/imu", "/blackbird/thrust"]
)
def test_fast_path_equals_general_decoder_on_blackbird(topic: str) -> None:
    log = read_mcap(need(BLACKBIRD_MCAP), topics=[topic])
    raw, resolved, kind = _topic_payloads(BLACKBIRD_MCAP, topic)
    fast = _assert_fast_equals_general(raw, resolved, kind)
    series = log.series[topic]
    assert list(series.fields) == list(fast.fields)
    for name, values in fast.fields.items():
        assert series.fields[name].tobytes() == values.tobytes()


OWN_FAST_TOPICS = [
    "/quadlog/pose",
    "/quadlog/velocity",
    "/quadlog/imu",
    "/quadlog/thrust",
    "/quadlog/wind_truth",
]


@pytest.mark.parametrize("which", ["mcap", "bag"])
def test_fast_path_equals_general_decoder_on_own_files(
    own_files: tuple[Any, Path, Path], which: str
) -> None:
    _, mcap_path, bag_path = own_files
    path = mcap_path if which == "mcap" else bag_path
    log = (read_mcap if which == "mcap" else read_bag)(path)
    for topic in OWN_FAST_TOPICS:
        raw, resolved, kind = _topic_payloads(path, topic)
        fast = _assert_fast_equals_general(raw, resolved, kind)
        for name, values in fast.fields.items():
            assert log.series[topic].fields[name].tobytes() == values.tobytes()
    # variable-length types (strings and sequences) are on the fast path too
    for topic in ("/quadlog/rotor_speeds", "/quadlog/setpoint"):
        raw, resolved, kind = _topic_payloads(path, topic)
        fast = _assert_fast_equals_general(raw, resolved, kind)
        for name, values in fast.fields.items():
            assert log.series[topic].fields[name].tobytes() == values.tobytes()


def _odometry(store: Any, i: int, frame: str, child: str) -> Any:
    """An Odometry of either ROS version with awkward floats (NaN, -0.0, subnormal, huge)."""
    t = store.types
    vec = t["geometry_msgs/msg/Vector3"]
    pose = t["geometry_msgs/msg/Pose"](
        position=t["geometry_msgs/msg/Point"](x=float(i), y=-0.0, z=np.nan),
        orientation=t["geometry_msgs/msg/Quaternion"](x=1e-310, y=-1e308, z=0.5, w=i / 7),
    )
    twist = t["geometry_msgs/msg/Twist"](
        linear=vec(x=1.0, y=2.0, z=3.0), angular=vec(x=i, y=0, z=0)
    )
    stamp = t["builtin_interfaces/msg/Time"](sec=1_700_000_000 + i, nanosec=999_999_999 - i)
    header = t["std_msgs/msg/Header"]
    ros1 = store.fielddefs["std_msgs/msg/Header"][1][0][0] == "seq"
    hdr = (
        header(seq=i, stamp=stamp, frame_id=frame) if ros1 else header(stamp=stamp, frame_id=frame)
    )
    cov = np.arange(36, dtype=np.float64) * (i + 1)
    return t["nav_msgs/msg/Odometry"](
        header=hdr,
        child_frame_id=child,
        pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov),
        twist=t["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=-cov),
    )


@pytest.mark.parametrize("kind", ["cdr", "ros1"])
def test_fast_path_alignment_with_every_string_length(kind: rd.Kind) -> None:
    """Odometry with frame ids of 0-17 characters: every CDR padding case, mixed in one topic."""
    ros1 = kind == "ros1"
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
    msgtype = "nav_msgs/msg/Odometry"
    mixed = [_odometry(store, i, "f" * (i % 18), "c" * ((5 * i) % 11)) for i in range(60)]
    fixed = [_odometry(store, i, "odom", "base_link") for i in range(60, 90)]
    payloads = [bytes(serialize(m, msgtype)) for m in mixed + fixed]
    text = store.generate_msgdef(msgtype, ros_version=1 if ros1 else 2)[0]
    resolved = rd.TypeLibrary().resolve(msgtype, "ros1msg" if ros1 else "ros2msg", text, ros1)
    # two buffers: variable-length messages (gathered), fixed-length ones (one strided view)
    raw = rd.RawMessages.from_payloads(payloads[:60], list(range(60)))
    raw.extend(rd.RawMessages.from_payloads(payloads[60:], list(range(60, 90))))
    fast = _assert_fast_equals_general(raw, resolved, kind)
    assert fast.frame_id == "" and fast.frame_id_varies
    assert fast.stamp_ns is not None
    assert fast.stamp_ns[5] == 1_700_000_005 * 10**9 + 999_999_994
    assert np.isnan(fast.fields["pose.pose.position.z"]).all()
    assert fast.fields["twist.covariance[35]"][2] == -35.0 * 3
    assert np.signbit(fast.fields["pose.pose.position.y"]).all()  # -0.0 kept
    single = rd.RawMessages.from_payloads(payloads[60:], list(range(30)))
    one = _assert_fast_equals_general(single, resolved, kind)
    assert one.frame_id == "odom" and not one.frame_id_varies


def test_fast_path_falls_back_on_layouts_it_does_not_cover() -> None:
    store = get_typestore(Stores.ROS2_HUMBLE)
    msgtype = "nav_msgs/msg/Odometry"
    text = store.generate_msgdef(msgtype, ros_version=2)[0]
    resolved = rd.TypeLibrary().resolve(msgtype, "ros2msg", text, False)
    msgs = [_odometry(store, i, "odom", "base") for i in range(5)]
    big_endian = [bytes(store.serialize_cdr(m, msgtype, little_endian=False)) for m in msgs]
    raw = rd.RawMessages.from_payloads(big_endian, list(range(5)))
    assert rd.decode_fast(resolved, "cdr", raw) is None
    decoded = rd.decode(resolved, "cdr", raw)
    assert not decoded.fast
    assert decoded.fields["pose.pose.orientation.w"].tolist() == [i / 7 for i in range(5)]


# -- other encodings, errors, read-only -----------------------------------------------------------
def test_json_mcap(tmp_path: Path) -> None:
    from mcap.writer import Writer

    path = tmp_path / "json.mcap"
    with path.open("wb") as fh:
        writer = Writer(fh)
        writer.start(profile="", library="test")
        sid = writer.register_schema("geometry_msgs/PoseStamped", "jsonschema", b"{}")
        cid = writer.register_channel("/pose", "json", sid)
        nid = writer.register_channel("/note", "json", 0)
        for i in range(4):
            msg = {
                "header": {"stamp": {"sec": 10 + i, "nsec": 5}, "frame_id": "map"},
                "pose": {"position": {"x": i * 0.5, "y": i, "z": 1}, "flag": i % 2 == 0},
                "label": "text",
                "samples": [1.0, 2.0 * i],
            }
            writer.add_message(cid, log_time=100 + i, data=json.dumps(msg).encode(), publish_time=0)
            value = json.dumps({"value": i}).encode()
            writer.add_message(nid, log_time=200 + i, data=value, publish_time=0)
        writer.finish()  # type: ignore[no-untyped-call]
    log = read_mcap(path)
    pose = log.series["/pose"]
    assert pose.msgtype == "geometry_msgs/msg/PoseStamped"
    assert pose.stamp_ns.tolist() == [(10 + i) * 10**9 + 5 for i in range(4)]
    assert pose.frame_id == "map" and pose.stamp_source == "header"
    assert pose.field("pose.position.x").tolist() == [0.0, 0.5, 1.0, 1.5]
    assert pose.fields["pose.position.y"].dtype == np.int64
    assert pose.fields["pose.flag"].tolist() == [True, False, True, False]
    assert pose.field("samples[1]").tolist() == [0.0, 2.0, 4.0, 6.0]
    assert "label" not in pose.fields
    notes = log.series["/note"]
    assert notes.stamp_source == "log_time" and notes.stamp_ns.tolist() == [200, 201, 202, 203]
    assert notes.fields["value"].tolist() == [0, 1, 2, 3]
    assert [t.encoding for t in log.topics] == ["json", "json"]


def test_bad_inputs_raise_log_read_error_only(tmp_path: Path) -> None:
    text = tmp_path / "notes.mcap"
    text.write_text("hello\n")
    other = tmp_path / "notes.txt"
    other.write_text("hello\n")
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(b"\x89MCAP0\r\n\x01\x05")
    cases: list[tuple[Reader, Path, str]] = [
        (read_mcap, text, "not an MCAP file"),
        (read_mcap, empty, "file is empty"),
        (read_mcap, cut, "no complete header"),
        (read_mcap, tmp_path / "missing.mcap", "does not exist"),
        (read_mcap, tmp_path, "directory"),
        (read_bag, text, "not a ROS 1 bag"),
        (read_bag, empty, "file is empty"),
        (read_rosbag2, tmp_path, "no metadata.yaml"),
        (scan_rosbag2, other, "not a rosbag2 bag"),
    ]
    bad_meta = tmp_path / "bag2"
    bad_meta.mkdir()
    (bad_meta / "metadata.yaml").write_text("rosbag2_bagfile_information: {version: 5}\n")
    cases.append((read_rosbag2, bad_meta, "metadata.yaml"))
    bad_db = tmp_path / "x.db3"
    bad_db.write_bytes(b"not sqlite at all, just bytes" * 4)
    cases.append((read_rosbag2, bad_db, "not an sqlite3 database"))
    for reader, path, reason in cases:
        with pytest.raises(LogReadError) as info:
            reader(path)
        assert reason in info.value.reason, (path, info.value.reason)
        assert str(path) == info.value.path


@pytest.mark.data
def test_topic_selection() -> None:
    log = read_mcap(need(BLACKBIRD_MCAP), topics=["/blackbird/imu", "/nope"])
    assert list(log.series) == ["/blackbird/imu"]
    assert log.warnings == ["requested topics not in the log: /nope"]
    log = read_rosbag2(BLACKBIRD, topics=["/blackbird/imu"])
    assert list(log.series) == ["/blackbird/imu"]
    assert [t.count for t in log.topics] == [3000] * 4  # all topics are still listed


def _fingerprint(path: Path) -> dict[str, tuple[int, str]]:
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    return {
        str(p): (p.stat().st_mtime_ns, hashlib.sha256(p.read_bytes()).hexdigest()) for p in files
    }


@pytest.mark.data
@pytest.mark.parametrize(
    ("reader", "rel"),
    [
        (read_mcap, BLACKBIRD_MCAP.relative_to(DATA).as_posix()),
        (read_mcap, "bags/mcap_variants/waypoint_example_chunked_zstd_truncated.mcap"),
        (read_bag, "bags/ros1_rotors/waypoint_example.bag"),
        (read_rosbag2, "bags/ros2_rosbag2/ros2bag/test/resources/empty_bag"),
        (read_rosbag2, "bags/ros2_rosbag2/rosbag2_py/test/resources/sqlite3/wbag"),
        # bags/mcap_variants/waypoint_example_ros2_mcap_zstdmsg: checked in
        # test_same_flight_decodes_identically_from_bag_ros1_mcap_and_rosbag2
    ],
)
def test_inputs_are_opened_read_only(reader: Reader, rel: str) -> None:
    path = need(DATA / rel)
    directory = path if path.is_dir() else path.parent
    before = _fingerprint(directory)
    reader(path)
    assert _fingerprint(directory) == before  # nothing changed, nothing created (-shm, -wal)


@pytest.mark.data
def test_service_events_and_wrong_definitions_still_decode() -> None:
    """Service-event schemas hold the .srv text; a sqlite bag holds unusable definitions."""
    resources = DATA / "bags/ros2_rosbag2/rosbag2_tests/resources/mcap"
    log = read_rosbag2(need(resources / "bag_with_topics_and_service_events"))
    events = log.series["/test_service1/_service_event"]
    assert set(events.fields["info.event_type"].tolist()) <= {0, 1, 2, 3}  # ServiceEventInfo
    assert events.fields["info.sequence_number"].tolist() == [1, 1, 2, 2]
    assert "request" in log.metadata["skipped_fields"]["/test_service1/_service_event"]
    talker = DATA / "bags/ros2_rosbag2/rosbag2_py/test/resources"
    from_sqlite = read_rosbag2(talker / "sqlite3/talker")
    from_mcap = read_rosbag2(talker / "mcap/talker")  # has the right definitions
    assert any("standard definition" in w for w in from_sqlite.warnings)
    a, b = from_sqlite.series["/rosout"], from_mcap.series["/rosout"]
    assert list(a.fields) == list(b.fields) == ["stamp.sec", "stamp.nanosec", "level", "line"]
    for name in a.fields:
        assert np.array_equal(a.fields[name], b.fields[name])


@pytest.mark.data
def test_damaged_index_or_summary(tmp_path: Path) -> None:
    """A bag cut before its index is refused; an MCAP with a broken summary is streamed."""
    cut = tmp_path / "cut.bag"
    cut.write_bytes(need(ROTORS_BAG).read_bytes()[:-5000])
    with pytest.raises(LogReadError, match="index"):
        read_bag(cut)
    data = bytearray((VARIANTS / "waypoint_example_chunked_zstd.mcap").read_bytes())
    footer = len(data) - 8 - 29
    summary = int.from_bytes(data[footer + 9 : footer + 17], "little")
    data[summary + 1 : summary + 9] = b"\xff" * 8  # the first summary record's length
    broken = tmp_path / "broken_summary.mcap"
    broken.write_bytes(bytes(data))
    log = read_mcap(broken)
    assert any("summary is unreadable" in w for w in log.warnings)
    assert log.metadata["summary"] is False
    assert {t.topic: t.count for t in log.topics} == _mcap_counts(
        VARIANTS / "waypoint_example_chunked_zstd.mcap"
    )
    assert sum(len(s) for s in log.series.values()) == 4098


def test_a_log_cut_before_its_first_message_says_it_is_truncated(tmp_path: Path) -> None:
    from quadlog.io.errors import LogReadError
    from quadlog.io.ingest import open_log
    from quadlog.io.writers.ros import write_mcap
    from quadlog.sim import load_scenario, simulate

    full = tmp_path / "full.mcap"
    write_mcap(simulate(load_scenario("hover"), "wso", seed=0, duration=5.0).log, full)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full.read_bytes()[:3000])  # header and schemas, no complete chunk
    with pytest.raises(
        LogReadError,
        match=r"log: file is truncated: the last \d+ b.*; in what was read, no pose topic",
    ):
        open_log(cut, cache=False)


def _rosbag2_of(path: Path, n: int, storage: str, fmt: str = "cdr") -> Path:
    """A rosbag2 bag (rosbags' writer) of ``n`` std_msgs/String on /chatter at 1..n ms."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = get_typestore(Stores.ROS2_HUMBLE)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=8, storage_plugin=plugin) as w:
        conn = w.add_connection(
            "/chatter", "std_msgs/msg/String", typestore=store, serialization_format=fmt
        )
        for i in range(n):
            msg = store.types["std_msgs/msg/String"](data=f"hello {i}")
            w.write(conn, (i + 1) * 1_000_000, store.serialize_cdr(msg, "std_msgs/msg/String"))
    return path


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_rosbag2_counts_and_times_are_the_storage_files_not_metadata_yaml(
    storage: str, tmp_path: Path
) -> None:
    """A metadata.yaml claiming 99 messages (and another span) on a topic that holds 10 is
    listed as 10 with the storage's span, and one warning each says the metadata disagrees."""
    bag = _rosbag2_of(tmp_path / "bag", 10, storage)
    meta = bag / "metadata.yaml"
    text = meta.read_text()
    assert "message_count: 10" in text and "nanoseconds_since_epoch: 1000000" in text
    text = text.replace("message_count: 10", "message_count: 99")
    text = text.replace("nanoseconds_since_epoch: 1000000", "nanoseconds_since_epoch: 5")
    meta.write_text(text)
    for raw in (scan_rosbag2(bag), read_rosbag2(bag)):
        assert [(t.topic, t.count) for t in raw.topics] == [("/chatter", 10)]
        assert (raw.start_ns, raw.end_ns) == (1_000_000, 10_000_000)
        (counts,) = [w for w in raw.warnings if "message counts" in w]
        assert "/chatter (99 in metadata.yaml, 10 stored)" in counts
        (span,) = [w for w in raw.warnings if "time span" in w]
        assert "(5, 9000005) stated, (1000000, 10000000) stored" in span
    assert len(read_rosbag2(bag).series["/chatter"]) == 10


def test_a_rosbag2_bag_in_another_serialisation_is_listed_and_refused_for_decoding(
    tmp_path: Path,
) -> None:
    bag = _rosbag2_of(tmp_path / "bag", 4, "sqlite3", fmt="protobuf")
    assert [(t.topic, t.count, t.encoding) for t in scan_rosbag2(bag).topics] == [
        ("/chatter", 4, "protobuf")
    ]
    with pytest.raises(LogReadError) as info:
        read_rosbag2(bag)
    assert "unsupported serialization format 'protobuf' (topics /chatter)" in info.value.reason
    assert "supported: cdr" in info.value.reason
