"""One set of log checks for every container: the same fault in the same flight is refused in
the same line whether the flight is a CSV, a Parquet file, quadlog's own MCAP or its ROS 1 bag.

The faults are made in the files themselves, as damage would make them: a table's cell, and in
the ROS files one message per topic re-stamped (its header stamp and its log/record time), the
files otherwise written again by mcap's and rosbags' own writers. A ROS 1 bag's reader returns
messages sorted by record time, an MCAP's in file order: the refusal must not depend on that.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.errors import QuadlogError
from quadlog.io import open_log, write_log
from quadlog.model.flightlog import MAX_GAP_S, FlightLog, check_log, time_base_evidence
from quadlog.sim import load_scenario, simulate

ROW = 400
JUMP_S = 1e9


@pytest.fixture(scope="module")
def flight() -> FlightLog:
    return simulate(load_scenario("hover"), "wso", seed=0, duration=10.0).log


def _shifted_row(log: FlightLog, column: str, value: Callable[[float], float]) -> FlightLog:
    cols = {k: v.copy() for k, v in log.to_dict().items()}
    cols[column][ROW] = value(float(cols[column][ROW]))
    return FlightLog.from_validated(cols, log.meta)  # a damaged table, as a file would hold it


def _restamp_cdr(data: bytes, msgtype: str, shift_ns: int, store: object, ros1: bool) -> bytes:
    des = store.deserialize_ros1 if ros1 else store.deserialize_cdr  # type: ignore[attr-defined]
    ser = store.serialize_ros1 if ros1 else store.serialize_cdr  # type: ignore[attr-defined]
    msg = des(data, msgtype)
    if hasattr(msg, "header"):
        stamp = msg.header.stamp
        ns = stamp.sec * 10**9 + stamp.nanosec + shift_ns
        stamp.sec, stamp.nanosec = divmod(ns, 10**9)
    return bytes(ser(msg, msgtype))


def _mcap_restamped(src: Path, dst: Path, shift_ns: int) -> Path:
    """quadlog's MCAP with message ``ROW`` of every topic re-stamped by ``shift_ns``; the
    metadata records kept, the exact-copy attachment dropped (the log is rebuilt from topics)."""
    from mcap.reader import make_reader
    from mcap.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    with src.open("rb") as f, dst.open("wb") as o:
        reader = make_reader(f)
        w = Writer(o)
        w.start(profile="ros2", library="quadlog log-check test")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        seen: dict[int, int] = {}
        for s, c, m in reader.iter_messages(log_time_order=False):
            assert s is not None
            if s.id not in schemas:
                schemas[s.id] = w.register_schema(s.name, s.encoding, s.data)
            if c.id not in channels:
                channels[c.id] = w.register_channel(c.topic, c.message_encoding, schemas[s.id])
            k = seen[c.id] = seen.get(c.id, -1) + 1
            data, log_time = m.data, m.log_time
            if k == ROW:
                data = _restamp_cdr(m.data, s.name, shift_ns, store, ros1=False)
                log_time += shift_ns
            w.add_message(channels[c.id], log_time, data, log_time, m.sequence)
        f.seek(0)
        for md in make_reader(f).iter_metadata():
            w.add_metadata(md.name, dict(md.metadata))
        w.finish()  # type: ignore[no-untyped-call]
    return dst


def _bag_restamped(src: Path, dst: Path, shift_ns: int) -> Path:
    """quadlog's ROS 1 bag with message ``ROW`` of every topic re-stamped by ``shift_ns``."""
    from rosbags.rosbag1 import Reader, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    with Reader(src) as reader, Writer(dst) as w:
        conns = {
            c.id: w.add_connection(c.topic, c.msgtype, typestore=store) for c in reader.connections
        }
        seen: dict[int, int] = {}
        for c, t, data in reader.messages():
            k = seen[c.id] = seen.get(c.id, -1) + 1
            if k == ROW:
                data = _restamp_cdr(data, c.msgtype, shift_ns, store, ros1=True)
                t += shift_ns
            w.write(conns[c.id], t, data)
    return dst


