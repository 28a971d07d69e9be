"""Parquet and CSV: exact round trips and clear read errors."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from quadlog.errors import LogValidationError, QuadlogError
from quadlog.io import LogReadError, read_csv, read_parquet, write_csv, write_parquet
from quadlog.model.flightlog import FlightLog

MakeLog = Callable[..., FlightLog]


def assert_bitwise_equal(a: FlightLog, b: FlightLog) -> None:
    assert a.columns == b.columns  # order kept
    for name in a.columns:
        assert a[name].dtype == np.float64
        assert a[name].tobytes() == b[name].tobytes(), name
    assert a.meta.to_dict() == b.meta.to_dict()
    assert a.equals(b)


def test_parquet_round_trip_is_exact(tmp_path: Path, make_log: MakeLog) -> None:
    log = make_log()
    path = tmp_path / "log.parquet"
    write_parquet(log, path)
    assert_bitwise_equal(read_parquet(path), log)
    schema = pq.read_schema(path)
    assert schema.names == log.columns
    assert schema.metadata[b"quadlog"].decode() == log.meta.to_json()
    assert all(schema.field(n).type == pa.float64() for n in schema.names)


def test_csv_round_trip_is_exact(tmp_path: Path, make_log: MakeLog) -> None:
    log = make_log()
    path = tmp_path / "log.csv"
    write_csv(log, path)
    back = read_csv(path)
    assert_bitwise_equal(back, log)
    lines = path.read_text(encoding="utf-8").splitlines()
    assert lines[0].startswith("# quadlog-meta: ")
    assert json.loads(lines[0][len("# quadlog-meta: ") :]) == log.meta.to_dict()
    assert lines[1].split(",") == log.columns
    assert len(lines) == 2 + len(log)
    # -0.0 survives as -0.0 (array_equal alone would not notice)
    assert np.signbit(back["custom_signal"][1])


def test_plain_csv_without_meta_line(tmp_path: Path, make_log: MakeLog) -> None:
    log = make_log(n=20)
    path = tmp_path / "plain.csv"
    write_csv(log, path)
    text = path.read_text(encoding="utf-8").split("\n", 1)[1]
    path.write_text(text, encoding="utf-8")
    back = read_csv(path)
    assert back.meta.vehicle is None
    assert all(np.array_equal(back[c], log[c]) for c in log.columns)


def _err(exc: pytest.ExceptionInfo[BaseException], path: Path) -> str:
    msg = str(exc.value)
    assert str(path) in msg
    assert "\n" not in msg
    return msg


@pytest.mark.parametrize("reader", [read_parquet, read_csv])
def test_missing_and_empty_files(tmp_path: Path, reader: Callable[[Path], FlightLog]) -> None:
    missing = tmp_path / "nope.dat"
    with pytest.raises(LogReadError) as exc:
        reader(missing)
    assert "does not exist" in _err(exc, missing)
    empty = tmp_path / "empty.dat"
    empty.write_bytes(b"")
    with pytest.raises(LogReadError) as exc:
        reader(empty)
    assert "empty" in _err(exc, empty)
    with pytest.raises(LogReadError) as exc:
        reader(tmp_path)
    assert "directory" in _err(exc, tmp_path)


def test_read_parquet_rejects_garbage_and_truncation(tmp_path: Path, make_log: MakeLog) -> None:
    garbage = tmp_path / "garbage.parquet"
    garbage.write_bytes(b"this is not parquet at all\n" * 10)
    with pytest.raises(LogReadError) as exc:
        read_parquet(garbage)
    assert "not a Parquet file" in _err(exc, garbage)

    good = tmp_path / "good.parquet"
    write_parquet(make_log(n=50), good)
    cut = tmp_path / "cut.parquet"
    cut.write_bytes(good.read_bytes()[:-100])
    with pytest.raises(LogReadError) as exc:
        read_parquet(cut)
    _err(exc, cut)


def test_a_damaged_column_name_in_a_parquet_footer_is_one_line_naming_the_file(
    tmp_path: Path, make_log: MakeLog
) -> None:
    """One byte of a column name flipped to 0xdf (not UTF-8 there): Arrow reads the footer but
    cannot name the column (it raised UnicodeDecodeError, an internal error in the CLI)."""
    from typer.testing import CliRunner

    from quadlog.cli import app
    from quadlog.io.info import describe_source

    good = tmp_path / "good.parquet"
    write_parquet(make_log(n=50), good)
    data = good.read_bytes()
    footer = len(data) - 8 - int.from_bytes(data[-8:-4], "little")
    at = data.index(b"omega_y", footer)  # the thrift schema's name, not the base64 Arrow one
    bad = tmp_path / "bad.parquet"
    bad.write_bytes(data[:at] + b"\xdf" + data[at + 1 :])
    for read in (read_parquet, describe_source):
        with pytest.raises(LogReadError) as exc:
            read(bad)
        assert "a column name is not UTF-8 (byte 0xdf): the file is damaged" in _err(exc, bad)
    result = CliRunner().invoke(app, ["identify", str(bad)])
    assert result.exit_code == 2
    assert result.output.count("\n") == 1 and str(bad) in result.output


def test_read_parquet_non_numeric_and_missing_columns(tmp_path: Path) -> None:
    base = {c: [0.0, 1.0] for c in ("t", "p_x", "p_y", "p_z", "v_x", "v_y", "v_z")}
    quat = {"q_w": [1.0, 1.0], "q_x": [0.0, 0.0], "q_y": [0.0, 0.0], "q_z": [0.0, 0.0]}
    text = tmp_path / "text.parquet"
    pq.write_table(pa.table({**base, **quat, "note": ["a", "b"]}), text)
    with pytest.raises(LogReadError) as exc:
        read_parquet(text)
    assert "'note' is not numeric" in _err(exc, text)

    no_quat = tmp_path / "noquat.parquet"
    pq.write_table(pa.table(base), no_quat)
    with pytest.raises(LogValidationError) as vexc:
        read_parquet(no_quat)
    assert isinstance(vexc.value, QuadlogError)
    assert vexc.value.column == "q_w"
    assert str(no_quat) in str(vexc.value)


def test_read_csv_errors(tmp_path: Path, make_log: MakeLog) -> None:
    good = tmp_path / "good.csv"
    write_csv(make_log(n=10), good)
    lines = good.read_text(encoding="utf-8").splitlines()

    bad_value = tmp_path / "bad_value.csv"
    row = lines[5].split(",")
    row[2] = "north"
    bad_value.write_text("\n".join([*lines[:5], ",".join(row), *lines[6:]]), encoding="utf-8")
    with pytest.raises(LogReadError) as exc:
        read_csv(bad_value)
    msg = _err(exc, bad_value)
    assert repr(lines[1].split(",")[2]) in msg
    assert "'north'" in msg

    binary = tmp_path / "binary.csv"
    binary.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(LogReadError) as exc:
        read_csv(binary)
    assert "not a text CSV" in _err(exc, binary)

    ragged = tmp_path / "ragged.csv"
    ragged.write_text("\n".join([*lines[:4], "1.0,2.0", *lines[4:]]), encoding="utf-8")
    with pytest.raises(LogReadError) as exc:
        read_csv(ragged)
    assert "fields" in _err(exc, ragged)

    meta_broken = tmp_path / "meta.csv"
    meta_broken.write_text("\n".join(["# quadlog-meta: {oops", *lines[1:]]), encoding="utf-8")
    with pytest.raises(LogReadError) as exc:
        read_csv(meta_broken)
    assert "JSON" in _err(exc, meta_broken)

    missing = tmp_path / "missing.csv"
    header = lines[1].split(",")
    k = header.index("q_w")
    cut = [",".join(x for j, x in enumerate(line.split(",")) if j != k) for line in lines[1:]]
    missing.write_text("\n".join(cut), encoding="utf-8")
    with pytest.raises(LogValidationError) as vexc:
        read_csv(missing)
    assert vexc.value.column == "q_w"
    assert str(missing) in str(vexc.value)


def test_errors_pickle() -> None:
    import pickle

    err = LogReadError("/x/y.csv", "file is empty")
    back = pickle.loads(pickle.dumps(err))
    assert isinstance(back, LogReadError)
    assert isinstance(back, ValueError)
    assert (back.path, back.reason, str(back)) == (err.path, err.reason, str(err))


def test_read_table_gives_list_columns_of_either_encoding(tmp_path: Path) -> None:
    """A lab table's list-valued columns: Arrow lists and JSON text in Parquet, quoted JSON in
    CSV, all the same ``(n, k)`` array; a ragged list and text that is not a list are refused
    naming the column and the sample."""
    from quadlog.io.containers.tabular import read_table

    rows = [[0.1, 2.0, -3.0], [4.0, 5.5, 6.0]]
    p = tmp_path / "t.parquet"
    pq.write_table(
        pa.table(
            {
                "t": [0.0, 0.01],
                "arrow": pa.array(rows, type=pa.list_(pa.float64())),
                "text": [json.dumps(r) for r in rows],
                "ragged": pa.array([[1.0, 2.0], [1.0]], type=pa.list_(pa.float64())),
            }
        ),
        str(p),
    )
    tab = read_table(p, "parquet")
    np.testing.assert_array_equal(tab.column("arrow"), np.array(rows))
    np.testing.assert_array_equal(tab.column("text"), np.array(rows))
    np.testing.assert_array_equal(tab.column("t"), [0.0, 0.01])
    with pytest.raises(LogReadError, match=r"column 'ragged' at sample 1: a list of 1 numbers"):
        tab.column("ragged")
    c = tmp_path / "t.csv"
    c.write_text('t,v,mode\n0.0,"[0.1, 2.0, -3.0]",hover\n0.01,"[4.0, 5.5, 6.0]",hover\n')
    tab = read_table(c, "csv")
    np.testing.assert_array_equal(tab.column("v"), np.array(rows))
    assert tab.names == ["t", "v", "mode"] and tab.n_rows == 2
    with pytest.raises(LogReadError, match=r"column 'mode' is not numeric: 'hover' at sample 0"):
        tab.column("mode")
