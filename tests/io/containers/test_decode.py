"""The compiled fast path of the ROS decoder against the general (rosbags) decoder, bitwise.

Messages are serialised with rosbags' own serialisers (ROS 2 CDR and ROS 1) and decoded both
ways; the awkward cases are mixed into one topic: empty arrays, names of different lengths
(CDR padding after strings), several points and transforms, NaN and -0.0, sequences whose
length differs between messages, several buffers.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from quadlog.io.containers import _decode as rd
from tests.io.containers.rosmsgs import header as _header
from tests.io.containers.rosmsgs import store as _store

KINDS = ["cdr", "ros1"]


def _raw(store: Any, kind: str, msgtype: str, msgs: list[Any], split: int = 0) -> Any:
    ser = store.serialize_ros1 if kind == "ros1" else store.serialize_cdr
    payloads = [bytes(ser(m, msgtype)) for m in msgs]
    text = store.generate_msgdef(msgtype, ros_version=1 if kind == "ros1" else 2)[0]
    resolved = rd.TypeLibrary().resolve(
        msgtype, "ros1msg" if kind == "ros1" else "ros2msg", text, kind == "ros1"
    )
    cut = split or len(payloads)
    raw = rd.RawMessages.from_payloads(payloads[:cut], list(range(cut)))
    if cut < len(payloads):
        raw.extend(rd.RawMessages.from_payloads(payloads[cut:], list(range(cut, len(payloads)))))
    return raw, resolved


def _check(raw: Any, resolved: Any, kind: Any, fields: Any = None) -> rd.Decoded:
    fast = rd.decode_fast(resolved, kind, raw, fields)
    assert fast is not None and fast.fast
    general = rd.decode_general(resolved, kind, list(raw.payloads()))
    assert not general.fast
    want = rd.select_fields(general, fields)
    assert rd.same(fast, want)
    assert list(fast.fields) == list(want.fields)
    assert fast.skipped == general.skipped
    assert fast.frame_id_varies == general.frame_id_varies
    # and through decode(): the same result
    assert rd.same(rd.decode(resolved, kind, raw, fields=fields), want)
    return fast


def _joint_state(store: Any, i: int, n_velocity: int = 4, n_effort: int = 0) -> Any:
    names = ["rotor_" + "x" * ((i + j) % 6) for j in range(4)]
    velocity = np.array([i * 10.5, np.nan, -0.0, 1e-310, 7.0, 8.0][:n_velocity])
    return store.types["sensor_msgs/msg/JointState"](
        header=_header(store, i, "b" * (i % 9)),
        name=names,
        position=np.zeros(0),
        velocity=velocity,
        effort=np.arange(n_effort, dtype=np.float64) - i,
    )


@pytest.mark.parametrize("kind", KINDS)
def test_joint_state(kind: Any) -> None:
    store = _store(kind)
    msgs = [_joint_state(store, i, n_effort=2) for i in range(40)]
    raw, resolved = _raw(store, kind, "sensor_msgs/msg/JointState", msgs, split=17)
    fast = _check(raw, resolved, kind)
    assert list(fast.fields) == [f"velocity[{j}]" for j in range(4)] + ["effort[0]", "effort[1]"]
    assert np.isnan(fast.fields["velocity[1]"]).all()
    assert np.signbit(fast.fields["velocity[2]"]).all()
    assert fast.fields["velocity[0]"][3] == 31.5
    assert fast.frame_id_varies


@pytest.mark.parametrize("kind", KINDS)
def test_joint_state_lengths_that_vary(kind: Any) -> None:
    """A sequence whose length differs between messages is skipped, as the general decoder does."""
    store = _store(kind)
    msgs = [_joint_state(store, i, n_effort=i % 3) for i in range(30)]
    msgs += [_joint_state(store, i, n_velocity=3 + (i % 2), n_effort=1) for i in range(30, 34)]
    raw, resolved = _raw(store, kind, "sensor_msgs/msg/JointState", msgs)
    fast = _check(raw, resolved, kind)
    assert fast.fields == {}
    assert fast.skipped == ["velocity", "effort"]
    # names whose count varies: noted as skipped, values still decoded
    t = store.types
    varied = [
        t["sensor_msgs/msg/JointState"](
            header=_header(store, i, "base"),
            name=["n"] * (i % 4),
            position=np.full(2, float(i)),
            velocity=np.zeros(0),
            effort=np.zeros(0),
        )
        for i in range(12)
    ]
    raw, resolved = _raw(store, kind, "sensor_msgs/msg/JointState", varied)
    fast = _check(raw, resolved, kind)
    assert fast.skipped == ["name"] and list(fast.fields) == ["position[0]", "position[1]"]
    assert not fast.frame_id_varies and fast.frame_id == "base"


def _trajectory(store: Any, i: int, n_points: int, n_transforms: int, empty_acc: bool) -> Any:
    t = store.types
    vec = t["geometry_msgs/msg/Vector3"]
    quat = t["geometry_msgs/msg/Quaternion"]
    twist = t["geometry_msgs/msg/Twist"]
    tf = t["geometry_msgs/msg/Transform"]
    dur = t["builtin_interfaces/msg/Duration"](sec=i, nanosec=3 * i)
    points = [
        t["trajectory_msgs/msg/MultiDOFJointTrajectoryPoint"](
            transforms=[
                tf(vec(x=i + 0.25 * k, y=-0.0, z=np.nan if k else 1.0), quat(x=0, y=0, z=k, w=1))
                for k in range(n_transforms)
            ],
            velocities=[twist(linear=vec(x=1, y=2, z=p), angular=vec(x=0, y=0, z=i))],
            accelerations=[]
            if empty_acc
            else [twist(linear=vec(x=p, y=0, z=0), angular=vec(x=0, y=0, z=0))],
            time_from_start=dur,
        )
        for p in range(n_points)
    ]
    names = ["base" + "_" * (i % 5)]
    return t["trajectory_msgs/msg/MultiDOFJointTrajectory"](
        header=_header(store, i, "map"), joint_names=names, points=points
    )


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize(("points", "transforms", "empty_acc"), [(1, 1, False), (3, 2, True)])
def test_multidof_trajectory(kind: Any, points: int, transforms: int, empty_acc: bool) -> None:
    store = _store(kind)
    msgtype = "trajectory_msgs/msg/MultiDOFJointTrajectory"
    msgs = [_trajectory(store, i, points, transforms, empty_acc) for i in range(25)]
    raw, resolved = _raw(store, kind, msgtype, msgs, split=9)
    fast = _check(raw, resolved, kind)
    name = f"points[{points - 1}].transforms[{transforms - 1}].translation.x"
    assert fast.fields[name][4] == 4 + 0.25 * (transforms - 1)
    assert fast.fields["points[0].time_from_start.sec"].dtype == np.int32
    # only what a profile reads
    wanted = ("points[0].transforms[0].", "points[0].velocities[0].linear.")
    small = _check(raw, resolved, kind, wanted)
    assert len(small.fields) == 10


@pytest.mark.parametrize("kind", KINDS)
def test_multidof_point_count_that_varies_falls_back(kind: Any) -> None:
    store = _store(kind)
    msgtype = "trajectory_msgs/msg/MultiDOFJointTrajectory"
    msgs = [_trajectory(store, i, 1 + (i == 5), 1, False) for i in range(10)]
    raw, resolved = _raw(store, kind, msgtype, msgs)
    assert rd.decode_fast(resolved, kind, raw) is None
    decoded = rd.decode(resolved, kind, raw)
    assert not decoded.fast and decoded.skipped == ["points"]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize(
    "msgtype",
    [
        "nav_msgs/msg/Odometry",
        "sensor_msgs/msg/Imu",
        "geometry_msgs/msg/PoseStamped",
        "geometry_msgs/msg/TwistStamped",
        "geometry_msgs/msg/WrenchStamped",
        "geometry_msgs/msg/Vector3Stamped",
        "geometry_msgs/msg/TransformStamped",
        "geometry_msgs/msg/PoseWithCovarianceStamped",
        "geometry_msgs/msg/TwistWithCovarianceStamped",
        "std_msgs/msg/Float64",
        "std_msgs/msg/Float32",
    ],
)
def test_profile_types(kind: Any, msgtype: str) -> None:
    """Every type a shipped profile reads, with NaNs and frame ids of every padding length."""
    store = _store(kind)
    rng = np.random.default_rng(1)
    msgs = [_filled(store, msgtype, i, rng) for i in range(30)]
    raw, resolved = _raw(store, kind, msgtype, msgs, split=11)
    _check(raw, resolved, kind)


def _filled(store: Any, msgtype: str, i: int, rng: Any) -> Any:
    """A message of ``msgtype`` with random values (NaN in the first field of every 3rd)."""
    t = store.types
    count = [0]

    def build(typename: str, prefix: str) -> Any:
        kwargs = {}
        for fname, (node, detail) in store.fielddefs[typename][1]:
            if fname == "header" and detail == "std_msgs/msg/Header":
                kwargs[fname] = _header(store, i, "f" * ((i + len(prefix)) % 11))
            elif node == 2:
                kwargs[fname] = build(detail, prefix + fname + ".")
            elif node == 1 and detail[0] == "string":
                kwargs[fname] = "c" * (i % 7)
            elif node == 1:
                count[0] += 1
                v = float(rng.normal())
                kwargs[fname] = np.nan if count[0] == 1 and i % 3 == 0 else v
                if detail[0] != "float64" and detail[0] != "float32":
                    kwargs[fname] = i
            elif node == 3:
                kwargs[fname] = rng.normal(size=detail[1])
        return t[typename](**kwargs)

    return build(msgtype, "")


def test_attitude_target_ros1_and_cdr() -> None:
    """mavros AttitudeTarget (thrust role): not in the bundled stores; from its definition."""
    text = (
        "std_msgs/Header header\nuint8 type_mask\ngeometry_msgs/Quaternion orientation\n"
        "geometry_msgs/Vector3 body_rate\nfloat32 thrust\n"
    )
    for kind in KINDS:
        ros1 = kind == "ros1"
        resolved = rd.TypeLibrary().resolve(
            "mavros_msgs/msg/AttitudeTarget", "ros1msg" if ros1 else "ros2msg", text, ros1
        )
        store = resolved.store
        t = store.types
        msgs = [
            t["mavros_msgs/msg/AttitudeTarget"](
                header=_header(store, i, "x" * (i % 5)),
                type_mask=i % 256,
                orientation=t["geometry_msgs/msg/Quaternion"](x=0, y=0, z=0, w=1),
                body_rate=t["geometry_msgs/msg/Vector3"](x=i, y=np.nan, z=0),
                thrust=np.float32(0.1 * i),
            )
            for i in range(20)
        ]
        ser = store.serialize_ros1 if ros1 else store.serialize_cdr
        payloads = [bytes(ser(m, "mavros_msgs/msg/AttitudeTarget")) for m in msgs]
        raw = rd.RawMessages.from_payloads(payloads, list(range(20)))
        fast = _check(raw, resolved, kind)
        assert fast.fields["thrust"].dtype == np.float32
        assert fast.fields["type_mask"].dtype == np.uint8


def test_non_ascii_strings_go_to_the_general_decoder() -> None:
    store = _store("cdr")
    msgs = [_joint_state(store, i) for i in range(5)]
    msgs[3].name[0] = "rötor"
    raw, resolved = _raw(store, "cdr", "sensor_msgs/msg/JointState", msgs)
    assert rd.decode_fast(resolved, "cdr", raw) is None
    assert rd.same(
        rd.decode(resolved, "cdr", raw), rd.decode_general(resolved, "cdr", list(raw.payloads()))
    )


def test_truncated_message_goes_to_the_general_decoder() -> None:
    store = _store("cdr")
    msgs = [_joint_state(store, i) for i in range(5)]
    raw, resolved = _raw(store, "cdr", "sensor_msgs/msg/JointState", msgs)
    raw.lengths[0][2] -= 8
    assert rd.decode_fast(resolved, "cdr", raw) is None
    with pytest.raises(rd.DecodeError):
        rd.decode(resolved, "cdr", raw)


def _write_mcap(path: Any, msgtype: str, msgs: list[Any], store: Any) -> None:
    from mcap.writer import CompressionType, Writer

    with path.open("wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD, chunk_size=2048)
        w.start(profile="ros2", library="test")
        text = store.generate_msgdef(msgtype, ros_version=2)[0]
        sid = w.register_schema(name=msgtype, encoding="ros2msg", data=text.encode())
        cid = w.register_channel(topic="/t", message_encoding="cdr", schema_id=sid)
        for i, m in enumerate(msgs):
            data = bytes(store.serialize_cdr(m, msgtype))
            w.add_message(cid, log_time=1000 + i, data=data, publish_time=1000 + i)
        w.finish()  # type: ignore[no-untyped-call]


@pytest.mark.parametrize("vary_at", [None, 0, 37])
def test_indexed_mcap_decoded_while_reading(tmp_path: Any, vary_at: int | None) -> None:
    """Chunk-by-chunk decoding equals the general decoder; a message that does not fit the
    program after chunks were dropped makes the reader read the topic again (vary_at)."""
    from quadlog.io.containers.mcap import read_mcap

    store = _store("cdr")
    msgtype = "trajectory_msgs/msg/MultiDOFJointTrajectory"
    msgs = [_trajectory(store, i, 1 + (i == vary_at), 1, False) for i in range(60)]
    path = tmp_path / "t.mcap"
    _write_mcap(path, msgtype, msgs, store)
    log = read_mcap(path)
    raw, resolved = _raw(store, "cdr", msgtype, msgs)
    general = rd.decode_general(resolved, "cdr", list(raw.payloads()))
    series = log.series["/t"]
    assert list(series.fields) == list(general.fields)
    for name, values in general.fields.items():
        assert series.fields[name].tobytes() == values.tobytes()
    assert general.stamp_ns is not None
    assert series.stamp_ns.tolist() == general.stamp_ns.tolist()
    assert series.log_time_ns.tolist() == list(range(1000, 1060))
    assert log.metadata["messages_read"] == {"/t": 60}
    if vary_at is not None:
        assert log.metadata["skipped_fields"] == {"/t": ["points"]}
    # only some fields (none left when the points are skipped)
    some = read_mcap(path, fields={"/t": ["points[0].transforms[0].translation."]})
    want = (
        [] if vary_at is not None else [f"points[0].transforms[0].translation.{a}" for a in "xyz"]
    )
    assert list(some.series["/t"].fields) == want
