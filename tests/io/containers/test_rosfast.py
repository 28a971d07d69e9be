"""The fixed-layout gather of the compiled ROS decoder against its general walk, bitwise.

Messages of one length whose counts and string lengths all equal the first's share every
byte position (CDR alignment is relative to the payload), so ``_gather`` checks those and
copies runs of bytes; anything else goes to ``_walk``. Each case is run both ways on the same
parts (the walk alone, and the gather first) and against rosbags' decoder: the outputs,
the frame-id verdict, the varied sequences and the refusals must all be the same.
"""

from __future__ import annotations

import itertools
from typing import Any, cast

import numpy as np
import pytest

from quadlog.io.containers import _decode as rd
from quadlog.io.containers import _rosfast as rf
from tests.io.containers.rosmsgs import header as _header
from tests.io.containers.rosmsgs import store as _store

ODOM = "nav_msgs/msg/Odometry"
JOINTS = "sensor_msgs/msg/JointState"


def _odom(store: Any, i: int, rng: Any, frame: str = "odom", child: str = "base_link") -> Any:
    t = store.types
    v = rng.normal(size=13)
    v[0] = np.nan if i % 5 == 0 else v[0]
    v[1] = -0.0 if i % 7 == 0 else v[1]
    pose = t["geometry_msgs/msg/Pose"](
        t["geometry_msgs/msg/Point"](*v[0:3]), t["geometry_msgs/msg/Quaternion"](*v[3:7])
    )
    twist = t["geometry_msgs/msg/Twist"](
        t["geometry_msgs/msg/Vector3"](*v[7:10]), t["geometry_msgs/msg/Vector3"](*v[10:13])
    )
    return t[ODOM](
        header=_header(store, i, frame),
        child_frame_id=child,
        pose=t["geometry_msgs/msg/PoseWithCovariance"](pose, rng.normal(size=36)),
        twist=t["geometry_msgs/msg/TwistWithCovariance"](twist, rng.normal(size=36)),
    )


def _payloads(store: Any, kind: str, msgtype: str, msgs: list[Any]) -> list[bytes]:
    ser = store.serialize_ros1 if kind == "ros1" else store.serialize_cdr
    return [bytes(ser(m, msgtype)) for m in msgs]


def _parts(payloads: list[bytes], cuts: list[int]) -> list[tuple[Any, Any, Any]]:
    """Buffers as a reader hands them over: a gap before each message (a record header)."""
    parts = []
    edges = [0, *cuts, len(payloads)]
    for a, b in itertools.pairwise(edges):
        chunk, starts, lengths = bytearray(), [], []
        for p in payloads[a:b]:
            chunk += b"\xee" * 29
            starts.append(len(chunk))
            lengths.append(len(p))
            chunk += p
        parts.append(
            (
                np.frombuffer(bytes(chunk), dtype=np.uint8),
                np.array(starts, dtype=np.int64),
                np.array(lengths, dtype=np.int64),
            )
        )
    return parts


def _program(store: Any, kind: str, msgtype: str, first: bytes, fields: Any = None) -> Any:
    deser = store.deserialize_ros1 if kind == "ros1" else store.deserialize_cdr
    prog = rf.build_program(
        store,
        msgtype,
        kind == "cdr",
        deser(first, msgtype),
        rd._wanted(fields),
        rd._NUMERIC,
        rd.MAX_ARRAY,
    )
    assert prog is not None
    return prog


def _run(prog: Any, parts: list[Any], n: int, gather: bool) -> tuple[Any, Any]:
    r = rf.Runner(prog, n)
    if not gather:
        r.no_layout = 10**9  # the general walk alone
    for buf, starts, lengths in parts:
        if not r.feed(buf, starts, lengths):
            return r, None
    return r, r.result()


def _both(prog: Any, parts: list[Any], n: int) -> tuple[Any, Any, Any]:
    """The walk alone and the gather first: the same outcome, byte for byte."""
    _, walked = _run(prog, parts, n, gather=False)
    runner, gathered = _run(prog, parts, n, gather=True)
    assert (walked is None) == (gathered is None)
    if walked is not None:
        assert list(walked.fields) == list(gathered.fields)
        for name in walked.fields:
            assert walked.fields[name].tobytes() == gathered.fields[name].tobytes(), name
        assert walked.stamp_ns.tobytes() == gathered.stamp_ns.tobytes()
        assert walked.frame_id_varies == gathered.frame_id_varies
        assert walked.skipped == gathered.skipped
    return runner, walked, gathered


def _general(store: Any, kind: str, msgtype: str, payloads: list[bytes]) -> Any:
    text = store.generate_msgdef(msgtype, ros_version=1 if kind == "ros1" else 2)[0]
    resolved = rd.TypeLibrary().resolve(
        msgtype, "ros1msg" if kind == "ros1" else "ros2msg", text, kind == "ros1"
    )
    return rd.decode_general(resolved, cast(rd.Kind, kind), payloads)


