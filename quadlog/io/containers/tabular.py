"""The project's own tabular formats, read: Parquet and CSV, both exact round trips of a
FlightLog (the writers are in :mod:`quadlog.io.writers.tabular`).

- Parquet: one float64 column per FlightLog column, names verbatim and in order; the metadata
  (``LogMeta.to_json()``) is stored in the Arrow schema's key-value metadata under ``quadlog``.
- CSV: a first comment line ``# quadlog-meta: {json}``, a header line with the column names,
  then one row per sample with every float written as its shortest round-trip ``repr`` (at
  most 17 significant digits) and parsed back with a correctly rounded parser, so floats are
  bitwise equal after reading.
"""

from __future__ import annotations

import csv
import io
import json
import os
import stat
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray

from quadlog.errors import LogValidationError, MetadataError
from quadlog.io.errors import LogReadError
from quadlog.model.flightlog import FlightLog, LogMeta

__all__ = [
    "CSV_META_PREFIX",
    "PARQUET_META_KEY",
    "check_input_file",
    "flightlog_from_columns",
    "flightlog_from_parquet_bytes",
    "meta_from_json",
    "read_csv",
    "read_parquet",
]


PARQUET_META_KEY = "quadlog"
"""Key of the LogMeta JSON in the Parquet (Arrow schema) key-value metadata."""


CSV_META_PREFIX = "# quadlog-meta: "
"""Prefix of the first line of a quadlog CSV file; the LogMeta JSON follows on the same line."""


PARQUET_MAGIC = b"PAR1"


def check_input_file(path: str | os.PathLike[str]) -> Path:
    """The path as :class:`Path` if it is an existing, non-empty regular file, else LogReadError."""
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise LogReadError(str(path), "file does not exist") from None
    except OSError as err:  # a name over NAME_MAX, a symlink loop, no permission
        raise LogReadError(str(path), f"cannot access file: {err.strerror or err}") from None
    if stat.S_ISDIR(st.st_mode):
        raise LogReadError(str(path), "is a directory, not a log file")
    size = st.st_size
    if size == 0:
        raise LogReadError(str(path), "file is empty")
    return p


def meta_from_json(text: str | bytes, source: str, where: str) -> LogMeta:
    """Parse LogMeta JSON, raising LogReadError (naming ``where``) if it is malformed."""
    try:
        data = json.loads(text)
    except (ValueError, UnicodeDecodeError, RecursionError) as err:  # RecursionError: nested deep
        raise LogReadError(source, f"{where} is not valid JSON ({err})") from err
    if not isinstance(data, dict):
        raise LogReadError(source, f"{where} is not a JSON object")
    try:
        return LogMeta.from_dict(data)
    except MetadataError as err:
        raise LogReadError(source, f"{where}, key {err.key!r}: {err.reason}") from None
    except TypeError as err:  # pragma: no cover - from_dict only takes known fields
        raise LogReadError(source, f"{where} has unexpected content ({err})") from err


def flightlog_from_columns(
    columns: dict[str, NDArray[Any]], meta: LogMeta, source: str
) -> FlightLog:
    """Construct a FlightLog; LogValidationError names ``source``."""
    try:
        return FlightLog(columns, meta, source=source)
    except LogValidationError as err:
        if not err.source:
            raise LogValidationError(err.column, err.index, err.reason, source) from err
        raise


def _arrow_can_name(p: Path) -> bool:
    try:
        str(p).encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def _table_to_flightlog(table: pa.Table, source: str) -> FlightLog:
    names = list(table.column_names)
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise LogReadError(source, f"column {dup!r} appears more than once")
    columns: dict[str, NDArray[Any]] = {}
    for name, col in zip(names, table.columns, strict=True):
        typ = col.type
        if not (pa.types.is_floating(typ) or pa.types.is_integer(typ) or pa.types.is_boolean(typ)):
            raise LogReadError(source, f"column {name!r} is not numeric (type {typ})")
        if col.null_count:
            raise LogReadError(source, f"column {name!r} has {col.null_count} missing values")
        columns[name] = col.to_numpy()
    raw = (table.schema.metadata or {}).get(PARQUET_META_KEY.encode())
    meta = meta_from_json(raw, source, "metadata 'quadlog'") if raw is not None else LogMeta()
    return flightlog_from_columns(columns, meta, source)


