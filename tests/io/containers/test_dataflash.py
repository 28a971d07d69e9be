"""ArduPilot DataFlash reader against pymavlink's ``DFReader`` (the field's reference reader).

Over every ``.BIN`` in ``../shared/data/ardupilot`` (MANIFEST-ardupilot.md): the records
``DFReader`` yields, type by type, in order, must be the rows of quadlog's columns: the counts
equal, integers exactly, floats bit for bit (as float64, which is how pymavlink hands them out),
text as pymavlink decodes it. Then two damaged copies made here: one cut inside a record, one with
1 kB of garbage in the middle; both must open with one warning line and the records ``DFReader``
recovers. Synthetic logs (always run) cover a FMT that arrives mid-log, every format character,
a type defined twice, and bad input.
"""

from __future__ import annotations

import contextlib
import io
import re
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from quadlog.io.containers.dataflash import FORMAT_CHARS, read_dataflash, scan_dataflash, text
from quadlog.io.detect import detect_format
from quadlog.io.errors import LogReadError
from quadlog.io.registry import read_raw, scan_raw
from tests.paths import SHARED_DATA

DFReader = pytest.importorskip("pymavlink.DFReader", reason="pymavlink (extra 'test') absent")

AP_DIR = SHARED_DATA / "ardupilot"
LOGS = (
    "copter34_ekf2_gusbus.BIN",
    "copter37_maikbasso.BIN",
    "copter46_hover_ostap.BIN",
    "copter47_ground_adgfuzz.BIN",
    "delorean_calm_01.BIN",
    "delorean_calm_92.BIN",
    "delorean_wind10_166.BIN",
    "rover40_aadi.BIN",
)
_SCALED = {c for c, (_, s) in FORMAT_CHARS.items() if s is not None}
_TEXT = set("nNZ")


def _path(name: str) -> Path:
    p = AP_DIR / name
    if not p.is_file():
        pytest.skip(f"ArduPilot test data not available ({p} is absent; see MANIFEST-ardupilot.md)")
    return p


def _reference(path: Path) -> tuple[dict[str, list[list[Any]]], dict[str, str], str]:
    """Every record DFReader's iteration yields, per type, as pymavlink hands the fields out;
    the format characters per type; what it printed (its diagnostics)."""
    printed = io.StringIO()
    rows: dict[str, list[list[Any]]] = {}
    fmts: dict[str, str] = {}
    with contextlib.redirect_stderr(printed), contextlib.redirect_stdout(printed):
        reader = DFReader.DFReader_binary(str(path), zero_time_base=False)
        while True:
            m = reader.recv_msg()
            if m is None:
                break
            fmt = m.fmt
            name = fmt.name
            fmts[name] = fmt.format
            # raw elements are pymavlink's value for plain numbers (getattr applies int()/float(),
            # which changes nothing); scaled and text fields go through its getattr
            el = list(m._elements)
            for i, ch in enumerate(fmt.format):
                if i < len(fmt.columns) and (ch in _SCALED or ch in _TEXT):
                    el[i] = getattr(m, fmt.columns[i])
            rows.setdefault(name, []).append(el)
    return rows, fmts, printed.getvalue()


def _assert_equal(
    path: Path, raw_log: Any, rows: dict[str, list[list[Any]]], fmts: dict[str, str]
) -> None:
    counts = {t.topic: t.count for t in raw_log.topics}
    assert counts == {k: len(v) for k, v in rows.items()}, path.name
    for name, recs in rows.items():
        s = raw_log.series[name]
        cols = list(s.fields)
        fmt = fmts[name]
        assert len(cols) == len(fmt), (name, cols, fmt)
        for i, ch in enumerate(fmt):
            ours = s.fields[cols[i]]
            ref = [r[i] for r in recs]
            where = f"{path.name} {name}.{cols[i]} ({ch})"
            if ch == "Z" and name == "FILE":  # pymavlink hands FILE contents out as raw bytes
                width = ours.dtype.itemsize
                assert [bytes(b).ljust(width, b"\0") for b in ours.tolist()] == ref, where
            elif ch in _TEXT:
                assert text(ours) == ref, where
            elif ch == "a":
                assert np.array_equal(ours, np.array([list(a) for a in ref], dtype=np.int16)), where
            elif ch in "fdg" or ch in _SCALED:
                ref_f = np.array(ref, dtype=np.float64)
                ours_f = np.asarray(ours, dtype=np.float64)
                assert ours_f.dtype == np.float64
                assert np.array_equal(ours_f.view(np.int64), ref_f.view(np.int64)), where
            else:
                assert np.issubdtype(ours.dtype, np.integer), where
                assert ours.astype(object).tolist() == ref, where  # exact, uint64 included


