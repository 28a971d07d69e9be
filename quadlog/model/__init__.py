"""The data model: :class:`FlightLog` and its metadata.

The names below are imported on first use (:mod:`quadlog._lazy`): ``quadlog.model.fleet``
is imported without numpy."""

from __future__ import annotations

from typing import TYPE_CHECKING

from quadlog._lazy import lazy_names

if TYPE_CHECKING:
    from quadlog.model.flightlog import (
        OPTIONAL_GROUPS,
        REQUIRED_COLUMNS,
        FlightLog,
        LogMeta,
    )

__all__ = ["OPTIONAL_GROUPS", "REQUIRED_COLUMNS", "FlightLog", "LogMeta"]

__getattr__ = lazy_names(
    __name__,
    {
        "OPTIONAL_GROUPS": "quadlog.model.flightlog",
        "REQUIRED_COLUMNS": "quadlog.model.flightlog",
        "FlightLog": "quadlog.model.flightlog",
        "LogMeta": "quadlog.model.flightlog",
    },
)
