"""Readers and writers of the project's own log formats.

- :func:`write_log` / :func:`read_log` pick the format from the suffix (and, when reading, the
  content): ``.mcap`` (ROS 2, ENU/FLU, with the exact NED table attached), ``.bag`` (ROS 1),
  ``.parquet`` and ``.csv`` (exact FlightLog round trips, metadata included).
- :func:`describe` summarises a file (format, topics, counts, duration, columns, metadata).
- Every writer goes through :func:`atomic_output`: nothing half-written is left behind.

Errors: :class:`~quadlog.errors.OutputError` for paths that cannot be written,
:class:`LogReadError` for files that cannot be read, and
:class:`~quadlog.errors.LogValidationError` for content that is not a valid FlightLog.
"""

from __future__ import annotations

import os
from pathlib import Path

from quadlog.errors import OutputError
from quadlog.io.align import AlignSettings
from quadlog.io.atomic import atomic_output
from quadlog.io.containers.tabular import read_csv, read_parquet
from quadlog.io.detect import FORMAT_SUFFIXES, LogFormat, detect_format
from quadlog.io.errors import LogReadError
from quadlog.io.info import describe
from quadlog.io.ingest import flightlog_from_ros_topics, open_log, read_quadlog_ros
from quadlog.io.profiles.maps import TopicMap, load_map
from quadlog.io.registry import read_raw, scan_raw
from quadlog.io.writers.ros import write_bag, write_mcap
from quadlog.io.writers.tabular import write_csv, write_parquet
from quadlog.model.flightlog import FlightLog

__all__ = [
    "FORMAT_SUFFIXES",
    "AlignSettings",
    "LogFormat",
    "LogReadError",
    "TopicMap",
    "atomic_output",
    "describe",
    "detect_format",
    "flightlog_from_ros_topics",
    "load_map",
    "open_log",
    "read_csv",
    "read_log",
    "read_parquet",
    "read_quadlog_ros",
    "read_raw",
    "scan_raw",
    "write_bag",
    "write_csv",
    "write_log",
    "write_mcap",
    "write_parquet",
]

_WRITERS = {
    "mcap": write_mcap,
    "ros1bag": write_bag,
    "parquet": write_parquet,
    "csv": write_csv,
}


def write_log(log: FlightLog, path: str | os.PathLike[str]) -> None:
    """Write ``log`` in the format its suffix names: ``.mcap``, ``.bag``, ``.parquet``, ``.csv``.

    Raises
    ------
    OutputError
        Unknown suffix, or the path cannot be written.
    """
    suffix = Path(path).suffix
    fmt = FORMAT_SUFFIXES.get(suffix.lower())
    if fmt is None:
        reason = f"unknown output format {suffix!r}" if suffix else "no format suffix"
        raise OutputError(str(path), f"{reason}; use .mcap, .bag, .parquet or .csv")
    _WRITERS[fmt](log, path)


read_log = open_log
"""Read any supported log into a FlightLog: another name of :func:`open_log` (one read path).
The project's own Parquet, CSV and MCAP come back exactly, ROS 1 bags it wrote are rebuilt
from their topics; other ROS logs and PX4 ULog go through a profile and the aligner."""
