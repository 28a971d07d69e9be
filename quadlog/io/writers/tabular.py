"""The project's own tabular formats, written: Parquet and CSV, exact round trips of a
FlightLog (see :mod:`quadlog.io.containers.tabular` for the layout and the readers). Every
writer goes through :func:`~quadlog.io.atomic.atomic_output`.
"""

from __future__ import annotations

import os
from typing import IO

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray

from quadlog.errors import OutputError
from quadlog.io.atomic import atomic_output
from quadlog.io.containers.tabular import CSV_META_PREFIX, PARQUET_META_KEY, arrow_can_name
from quadlog.model.flightlog import FlightLog

__all__ = ["float64_array", "parquet_bytes", "write_csv", "write_parquet"]


def float64_array(values: NDArray[np.generic]) -> pa.Array:
    """``values`` as an Arrow float64 array without nulls (NaN stays NaN): what
    ``pa.array(values, type=pa.float64())`` gives, made from the values' buffer instead.
    ``pa.array`` imports pandas on its first call (to ask whether the values are a pandas
    object), half a second of a command that writes one log."""
    a = np.ascontiguousarray(values, dtype=np.float64)
    return pa.Array.from_buffers(pa.float64(), len(a), [None, pa.py_buffer(a)])


def _arrow_table(log: FlightLog) -> pa.Table:
    arrays = [float64_array(log[name]) for name in log.columns]
    schema = pa.schema(
        [pa.field(name, pa.float64(), nullable=False) for name in log.columns],
        metadata={PARQUET_META_KEY: log.meta.to_json()},
    )
    return pa.Table.from_arrays(arrays, schema=schema)


def _write_parquet_to(log: FlightLog, where: str | IO[bytes] | pa.NativeFile) -> None:
    # No dictionary encoding: flight-log columns are floats that rarely repeat, so the dictionary
    # is built only to be discarded; without it a 30 s log at 100 Hz (48 columns) is written
    # 2.4x faster and comes out about 17 % smaller (7.5 vs 18 ms, 896 vs 1,078 KiB, zstd).
    pq.write_table(_arrow_table(log), where, compression="zstd", use_dictionary=False)


def parquet_bytes(log: FlightLog) -> bytes:
    """The Parquet encoding of ``log`` as bytes (used for the MCAP attachment)."""
    sink = pa.BufferOutputStream()
    _write_parquet_to(log, sink)
    return bytes(sink.getvalue().to_pybytes())


def write_parquet(log: FlightLog, path: str | os.PathLike[str]) -> None:
    """Write ``log`` to a Parquet file (atomically), metadata under the key ``quadlog``."""
    with atomic_output(path) as tmp:
        if arrow_can_name(tmp):
            _write_parquet_to(log, str(tmp))
        else:  # Arrow takes UTF-8 paths only; any name the OS allows goes through a file
            with tmp.open("wb") as fh:
                _write_parquet_to(log, fh)


def write_csv(log: FlightLog, path: str | os.PathLike[str]) -> None:
    """Write ``log`` to CSV (atomically): meta comment line, header, shortest-repr floats."""
    names = log.columns
    for name in names:
        if any(ch in name for ch in ',"\r\n') or name.startswith("#"):
            raise OutputError(str(path), f"column name {name!r} cannot be written to CSV")
    cols = [list(map(repr, log[name].tolist())) for name in names]
    with atomic_output(path) as tmp, tmp.open("w", encoding="utf-8", newline="\n") as fh:
        fh.write(CSV_META_PREFIX + log.meta.to_json() + "\n")
        fh.write(",".join(names) + "\n")
        fh.writelines(",".join(row) + "\n" for row in zip(*cols, strict=True))
