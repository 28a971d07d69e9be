"""write_log / read_log dispatch, format detection, describe() and read errors."""

from __future__ import annotations

import hashlib
import json
import shutil
from collections.abc import Callable, Collection
from pathlib import Path

import numpy as np
import pytest

from quadlog.io import LogReadError, describe, detect_format, read_log, write_log, write_mcap
from quadlog.model.flightlog import FlightLog

MakeLog = Callable[..., FlightLog]
SUFFIXES = [".mcap", ".bag", ".parquet", ".csv"]
FORMAT = {".mcap": "mcap", ".bag": "ros1bag", ".parquet": "parquet", ".csv": "csv"}


@pytest.fixture(scope="module")
def log(make_log: MakeLog) -> FlightLog:
    return make_log(n=300, seed=7)


@pytest.fixture(scope="module")
def files(log: FlightLog, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("logs")
    out = {}
    for suffix in SUFFIXES:
        out[suffix] = root / f"flight{suffix}"
        write_log(log, out[suffix])
    return out


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_write_log_read_log_round_trip(files: dict[str, Path], log: FlightLog, suffix: str) -> None:
    path = files[suffix]
    assert detect_format(path) == FORMAT[suffix]
    back = read_log(path)
    if suffix == ".bag":  # rebuilt from topics: equal up to the frame conversion and 1 ns
        assert back.columns == log.columns
        assert back.meta.to_dict() == log.meta.to_dict()
        for name in log.columns:
            if not name.startswith(("q_", "q_true_", "yaw_d")):
                np.testing.assert_allclose(back[name], log[name], rtol=1e-15, atol=1e-9)
    else:
        assert back.equals(log)


def test_read_log_detects_content_not_just_suffix(
    files: dict[str, Path], tmp_path: Path, log: FlightLog
) -> None:
    for suffix in (".parquet", ".mcap", ".csv"):
        renamed = tmp_path / f"renamed{suffix}.dat"
        shutil.copyfile(files[suffix], renamed)
        assert read_log(renamed).equals(log)
    wrong = tmp_path / "looks.parquet"
    shutil.copyfile(files[".csv"], wrong)
    with pytest.raises(LogReadError, match=r"suffix '.parquet' but the content is a CSV"):
        read_log(wrong)


def one_line_error(path: Path) -> str:
    with pytest.raises(LogReadError) as exc:
        read_log(path)
    msg = str(exc.value)
    assert str(path) in msg
    assert "\n" not in msg
    assert exc.value.path == str(path)
    return msg


def test_read_log_errors(tmp_path: Path, files: dict[str, Path]) -> None:
    assert "does not exist" in one_line_error(tmp_path / "missing.mcap")
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    assert "empty" in one_line_error(empty)
    garbage = tmp_path / "garbage.bin"
    garbage.write_bytes(bytes(range(256)) * 8)
    assert "unknown format" in one_line_error(garbage)
    text_mcap = tmp_path / "text.mcap"
    text_mcap.write_text("hello\n")
    assert "suffix '.mcap'" in one_line_error(text_mcap)
    for suffix in (".parquet", ".mcap", ".bag"):
        data = files[suffix].read_bytes()
        cut = tmp_path / f"cut{suffix}"
        cut.write_bytes(data[: len(data) // 2])
        one_line_error(cut)


def test_foreign_mcap_is_rejected(tmp_path: Path) -> None:
    from mcap.writer import Writer

    path = tmp_path / "foreign.mcap"
    with path.open("wb") as fh:
        writer = Writer(fh)
        writer.start(profile="ros2", library="someone else")
        sid = writer.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
        cid = writer.register_channel("/chatter", "cdr", sid)
        writer.add_message(cid, 1, b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00", 1)
        writer.finish()  # type: ignore[no-untyped-call]  # mcap's Writer.finish is unannotated
    # read through the one read path: no pose topic, and the line names what the file has
    line = one_line_error(path)
    assert "no pose topic" in line and "/chatter (std_msgs/msg/String)" in line
    info = describe(path)
    assert info["profile"] is None
    assert info["topics"] == [
        {"topic": "/chatter", "type": "std_msgs/msg/String", "count": 1, "encoding": "cdr"}
    ]


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_describe(files: dict[str, Path], log: FlightLog, suffix: str) -> None:
    path = files[suffix]
    info = describe(path)
    json.dumps(info)
    assert info["path"] == str(path)
    assert info["format"] == FORMAT[suffix]
    assert info["size_bytes"] == path.stat().st_size
    assert info["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert info["profile"] == "quadlog-sim"
    assert info["n_samples"] == len(log)
    assert info["duration_s"] == pytest.approx(log.duration, abs=1e-9)
    assert info["start_time_ns"] == log.meta.start_time_ns
    assert info["columns"] == log.columns
    assert info["meta"] == log.meta.to_dict()
    topics = {t["topic"]: t for t in info["topics"]}
    if suffix in (".mcap", ".bag"):
        assert topics["/quadlog/pose"]["count"] == len(log)
        assert topics["/quadlog/extra"]["count"] == len(log)
        assert all(
            t["count"] == len(log)
            for name, t in topics.items()
            if "metadata" not in name and "columns" not in name
        )
    if suffix == ".mcap":
        assert topics["/quadlog/imu"] == {
            "topic": "/quadlog/imu",
            "type": "sensor_msgs/msg/Imu",
            "count": len(log),
            "encoding": "cdr",
        }
        assert len(topics) == 15
    if suffix == ".bag":
        assert topics["/quadlog/pose"]["type"] == "geometry_msgs/PoseStamped"
        assert topics["/quadlog/metadata"]["count"] == 1
    if suffix in (".parquet", ".csv"):
        assert info["topics"] == []


def test_describe_errors(tmp_path: Path, files: dict[str, Path], log: FlightLog) -> None:
    empty = tmp_path / "empty.bag"
    empty.write_bytes(b"")
    with pytest.raises(LogReadError, match="empty"):
        describe(empty)
    for suffix in (".mcap", ".bag"):
        data = files[suffix].read_bytes()
        cut = tmp_path / f"cut{suffix}"
        cut.write_bytes(data[: len(data) - 200])
        with pytest.raises(LogReadError) as exc:
            describe(cut)
        assert str(cut) in str(exc.value)
        assert "\n" not in str(exc.value)
    not_log = tmp_path / "notes.txt"
    not_log.write_text("just some notes\n")
    with pytest.raises(LogReadError):
        describe(not_log)


def test_mcap_without_scenario_or_extra(tmp_path: Path, log: FlightLog) -> None:
    plain = FlightLog({c: log[c] for c in log.columns if c != "custom_signal"})
    path = tmp_path / "plain.mcap"
    write_mcap(plain, path)
    info = describe(path)
    assert "/quadlog/extra" not in {t["topic"] for t in info["topics"]}
    assert read_log(path).equals(plain)


def test_one_registry_reads_every_raw_format_and_takes_a_reader_of_ones_own(
    tmp_path: Path,
) -> None:
    """Each format has its reader in the registry; a registered reader replaces it (the
    facade, open_log and info all go through it); quadlog's tables list their columns as
    topics with the file's row count, and read back to the log that was written."""
    from quadlog.io import registry
    from quadlog.io.raw import RawLog, TopicInfo
    from quadlog.sim import load_scenario, simulate

    assert set(registry.READERS) == {
        "mcap",
        "ros1bag",
        "rosbag2",
        "ulog",
        "dataflash",
        "tlog",
        "parquet",
        "csv",
    }
    log = simulate(load_scenario("hover"), "baseline", seed=0, duration=1.0).log
    p = tmp_path / "f.mcap"
    write_log(log, p)
    seen: list[str] = []

    class Fake:
        name = "fake"

        def scan(self, path: object) -> RawLog:
            seen.append("scan")
            return RawLog(str(path), "mcap", [TopicInfo("/x", "std_msgs/msg/Empty", 7, "cdr")])

        def read(
            self,
            path: object,
            topics: object,
            fields: object,
            *,
            attachments: Collection[str] = (),
            texts: Collection[str] = (),
            candidates: bool = False,
        ) -> RawLog:
            seen.append("read")
            return self.scan(path)

    real = registry.READERS["mcap"]
    registry.register("mcap", Fake())
    try:
        assert registry.scan_raw(p).topics[0].count == 7 and seen == ["scan"]
    finally:
        registry.register("mcap", real)
    assert registry.scan_raw(p).topics[0].topic.startswith("/quadlog")
    from quadlog.io.profiles.tables import flightlog_from_own_table

    for suffix in ("parquet", "csv"):
        q = tmp_path / f"f.{suffix}"
        write_log(log, q)
        scanned = registry.scan_raw(q)
        assert scanned.format == suffix and scanned.table is None
        assert [t.topic for t in scanned.topics] == log.columns
        assert {t.count for t in scanned.topics} == {len(log)}
        with pytest.raises(LogReadError, match="scanned, not read"):
            flightlog_from_own_table(scanned)
        back = flightlog_from_own_table(registry.read_raw(q))
        assert back.equals(log) and back.meta.to_dict() == log.meta.to_dict()
