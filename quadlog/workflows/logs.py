"""Opening the logs a workflow is asked about: one rule for every command (the topic map, the
mass, whether the map can apply to the log at all)."""

from __future__ import annotations

import os
from collections.abc import Sequence

from quadlog.errors import InvalidValueError
from quadlog.model.flightlog import FlightLog

__all__ = ["LogInput", "check_map_applies", "open_logs", "reader_warnings"]

LogInput = str | os.PathLike[str] | FlightLog
"""A log as a workflow takes it: a path (any supported format) or an opened FlightLog."""

# the formats a topic map is read for: ROS logs (topics) and tables (a [columns] map)
_MAP_FORMATS = {"mcap", "bag", "rosbag2", "parquet", "csv"}


def check_map_applies(path: str | os.PathLike[str], topic_map: str | None) -> None:
    """A topic map given for a log it cannot apply to (a PX4 ULog, read with its own
    profile) is refused in one line, not ignored."""
    if topic_map is None:
        return
    from quadlog.io.detect import detect_format

    fmt = detect_format(path)
    if fmt not in _MAP_FORMATS:
        raise InvalidValueError(
            "--map",
            f"{topic_map} cannot apply to {os.fspath(path)}: it is a {fmt} log, read with its "
            "own profile (a topic map is for ROS logs and CSV/Parquet exports)",
        )


def open_logs(
    logs: Sequence[LogInput], topic_map: str | None = None, mass: float | None = None
) -> list[FlightLog]:
    """The FlightLogs of ``logs`` (paths are opened with ``topic_map`` and ``mass``; opened
    logs are taken as they are). Errors name the file and what is wrong."""
    from quadlog.io.ingest import open_log
    from quadlog.io.profiles import load_map

    tmap = load_map(topic_map) if topic_map is not None else None
    out = []
    for lg in logs:
        if isinstance(lg, FlightLog):
            out.append(lg)
            continue
        check_map_applies(lg, topic_map)
        out.append(open_log(lg, tmap, mass))
    return out


def reader_warnings(logs: Sequence[FlightLog]) -> list[str]:
    """What the readers found (a truncated file, skipped messages), one line per warning,
    named by log: it belongs beside every answer from these logs."""
    return [f"{lg.source}: {w}" for lg in logs for w in lg.meta.extra.get("reader_warnings") or []]
