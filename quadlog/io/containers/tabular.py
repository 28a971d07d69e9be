"""Tabular files, read: the project's own Parquet and CSV, both exact round trips of a
FlightLog (the writers are in :mod:`quadlog.io.writers.tabular`), and other tables (a lab's
CSV or Parquet export) as named raw columns (:func:`read_table`) for a column map
(:mod:`quadlog.io.profiles.columns`) to turn into a FlightLog.

- Parquet: one float64 column per FlightLog column, names verbatim and in order; the metadata
  (``LogMeta.to_json()``) is stored in the Arrow schema's key-value metadata under ``quadlog``.
- CSV: a first comment line ``# quadlog-meta: {json}``, a header line with the column names,
  then one row per sample with every float written as its shortest round-trip ``repr`` (at
  most 17 significant digits) and parsed back with a correctly rounded parser, so floats are
  bitwise equal after reading.
- Other tables (:class:`RawTable`): numeric columns; list-valued columns, as Arrow lists in
  Parquet or as JSON lists in a cell (``"[1.0, 2.0, 3.0]"``, quoted in CSV) in either; other
  text. A column is converted only when it is asked for, so a table may hold columns nobody
  maps (a flight mode, a comment).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import itertools
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray

from quadlog.errors import LogValidationError, MetadataError
from quadlog.io.errors import LogReadError, check_input_file
from quadlog.io.raw import RawLog, TopicInfo
from quadlog.model.flightlog import FlightLog, LogMeta, time_base_evidence

__all__ = [
    "CSV_META_PREFIX",
    "PARQUET_META_KEY",
    "RawTable",
    "arrow_can_name",
    "check_input_file",
    "flightlog_from_columns",
    "flightlog_from_parquet_bytes",
    "float64_values",
    "meta_from_json",
    "read_csv",
    "read_parquet",
    "read_table",
    "read_table_raw",
    "scan_table",
]


PARQUET_META_KEY = "quadlog"
"""Key of the LogMeta JSON in the Parquet (Arrow schema) key-value metadata."""


CSV_META_PREFIX = "# quadlog-meta: "
"""Prefix of the first line of a quadlog CSV file; the LogMeta JSON follows on the same line."""


PARQUET_MAGIC = b"PAR1"


def float64_values(col: pa.Array | pa.ChunkedArray) -> NDArray[Any]:
    """The values of an Arrow column as numpy, as ``col.to_numpy()`` gives them (one chunk:
    a read-only view of its buffer; several: one array), without ``to_numpy``'s import of
    pandas (half a second in a command that reads one table). For a float64 column without
    nulls; any other column goes through ``to_numpy``."""
    if col.type != pa.float64() or col.null_count:
        return np.asarray(col.to_numpy())
    chunks = col.chunks if isinstance(col, pa.ChunkedArray) else [col]
    parts = [
        np.frombuffer(ch.buffers()[1], dtype=np.float64, count=len(ch), offset=ch.offset * 8)
        if len(ch)
        else np.empty(0)
        for ch in chunks
    ]
    if len(parts) == 1:
        return parts[0]
    return np.concatenate(parts) if parts else np.empty(0)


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
    columns: Mapping[str, NDArray[np.generic]], meta: LogMeta, source: str
) -> FlightLog:
    """Construct a FlightLog; LogValidationError names ``source``. The time base is checked
    first (:func:`~quadlog.model.flightlog.time_base_evidence`), so a damaged stamp is named the
    same way whatever order the container kept the samples in."""
    if "t" in columns:
        t = np.asarray(columns["t"])
        why = time_base_evidence(t) if t.ndim == 1 and t.dtype.kind in "fiu" else None
        if why is not None:
            raise LogValidationError("t", None, why, source)
    try:
        return FlightLog(columns, meta, source=source)
    except LogValidationError as err:
        if not err.source:
            raise LogValidationError(err.column, err.index, err.reason, source) from err
        raise


def arrow_can_name(p: Path) -> bool:
    try:
        str(p).encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def _table_to_flightlog(table: pa.Table, source: str) -> FlightLog:
    return flightlog_from_columns(*_arrow_table(table, source).exact(), source)


def _arrow_table(table: pa.Table, source: str) -> RawTable:
    names = list(table.column_names)
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise LogReadError(source, f"column {dup!r} appears more than once")
    return RawTable(source, "parquet", names, table.num_rows, _arrow=table)


def _decode(where: str | pa.NativeFile) -> pa.Table:
    """The whole table, one chunk per column and row group (``ParquetFile.read``; the dataset
    reader behind ``pq.read_table`` cuts columns into 131,072-row chunks, which numpy can
    only take as a copy), decoded on the C library's allocator: Arrow's default, mimalloc,
    keeps the decoder's scratch resident (about 110 MB beside a one-hour log's 138 MB). The
    buffers remember their pool, so the default is put back at once."""
    before = pa.default_memory_pool()
    pa.set_memory_pool(pa.system_memory_pool())
    try:
        return pq.ParquetFile(where).read()
    finally:
        pa.set_memory_pool(before)


def _read_table(where: str | pa.NativeFile, source: str) -> pa.Table:
    """The whole table; LogReadError for a file Arrow cannot read, or whose schema holds a
    name that is not UTF-8 (a damaged footer: Arrow reads it but cannot name the column)."""
    try:
        table = _decode(where)  # ParquetFile names the columns as it opens
        table.column_names  # noqa: B018 - decodes every field name
    except (pa.ArrowException, OSError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise LogReadError(source, f"not a readable Parquet file ({first})") from err
    except UnicodeDecodeError as err:
        byte = err.object[err.start]
        reason = f"a column name is not UTF-8 (byte 0x{byte:02x}): the file is damaged"
        raise LogReadError(source, f"not a readable Parquet file ({reason})") from None
    return table


def read_parquet(path: str | os.PathLike[str]) -> FlightLog:
    """Read a FlightLog from a Parquet file written by :func:`write_parquet` (or compatible).

    Raises
    ------
    LogReadError
        Missing, empty, not Parquet, truncated, malformed metadata, non-numeric columns.
    LogValidationError
        The table does not make a valid FlightLog (e.g. a required column is missing).
    """
    return flightlog_from_columns(*read_table(path, "parquet").exact(), str(path))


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


#: The longest line a CSV flight log may have (bytes). A flight log's row is a few hundred
#: bytes, a lab export's with list cells some KB; one 500 MB line took 3.5-5.4 GB to refuse.
MAX_CSV_LINE = 1 << 20


def _check_line_lengths(p: Path, source: str) -> None:
    """Refuse a line longer than :data:`MAX_CSV_LINE`, reading at most that much at a time."""
    with p.open("rb") as fh:
        for n in itertools.count(1):
            line = fh.readline(MAX_CSV_LINE + 1)
            if not line:
                return
            if len(line.rstrip(b"\r\n")) > MAX_CSV_LINE:
                raise LogReadError(
                    source,
                    f"line {n} is longer than {MAX_CSV_LINE} bytes: not a CSV flight log (too "
                    "large to read)",
                )


def _csv_rows(
    path: str | os.PathLike[str],
) -> tuple[LogMeta | None, list[str], list[list[str]], int]:
    """(metadata, None without a quadlog-meta line; header, rows, line number of the header)
    of a CSV file; LogReadError for a file that is not a CSV table (not text, no header,
    ragged rows, repeated names)."""
    p = check_input_file(path)
    source = str(path)
    _check_line_lengths(p, source)
    try:
        text = p.read_bytes().decode("utf-8")
    except UnicodeDecodeError as err:
        raise LogReadError(source, "not a text CSV file (not UTF-8)") from err
    if "\x00" in text:
        raise LogReadError(source, "not a text CSV file (contains NUL bytes)")
    lines = text.splitlines()
    del text  # one copy of the text at a time from here on
    meta = None
    start = 0
    if lines and lines[0].startswith(CSV_META_PREFIX):
        meta = meta_from_json(lines[0][len(CSV_META_PREFIX) :], source, "the quadlog-meta line")
        start = 1
    while start < len(lines) and (not lines[start].strip() or lines[start].startswith("#")):
        start += 1
    if start >= len(lines):
        raise LogReadError(source, "no header line with column names")
    body_text = "\n".join(lines[start:])
    del lines[start:]
    try:
        rows = list(csv.reader(io.StringIO(body_text)))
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
    return meta, header, body, start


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
    return flightlog_from_columns(*read_table(path, "csv").exact(), str(path))


def _json_lists(values: list[str], name: str, source: str) -> NDArray[np.float64]:
    """Cells that hold JSON lists of numbers, all of one length, as an ``(n, k)`` array."""
    out: list[list[float]] = []
    width = None
    for i, text in enumerate(values):
        try:
            cell = json.loads(text)
        except (ValueError, RecursionError):
            cell = None
        if not isinstance(cell, list) or not all(
            isinstance(x, int | float) and not isinstance(x, bool) for x in cell
        ):
            shown = text if len(text) <= 40 else text[:37] + "..."
            raise LogReadError(
                source,
                f"column {name!r} at sample {i}: {shown!r} is neither a number nor a JSON list "
                "of numbers",
            )
        if width is None:
            width = len(cell)
        elif len(cell) != width:
            raise LogReadError(
                source,
                f"column {name!r} at sample {i}: a list of {len(cell)} numbers, where its first "
                f"sample has {width}",
            )
        out.append([float(x) for x in cell])
    arr = np.asarray(out, dtype=np.float64)
    return arr.reshape(len(values), width or 0)


def _column_array(col: pa.ChunkedArray) -> NDArray[Any]:
    """A numeric column without nulls as numpy: a one-chunk column is a view of Arrow's
    buffer (no copy: a one-hour log's 138 MB are not held twice; the table, decoded for this
    log alone, is kept alive by the view), else a copy joining the chunks."""
    typ = col.type
    if col.num_chunks == 1 and (pa.types.is_floating(typ) or pa.types.is_integer(typ)):
        # the data buffer itself (Array.to_numpy would import pandas: half a second)
        chunk = col.chunk(0)
        kind = "f" if pa.types.is_floating(typ) else "i" if pa.types.is_signed_integer(typ) else "u"
        dtype = np.dtype(f"={kind}{typ.bit_width // 8}")
        out: NDArray[Any] = np.frombuffer(
            chunk.buffers()[1], dtype=dtype, count=len(chunk), offset=chunk.offset * dtype.itemsize
        )
        return out
    joined: NDArray[Any] = col.to_numpy()
    return joined


@dataclasses.dataclass
class RawTable:
    """A table's columns by name, converted when asked for (:meth:`column`): ``(n,)`` for a
    numeric column, ``(n, k)`` for a list-valued one."""

    path: str
    format: str  # "csv" or "parquet"
    names: list[str]
    n_rows: int
    _csv_rows: list[list[str]] = dataclasses.field(default_factory=list, repr=False)
    _arrow: pa.Table | None = dataclasses.field(default=None, repr=False)
    _csv_meta: LogMeta | None = dataclasses.field(default=None, repr=False)

    @property
    def by_quadlog(self) -> bool:
        """Whether the file carries quadlog's metadata (Parquet key ``quadlog``, the CSV's
        ``# quadlog-meta:`` line)."""
        if self._arrow is not None:
            return PARQUET_META_KEY.encode() in (self._arrow.schema.metadata or {})
        return self._csv_meta is not None

    def exact(self) -> tuple[dict[str, NDArray[np.generic]], LogMeta]:
        """Every column as the file holds it (Parquet: its own numeric dtype; CSV: float64,
        correctly rounded) and the LogMeta it records (default when none): the project's own
        table, exactly. LogReadError names the first column that is not numeric."""
        columns: dict[str, NDArray[Any]] = {}
        if self._arrow is not None:
            for name, col in zip(self.names, self._arrow.columns, strict=True):
                typ = col.type
                numeric = pa.types.is_floating(typ) or pa.types.is_integer(typ)
                if not (numeric or pa.types.is_boolean(typ)):
                    raise LogReadError(self.path, f"column {name!r} is not numeric (type {typ})")
                if col.null_count:
                    msg = f"column {name!r} has {col.null_count} missing values"
                    raise LogReadError(self.path, msg)
                columns[name] = _column_array(col)
            raw = (self._arrow.schema.metadata or {}).get(PARQUET_META_KEY.encode())
            where = "metadata 'quadlog'"
            meta = meta_from_json(raw, self.path, where) if raw is not None else LogMeta()
            return columns, meta
        for name in self.names:
            values = self._csv_values(name)
            try:
                columns[name] = np.array([float(v) for v in values], dtype=np.float64)
            except ValueError:
                bad = _first_bad(values)
                assert bad is not None
                msg = f"column {name!r} is not numeric: {bad[1]!r} at sample {bad[0]}"
                if bad[1].lstrip().startswith("["):
                    msg += (
                        " (a list per cell: a lab export reads through --map with a [columns]"
                        " table)"
                    )
                raise LogReadError(self.path, msg) from None
        return columns, self._csv_meta if self._csv_meta is not None else LogMeta()

    def column(self, name: str) -> NDArray[np.float64]:
        """Column ``name`` as float64: ``(n,)`` numbers or ``(n, k)`` lists. LogReadError
        names the file, the column and the first bad sample."""
        if name not in self.names:
            raise KeyError(name)
        if self._arrow is not None:
            return self._arrow_column(name)
        values = self._csv_values(name)
        try:
            return np.array([float(v) for v in values], dtype=np.float64)
        except ValueError:
            pass
        if any(v.lstrip().startswith("[") for v in values):
            return _json_lists(values, name, self.path)
        bad = _first_bad(values)
        assert bad is not None
        raise LogReadError(
            self.path, f"column {name!r} is not numeric: {bad[1]!r} at sample {bad[0]}"
        )

    def _csv_values(self, name: str) -> list[str]:
        j = self.names.index(name)
        return [row[j] for row in self._csv_rows]

    def _arrow_column(self, name: str) -> NDArray[np.float64]:
        assert self._arrow is not None
        col = self._arrow.column(name).combine_chunks()
        typ = col.type
        if col.null_count:
            raise LogReadError(self.path, f"column {name!r} has {col.null_count} missing values")
        if pa.types.is_floating(typ) or pa.types.is_integer(typ) or pa.types.is_boolean(typ):
            return np.asarray(float64_values(col), dtype=np.float64)
        if pa.types.is_list(typ) or pa.types.is_large_list(typ) or pa.types.is_fixed_size_list(typ):
            inner = typ.value_type
            if not (pa.types.is_floating(inner) or pa.types.is_integer(inner)):
                raise LogReadError(
                    self.path, f"column {name!r} is a list of {inner}, not of numbers"
                )
            import pyarrow.compute as pc  # only for list columns: 0.3-0.8 s to import

            lengths = pc.list_value_length(col).to_numpy(zero_copy_only=False)
            if lengths.size and np.any(lengths != lengths[0]):
                i = int(np.flatnonzero(lengths != lengths[0])[0])
                raise LogReadError(
                    self.path,
                    f"column {name!r} at sample {i}: a list of {int(lengths[i])} numbers, "
                    f"where its first sample has {int(lengths[0])}",
                )
            flat = pc.list_flatten(col)
            if flat.null_count:
                raise LogReadError(self.path, f"column {name!r} has missing values in its lists")
            width = int(lengths[0]) if lengths.size else 0
            values = np.asarray(flat.to_numpy(zero_copy_only=False), dtype=np.float64)
            return values.reshape(len(col), width)
        if pa.types.is_string(typ) or pa.types.is_large_string(typ):
            texts = [str(x) for x in col.to_pylist()]
            try:
                return np.array([float(v) for v in texts], dtype=np.float64)
            except ValueError:
                return _json_lists(texts, name, self.path)
        raise LogReadError(self.path, f"column {name!r} is not numeric (type {typ})")