@pytest.mark.parametrize("kind", ["cdr", "ros1"])
def test_one_layout_is_gathered_and_equals_the_general_decoder(kind: str) -> None:
    store = _store(kind)
    rng = np.random.default_rng(3)
    msgs = [_odom(store, i, rng) for i in range(90)]
    payloads = _payloads(store, kind, ODOM, msgs)
    prog = _program(store, kind, ODOM, payloads[0])
    runner, _, got = _both(prog, _parts(payloads, [17, 50]), len(msgs))
    assert runner.layout is not None and runner.no_layout == 0  # the gather did every part
    general = _general(store, kind, ODOM, payloads)
    assert got is not None and not got.frame_id_varies
    for name, values in got.fields.items():
        assert values.tobytes() == general.fields[name].tobytes(), name
    assert got.stamp_ns.tolist() == general.stamp_ns.tolist()
    # the runs: neighbouring fields in the message that are neighbours in the row are one
    lay = runner.layout
    assert len(runner._runs(lay)) < len(lay.copies)
    assert int(runner._runs(lay)[:, 1].sum()) == int(lay.copies[:, 1].sum())


def test_a_frame_id_of_the_same_length_that_differs_is_noticed() -> None:
    store = _store("cdr")
    rng = np.random.default_rng(4)
    msgs = [_odom(store, i, rng, frame="odam" if i == 61 else "odom") for i in range(90)]
    payloads = _payloads(store, "cdr", ODOM, msgs)
    prog = _program(store, "cdr", ODOM, payloads[0])
    runner, _, got = _both(prog, _parts(payloads, [17, 50]), len(msgs))
    assert runner.no_layout == 0 and got is not None and got.frame_id_varies
    assert _general(store, "cdr", ODOM, payloads).frame_id_varies


def test_another_layout_inside_a_part_goes_to_the_walk() -> None:
    store = _store("cdr")
    rng = np.random.default_rng(5)
    # a longer frame id in one message (another length, other positions), and a part that
    # starts with another child frame: the gather refuses those parts, the walk reads them
    msgs = [
        _odom(
            store,
            i,
            rng,
            frame="odom_longer" if i == 30 else "odom",
            child="base" if i >= 50 else "base_link",
        )
        for i in range(90)
    ]
    payloads = _payloads(store, "cdr", ODOM, msgs)
    prog = _program(store, "cdr", ODOM, payloads[0])
    runner, _, got = _both(prog, _parts(payloads, [17, 50, 70]), len(msgs))
    assert got is not None and got.frame_id_varies
    assert runner.no_layout == 1  # only the part holding message 30
    general = _general(store, "cdr", ODOM, payloads)
    for name, values in got.fields.items():
        assert values.tobytes() == general.fields[name].tobytes(), name


@pytest.mark.parametrize("damage", ["non-ascii", "terminator", "encapsulation"])
def test_a_damaged_message_is_refused_both_ways(damage: str) -> None:
    store = _store("cdr")
    rng = np.random.default_rng(6)
    msgs = [_odom(store, i, rng) for i in range(40)]
    payloads = _payloads(store, "cdr", ODOM, msgs)
    bad = bytearray(payloads[25])
    child = bad.find(b"base_link")
    if damage == "non-ascii":
        bad[child + 1] = 0xE4  # the same length, a byte the walk does not accept
    elif damage == "terminator":
        bad[child + len(b"base_link")] = ord("!")
    else:
        bad[1] = 0  # big-endian CDR
    payloads[25] = bytes(bad)
    prog = _program(store, "cdr", ODOM, payloads[0])
    _, walked, gathered = _both(prog, _parts(payloads, [20]), len(msgs))
    assert walked is None and gathered is None


def test_bools_are_normalised_the_same_way() -> None:
    text = "std_msgs/Header header\nbool armed\nfloat64 x\nbool[3] legs\n"
    resolved = rd.TypeLibrary().resolve("test_msgs/msg/Armed", "ros2msg", text, False)
    store = resolved.store
    t = store.types
    msgs = [
        t["test_msgs/msg/Armed"](
            header=_header(store, i, "map"),
            armed=bool(i % 2),
            x=float(i),
            legs=np.array([True, False, bool(i % 3)]),
        )
        for i in range(30)
    ]
    payloads = [bytearray(store.serialize_cdr(m, "test_msgs/msg/Armed")) for m in msgs]
    for p in payloads[1::4]:  # a bool byte of 2: both paths say True (1)
        p[p.index(b"map\x00") + 4] = 2
    data = [bytes(p) for p in payloads]
    prog = _program(store, "cdr", "test_msgs/msg/Armed", data[0])
    runner, _, got = _both(prog, _parts(data, [11]), len(msgs))
    assert runner.no_layout == 0 and got is not None
    assert got.fields["armed"].tolist() == [int(i % 4 == 1 or i % 2 == 1) for i in range(30)]


def test_a_sequence_count_other_than_the_first_message_s_is_marked_varied() -> None:
    store = _store("cdr")
    t = store.types

    def joints(i: int, n_vel: int) -> Any:
        return t[JOINTS](
            header=_header(store, i, "j"),
            name=["a", "b", "c", "d"],
            position=np.zeros(0),
            velocity=np.arange(n_vel, dtype=np.float64) + i,
            effort=np.zeros(0),
        )

    msgs = [joints(i, 4 if i < 10 else 3) for i in range(40)]
    payloads = _payloads(store, "cdr", JOINTS, msgs)
    prog = _program(store, "cdr", JOINTS, payloads[0])
    runner, _, got = _both(prog, _parts(payloads, [10, 25]), len(msgs))
    assert runner.no_layout == 0 and got is not None
    assert "velocity" in got.skipped and not any(k.startswith("velocity") for k in got.fields)