# delorean_calm_01 whole runs with the slow tests (DFReader reads it at ~1.9 s of CPU): the
# default run compares every record of it with DFReader's already, in the garbage test below
# (the whole file with 1 kB inserted) and the cut test (its first half)
SLOW_LOGS = ("delorean_calm_01.BIN",)


@pytest.mark.data
@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=pytest.mark.slow) if n in SLOW_LOGS else n for n in LOGS]
)
def test_every_record_equals_dfreader(name: str) -> None:
    path = _path(name)
    rows, fmts, _ = _reference(path)
    raw = read_dataflash(path)
    _assert_equal(path, raw, rows, fmts)
    # the scan lists the same counts without decoding
    scanned = scan_dataflash(path)
    assert {t.topic: t.count for t in scanned.topics} == {k: len(v) for k, v in rows.items()}
    assert scanned.series == {}
    # the registry hands it over by content
    assert detect_format(path) == "dataflash"
    assert scan_raw(path).message_count() == sum(len(v) for v in rows.values())


@pytest.mark.data
def test_units_and_instances_equal_dfreader() -> None:
    path = _path("delorean_calm_01.BIN")
    with contextlib.redirect_stderr(io.StringIO()):
        reader = DFReader.DFReader_binary(str(path))
    raw = scan_dataflash(path)
    units = raw.metadata["units"]
    inst = raw.metadata["instance_fields"]
    for fmt in reader.formats.values():
        if raw.topic_info(fmt.name) is not None and (
            fmt.name in inst or fmt.instance_field is not None
        ):
            assert inst.get(fmt.name) == fmt.instance_field, fmt.name
    assert inst["IMU"] == "I" and inst["XKF1"] == "C"
    # units without a multiplier prefix are pymavlink's units exactly
    for fmt in reader.formats.values():
        if fmt.units is None or fmt.name not in units:
            continue
        for col in fmt.columns:
            mult = raw.metadata["multipliers"].get(fmt.name, {}).get(col)
            if mult in (None, 1.0, 0.0) and col in units[fmt.name]:
                assert fmt.get_unit(col) == units[fmt.name][col], (fmt.name, col)


@pytest.mark.data
def test_parameters_and_vehicle() -> None:
    raw = scan_dataflash(_path("delorean_wind10_166.BIN"))
    md = raw.metadata
    assert md["parameters"]["SIM_WIND_SPD"] == 10.0
    assert md["parameters"]["SIM_WIND_DIR"] == 180.0
    assert md["vehicle_type"] == "copter" and md["firmware"].startswith("ArduCopter V4.1.0-dev")
    assert md["is_simulation"]
    assert scan_dataflash(_path("rover40_aadi.BIN")).metadata["vehicle_type"] == "rover"


def _skipped_by_dfreader(printed: str) -> int:
    return sum(int(n) for n in re.findall(r"Skipped (\d+) bad bytes", printed))