def _refusal(path: Path) -> str:
    with pytest.raises(QuadlogError) as info:
        open_log(path, cache=False)
    text = str(info.value)
    assert "\n" not in text and text.startswith(f"{path}: ")
    return text.removeprefix(f"{path}: ")


def test_a_sample_at_t_plus_1e9_s_is_refused_alike_in_csv_parquet_mcap_and_bag(
    flight: FlightLog, tmp_path: Path
) -> None:
    bad = _shifted_row(flight, "t", lambda t: t + JUMP_S)
    write_log(flight, tmp_path / "clean.mcap")
    write_log(flight, tmp_path / "clean.bag")
    files = {
        "csv": tmp_path / "bad.csv",
        "parquet": tmp_path / "bad.parquet",
        "mcap": _mcap_restamped(tmp_path / "clean.mcap", tmp_path / "bad.mcap", 10**18),
        "bag": _bag_restamped(tmp_path / "clean.bag", tmp_path / "bad.bag", 10**18),
    }
    write_log(bad, files["csv"])
    write_log(bad, files["parquet"])
    refusals = {kind: _refusal(path) for kind, path in files.items()}
    assert len(set(refusals.values())) == 1, refusals
    (said,) = set(refusals.values())
    assert said == (
        "column 't': the time base jumps by 1e+09 s, from t = 9.990 to t = 1000000004.000 s: a "
        f"damaged time stamp (no flight log has a gap over {MAX_GAP_S:g} s)"
    )
    # the commands answer it with exit 2 and that line, not a duration of 31 years
    for path in files.values():
        result = CliRunner().invoke(app, ["identify", str(path)])
        assert result.exit_code == 2
        assert result.output.strip().endswith(said)
    # the clean files of the same flight still open, to the same samples
    for clean in (tmp_path / "clean.mcap", tmp_path / "clean.bag"):
        assert len(open_log(clean, cache=False)) == len(flight)


@pytest.mark.parametrize(
    ("column", "value", "said"),
    [
        ("p_x", lambda _: float("nan"), f"column 'p_x' at sample {ROW}: value nan is not finite"),
        ("q_w", lambda q: q + 0.5, f"column 'q_w' at sample {ROW}: quaternion is not unit length"),
    ],
)
def test_a_bad_value_is_refused_alike_in_csv_parquet_mcap_and_bag(
    flight: FlightLog, tmp_path: Path, column: str, value: Callable[[float], float], said: str
) -> None:
    bad = _shifted_row(flight, column, value)
    refusals = {}
    for suffix in ("csv", "parquet", "mcap", "bag"):
        path = tmp_path / f"bad.{suffix}"
        write_log(bad, path)
        refusals[suffix] = _refusal(path)
    assert all(r.startswith(said) for r in refusals.values()), refusals


def test_time_base_evidence_sees_the_set_of_times_not_their_order() -> None:
    t = np.linspace(0.0, 0.99, 100)
    jumped = t.copy()
    jumped[40] += 1e9
    in_order = np.sort(jumped)
    assert time_base_evidence(jumped) == time_base_evidence(in_order) is not None
    assert time_base_evidence(t) is None
    paused = t.copy()
    paused[50:] += MAX_GAP_S - 1.0  # a long pause, still one flight
    assert time_base_evidence(paused) is None
    paused[50:] += 2.0
    assert "jumps by 3601.01 s, from t = 0.490 to t = 3601.500 s" in str(time_base_evidence(paused))


def test_check_log_is_the_frame_check_once_the_time_base_holds(flight: FlightLog) -> None:
    assert check_log(flight) is None
    cols = flight.to_dict()
    cols["acc_z"] = -cols["acc_z"]  # a z-up accelerometer read as FRD
    flipped = FlightLog(cols, flight.meta)
    assert "specific force" in str(check_log(flipped))
    assert check_log(flipped, frame_check=False) is None