def read_table(path: str | os.PathLike[str], fmt: str) -> RawTable:
    """A CSV (``fmt="csv"``) or Parquet file's columns by name: for a column map
    (:meth:`RawTable.column`), or exactly as quadlog wrote them (:meth:`RawTable.exact`).

    Raises
    ------
    LogReadError
        Missing, empty, not a table of that format (one line naming the file).
    """
    source = str(path)
    if fmt == "parquet":
        p = check_input_file(path)
        with p.open("rb") as fh:
            head = fh.read(4)
        if head != PARQUET_MAGIC:
            raise LogReadError(source, "not a Parquet file (no 'PAR1' magic)")
        if arrow_can_name(p):
            table = _read_table(str(p), source)
        else:
            with p.open("rb") as fh:
                table = _read_table(pa.PythonFile(fh, mode="r"), source)
        return _arrow_table(table, source)
    meta, header, body, _ = _csv_rows(path)
    return RawTable(source, "csv", header, len(body), _csv_rows=body, _csv_meta=meta)


def _parquet_schema(path: str | os.PathLike[str]) -> tuple[list[str], int]:
    """A Parquet file's column names and row count from its footer (no data read)."""
    source = str(path)
    p = check_input_file(path)
    with p.open("rb") as fh:
        if fh.read(4) != PARQUET_MAGIC:
            raise LogReadError(source, "not a Parquet file (no 'PAR1' magic)")
        try:
            md = pq.ParquetFile(pa.PythonFile(fh, mode="r")).metadata
            names = list(md.schema.to_arrow_schema().names)
        except (pa.ArrowException, OSError) as err:
            first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise LogReadError(source, f"not a readable Parquet file ({first})") from err
        except UnicodeDecodeError as err:
            byte = err.object[err.start]
            reason = f"a column name is not UTF-8 (byte 0x{byte:02x}): the file is damaged"
            raise LogReadError(source, f"not a readable Parquet file ({reason})") from None
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise LogReadError(source, f"column {dup!r} appears more than once")
    return names, int(md.num_rows)


def _table_raw(path: str | os.PathLike[str], fmt: str, names: list[str], n: int) -> RawLog:
    return RawLog(
        path=str(path),
        format=fmt,
        topics=[TopicInfo(name, "column", n, fmt) for name in names],
        metadata={"rows": n},
    )


def scan_table(path: str | os.PathLike[str], fmt: str) -> RawLog:
    """A table's columns as topics, each with the file's row count (Parquet: from its footer,
    nothing decoded; CSV: its header and rows)."""
    if fmt == "parquet":
        names, n = _parquet_schema(path)
    else:
        _, names, body, _ = _csv_rows(path)
        n = len(body)
    return _table_raw(path, fmt, names, n)


def read_table_raw(path: str | os.PathLike[str], fmt: str) -> RawLog:
    """As :func:`scan_table`, with the table itself in ``RawLog.table`` (:class:`RawTable`):
    the tabular profile (:mod:`quadlog.io.profiles.tables`) makes the FlightLog of it."""
    table = read_table(path, fmt)
    raw = _table_raw(path, fmt, table.names, table.n_rows)
    raw.table = table
    return raw