@pytest.mark.data
def test_cut_mid_record(tmp_path: Path) -> None:
    src = _path("delorean_calm_01.BIN")
    data = src.read_bytes()
    whole = read_dataflash(src)
    imu = whole.series["IMU"]
    # cut 7 bytes into an IMU record in the middle of the file
    k = len(imu) // 2
    offsets = _record_offsets(data, b"\xa3\x95", whole)
    cut_at = offsets["IMU"][k] + 7
    cut = tmp_path / "cut.BIN"
    cut.write_bytes(data[:cut_at])
    rows, fmts, _ = _reference(cut)
    raw = read_dataflash(cut)
    _assert_equal(cut, raw, rows, fmts)
    assert len(raw.warnings) == 1 and "\n" not in raw.warnings[0]
    assert f"offset {offsets['IMU'][k]}" in raw.warnings[0] and "cut" in raw.warnings[0]
    assert raw.metadata["truncated"] and raw.metadata["skipped_bytes"] == 0
    imu_info = raw.topic_info("IMU")
    assert imu_info is not None and imu_info.count == k  # records up to the cut one


@pytest.mark.data
def test_garbage_in_the_middle(tmp_path: Path) -> None:
    src = _path("delorean_calm_01.BIN")
    data = src.read_bytes()
    garbage = np.random.default_rng(24).integers(0, 256, 1024, dtype=np.uint8).tobytes()
    mid = len(data) // 2 + 5  # inside a record
    bad = tmp_path / "garbage.BIN"
    bad.write_bytes(data[:mid] + garbage + data[mid:])
    rows, fmts, printed = _reference(bad)
    raw = read_dataflash(bad)
    _assert_equal(bad, raw, rows, fmts)  # the same records as DFReader, garbage-made ones too
    assert len(raw.warnings) == 1 and "\n" not in raw.warnings[0]
    skipped = raw.metadata["skipped_bytes"]
    assert skipped == _skipped_by_dfreader(printed) > 0  # the bytes DFReader says it skipped
    assert f"{skipped} bytes" in raw.warnings[0]
    # the record the garbage lands in keeps its length (its tail is garbage, as in DFReader); the
    # rest of the garbage and the record's true tail are skipped up to the next header
    whole = scan_dataflash(src)
    assert {t.topic: t.count for t in raw.topics} == {t.topic: t.count for t in whole.topics}


def _record_offsets(data: bytes, head: bytes, raw: Any) -> dict[str, list[int]]:
    """Record offsets per type by following the lengths (an intact file: no resync needed)."""
    lengths = {
        int(f["type_id"]): (int(f["length"]), name) for name, f in raw.metadata["formats"].items()
    }
    out: dict[str, list[int]] = {}
    ofs = 0
    while ofs + 3 <= len(data):
        assert data[ofs : ofs + 2] == head
        length, name = lengths[data[ofs + 2]]
        if ofs + length > len(data):
            break
        out.setdefault(name, []).append(ofs)
        ofs += length
    return out


# ---------------------------------------------------------------- synthetic logs (always run)


def _fmt(type_id: int, name: str, fmt: str, cols: str) -> bytes:
    length = 3 + struct.calcsize("<" + "".join(_STRUCT[c] for c in fmt))
    body = struct.pack("<BB4s16s64s", type_id, length, name.encode(), fmt.encode(), cols.encode())
    return b"\xa3\x95\x80" + body


_STRUCT = {
    "a": "64s", "b": "b", "B": "B", "g": "e", "h": "h", "H": "H", "i": "i", "I": "I",
    "f": "f", "n": "4s", "N": "16s", "Z": "64s", "c": "h", "C": "H", "e": "i", "E": "I",
    "L": "i", "d": "d", "M": "b", "q": "q", "Q": "Q",
}  # fmt: skip


def _rec(type_id: int, fmt: str, *values: Any) -> bytes:
    return (
        b"\xa3\x95"
        + bytes([type_id])
        + struct.pack("<" + "".join(_STRUCT[c] for c in fmt), *values)
    )


ALL1 = "QabBghHiIfnNZcC"  # an FMT holds at most 16 format characters: two types cover them
ALL2 = "QeELdMqQ"
COLS1 = "TimeUS,Arr,b,B,g,h,H,i,I,f,n,N,Z,c,C"
COLS2 = "TimeUS,e,E,L,d,M,q,Q"


