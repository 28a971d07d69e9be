"""Readers and writers of the project's own log formats.

- :func:`write_log` / :func:`read_log` pick the format from the suffix (and, when reading, the
  content): ``.mcap`` (ROS 2, ENU/FLU, with the exact NED table attached), ``.bag`` (ROS 1),
  ``.parquet`` and ``.csv`` (exact FlightLog round trips, metadata included).
- :func:`describe` summarises a file (format, topics, counts, duration, columns, metadata).
- Every writer goes through :func:`atomic_output`: nothing half-written is left behind.

Errors: :class:`~quadlog.errors.OutputError` for paths that cannot be written,
:class:`LogReadError` for files that cannot be read, and
:class:`~quadlog.errors.LogValidationError` for content that is not a valid FlightLog.

The names below are imported on first use (:mod:`quadlog._lazy`): ``quadlog.io.info`` or
a ULog's reader is imported without the other formats' readers, the writers and numba.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

from quadlog._lazy import lazy_names
from quadlog.errors import OutputError
from quadlog.io.detect import FORMAT_SUFFIXES, LogFormat, detect_format
from quadlog.io.errors import LogReadError

if TYPE_CHECKING:
    from quadlog.io.align import AlignSettings
    from quadlog.io.atomic import atomic_output
    from quadlog.io.containers.tabular import read_csv, read_parquet
    from quadlog.io.info import describe
    from quadlog.io.ingest import flightlog_from_ros_topics, open_log, read_quadlog_ros
    from quadlog.io.ingest import open_log as read_log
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

__getattr__ = lazy_names(
    __name__,
    {
        "AlignSettings": "quadlog.io.align",
        "atomic_output": "quadlog.io.atomic",
        "read_csv": "quadlog.io.containers.tabular",
        "read_parquet": "quadlog.io.containers.tabular",
        "describe": "quadlog.io.info",
        "flightlog_from_ros_topics": "quadlog.io.ingest",
        "open_log": "quadlog.io.ingest",
        "read_quadlog_ros": "quadlog.io.ingest",
        "TopicMap": "quadlog.io.profiles.maps",
        "load_map": "quadlog.io.profiles.maps",
        "read_raw": "quadlog.io.registry",
        "scan_raw": "quadlog.io.registry",
        "write_bag": "quadlog.io.writers.ros",
        "write_mcap": "quadlog.io.writers.ros",
        "write_csv": "quadlog.io.writers.tabular",
        "write_parquet": "quadlog.io.writers.tabular",
        # read_log: another name of open_log (one read path). The project's own Parquet, CSV
        # and MCAP come back exactly, ROS 1 bags it wrote are rebuilt from their topics; other
        # ROS logs and PX4 ULog go through a profile and the aligner.
        "read_log": "quadlog.io.ingest:open_log",
    },
)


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
    if fmt in ("mcap", "ros1bag"):
        from quadlog.io.writers.ros import write_bag, write_mcap

        (write_mcap if fmt == "mcap" else write_bag)(log, path)
    else:
        from quadlog.io.writers.tabular import write_csv, write_parquet

        (write_parquet if fmt == "parquet" else write_csv)(log, path)
