"""The data model: :class:`FlightLog` and its metadata."""

from quadlog.model.flightlog import (
    OPTIONAL_GROUPS,
    REQUIRED_COLUMNS,
    FlightLog,
    LogMeta,
)

__all__ = ["OPTIONAL_GROUPS", "REQUIRED_COLUMNS", "FlightLog", "LogMeta"]