def _values1(k: int) -> tuple[Any, ...]:
    arr = struct.pack("<32h", *range(-k, 32 - k))
    return (
        1000 * k, arr, -k, 200 + k, 0.5 + k, -300 - k, 60000 + k, -(2**31) + k, 2**32 - 1 - k,
        1.1 * k, b"AB\0C", b"sixteen-chars!!!", f"text {k}".encode(), -12345 + k, 65535 - k,
    )  # fmt: skip


def _values2(k: int) -> tuple[Any, ...]:
    return (
        1000 * k + 1, -(2**31) + 7 + k, 2**32 - 2 - k, -353633333 + k, 3.14159 * k, -5 + k,
        -(2**63) + k, 2**64 - 1 - k,
    )  # fmt: skip


def _synthetic(tmp_path: Path) -> Path:
    parts = [_fmt(0x81, "ALL1", ALL1, COLS1), _fmt(0x83, "ALL2", ALL2, COLS2)]
    parts += [_rec(0x81, ALL1, *_values1(1)), _rec(0x83, ALL2, *_values2(1))]
    # a FMT that arrives mid-log, after the first records
    parts += [_fmt(0x82, "LATE", "Qf", "TimeUS,X"), _rec(0x82, "Qf", 2000, 2.5)]
    parts += [_rec(0x81, ALL1, *_values1(3)), _rec(0x83, ALL2, *_values2(3))]
    parts += [_rec(0x82, "Qf", 4000, -1.25)]
    p = tmp_path / "synthetic.BIN"
    p.write_bytes(b"".join(parts))
    return p


def test_every_format_character_and_a_late_fmt(tmp_path: Path) -> None:
    p = _synthetic(tmp_path)
    rows, fmts, _ = _reference(p)
    raw = read_dataflash(p)
    _assert_equal(p, raw, rows, fmts)
    one, two = raw.series["ALL1"], raw.series["ALL2"]
    assert one.fields["c"].tolist() == [(-12345 + k) / 100 for k in (1, 3)]
    assert two.fields["L"].tolist() == [(-353633333 + k) / 1e7 for k in (1, 3)]
    assert two.fields["Q"].dtype == np.uint64 and two.fields["Q"][0] == 2**64 - 2
    assert one.fields["Arr"].shape == (2, 32) and one.fields["Arr"][0, 0] == -1
    assert text(one.fields["n"]) == ["AB", "AB"]
    assert sorted(raw.series) == ["ALL1", "ALL2", "FMT", "LATE"]
    assert raw.series["LATE"].stamp_ns.tolist() == [2_000_000, 4_000_000]
    assert raw.warnings == []


def test_redefined_type_becomes_a_second_topic(tmp_path: Path) -> None:
    parts = [_fmt(0x81, "TWO", "Qf", "TimeUS,X"), _rec(0x81, "Qf", 1, 1.0)]
    parts += [_fmt(0x81, "TWO", "Qd", "TimeUS,X"), _rec(0x81, "Qd", 2, 2.0)]
    p = tmp_path / "redef.BIN"
    p.write_bytes(b"".join(parts))
    raw = read_dataflash(p)
    assert raw.series["TWO"].fields["X"].dtype == np.float32
    assert raw.series["TWO~2"].fields["X"].tolist() == [2.0]
    assert any("defined more than once" in w for w in raw.warnings)


def test_bad_input(tmp_path: Path) -> None:
    empty = tmp_path / "empty.BIN"
    empty.write_bytes(b"")
    with pytest.raises(LogReadError, match="empty"):
        read_raw(empty)
    other = tmp_path / "other.BIN"
    other.write_bytes(b"\x00\x01\x02" * 100)
    with pytest.raises(LogReadError, match="unknown format"):
        detect_format(other)  # by content: .BIN is too common a suffix to claim a file by
    with pytest.raises(LogReadError, match="not an ArduPilot DataFlash log"):
        read_dataflash(other)
    only_fmt = tmp_path / "fmt.BIN"
    only_fmt.write_bytes(_fmt(0x81, "X", "Qf", "TimeUS,X"))
    with pytest.raises(LogReadError, match="without data records"):
        read_dataflash(only_fmt)