def _read_table(where: str | pa.NativeFile, source: str) -> pa.Table:
    try:
        return pq.read_table(where)
    except (pa.ArrowException, OSError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise LogReadError(source, f"not a readable Parquet file ({first})") from err


def read_parquet(path: str | os.PathLike[str]) -> FlightLog:
    """Read a FlightLog from a Parquet file written by :func:`write_parquet` (or compatible).

    Raises
    ------
    LogReadError
        Missing, empty, not Parquet, truncated, malformed metadata, non-numeric columns.
    LogValidationError
        The table does not make a valid FlightLog (e.g. a required column is missing).
    """
    p = check_input_file(path)
    with p.open("rb") as fh:
        head = fh.read(4)
    if head != PARQUET_MAGIC:
        raise LogReadError(str(path), "not a Parquet file (no 'PAR1' magic)")
    if _arrow_can_name(p):
        return _table_to_flightlog(_read_table(str(p), str(path)), str(path))
    with p.open("rb") as fh:
        return _table_to_flightlog(_read_table(pa.PythonFile(fh, mode="r"), str(path)), str(path))


def flightlog_from_parquet_bytes(data: bytes, source: str) -> FlightLog:
    """Read a FlightLog from in-memory Parquet bytes (e.g. an MCAP attachment)."""
    return _table_to_flightlog(_read_table(pa.BufferReader(data), source), source)


def _first_bad(values: list[str]) -> tuple[int, str] | None:
    for i, text in enumerate(values):
        try:
            float(text)
        except ValueError:
            return i, text
    return None


def read_csv(path: str | os.PathLike[str]) -> FlightLog:
    """Read a FlightLog from a CSV file written by :func:`write_csv` (or a plain numeric CSV).

    The optional first line ``# quadlog-meta: {json}`` carries the metadata; the next line
    names the columns. Floats are parsed with Python's correctly rounded ``float``.

    Raises
    ------
    LogReadError
        Missing, empty, not text, no header, ragged rows, non-numeric values, bad metadata.
    LogValidationError
        The table does not make a valid FlightLog (e.g. a required column is missing).
    """
    p = check_input_file(path)
    source = str(path)
    try:
        text = p.read_bytes().decode("utf-8")
    except UnicodeDecodeError as err:
        raise LogReadError(source, "not a text CSV file (not UTF-8)") from err
    if "\x00" in text:
        raise LogReadError(source, "not a text CSV file (contains NUL bytes)")
    lines = text.splitlines()
    meta = LogMeta()
    start = 0
    if lines and lines[0].startswith(CSV_META_PREFIX):
        meta = meta_from_json(lines[0][len(CSV_META_PREFIX) :], source, "the quadlog-meta line")
        start = 1
    while start < len(lines) and (not lines[start].strip() or lines[start].startswith("#")):
        start += 1
    if start >= len(lines):
        raise LogReadError(source, "no header line with column names")
    try:
        rows = list(csv.reader(io.StringIO("\n".join(lines[start:]))))
    except csv.Error as err:  # a field over csv's limit (131,072 characters), a stray quote
        raise LogReadError(source, f"not a CSV flight log ({err})") from None
    header = [h.strip() for h in rows[0]]
    if any(not h for h in header):
        raise LogReadError(source, "header line has an empty column name")
    if len(set(header)) != len(header):
        dup = next(h for h in header if header.count(h) > 1)
        raise LogReadError(source, f"column {dup!r} appears more than once")
    body = [r for r in rows[1:] if r]
    for k, row in enumerate(body):
        if len(row) != len(header):
            line = start + 2 + k
            msg = f"line {line} has {len(row)} fields, the header has {len(header)}"
            raise LogReadError(source, msg)
    columns: dict[str, NDArray[Any]] = {}
    for j, name in enumerate(header):
        values = [row[j] for row in body]
        try:
            columns[name] = np.array([float(v) for v in values], dtype=np.float64)
        except ValueError:
            bad = _first_bad(values)
            assert bad is not None
            msg = f"column {name!r} is not numeric: {bad[1]!r} at sample {bad[0]}"
            raise LogReadError(source, msg) from None
    return flightlog_from_columns(columns, meta, source)
