"""The tabular profile: a table's RawLog (Parquet or CSV, its content in ``RawLog.table``)
into a FlightLog.

quadlog's own tables come back exactly (:func:`flightlog_from_own_table`: every column as the
file holds it, the LogMeta it records); a lab's export goes through the ``[columns]`` of its
map (:func:`quadlog.io.profiles.columns.flightlog_from_table`, given ``RawLog.table``).
"""

from __future__ import annotations

from quadlog.io.containers.tabular import RawTable, flightlog_from_columns
from quadlog.io.errors import LogReadError
from quadlog.io.raw import RawLog
from quadlog.model.flightlog import FlightLog

__all__ = ["flightlog_from_own_table", "table_of"]


def table_of(raw: RawLog) -> RawTable:
    """The table a tabular RawLog holds; LogReadError when it was scanned, not read."""
    if raw.table is None:
        raise LogReadError(raw.path, f"{raw.format} file scanned, not read: no table to convert")
    return raw.table


def flightlog_from_own_table(raw: RawLog) -> FlightLog:
    """The FlightLog a Parquet or CSV file holds, exactly: its columns bitwise (Parquet: their
    own dtype; CSV: correctly rounded floats) and its recorded LogMeta (default when none).

    Raises
    ------
    LogReadError
        A column that is not numeric, malformed metadata.
    LogValidationError
        The columns do not make a valid FlightLog (e.g. a required column is missing).
    """
    return flightlog_from_columns(*table_of(raw).exact(), raw.path)
