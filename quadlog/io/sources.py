"""Which reader a path needs, and the two calls every reader answers: scan and read.

``scan_raw`` lists topics and counts without decoding; ``read_raw`` decodes the topics asked
for. Formats are recognised by content (magic bytes; a directory with ``metadata.yaml`` is a
rosbag2 bag) as well as by name.
"""

from __future__ import annotations

import os
from collections.abc import Collection, Mapping, Sequence
from pathlib import Path

from quadlog.io.detect import detect_format
from quadlog.io.errors import LogReadError
from quadlog.io.raw import RawLog

__all__ = ["read_raw", "scan_raw", "source_format"]

_ULOG_MAGIC = b"ULog\x01\x12\x35"


def source_format(path: str | os.PathLike[str]) -> str:
    """``"rosbag2"``, ``"ulog"``, ``"mcap"``, ``"ros1bag"``, ``"parquet"`` or ``"csv"``."""
    p = Path(path)
    try:
        p.stat()
    except FileNotFoundError:
        pass  # said below, by the reader that is asked
    except OSError as err:  # a name over NAME_MAX, a symlink loop
        raise LogReadError(str(path), f"cannot access: {err.strerror or err}") from None
    if p.is_dir():
        if (p / "metadata.yaml").is_file():
            return "rosbag2"
        if any(p.glob("*.mcap")) or any(p.glob("*.db3")):
            return "rosbag2"
        raise LogReadError(str(path), "directory is not a rosbag2 bag (no metadata.yaml)")
    if p.is_file():
        with p.open("rb") as fh:
            head = fh.read(8)
        if head.startswith(_ULOG_MAGIC):
            return "ulog"
        if p.suffix.lower() == ".ulg":
            if not head:
                raise LogReadError(str(path), "file is empty")
            raise LogReadError(
                str(path), "has suffix '.ulg' but is not a PX4 ULog (bad magic bytes)"
            )
        if p.suffix.lower() == ".db3":
            return "rosbag2"
    return str(detect_format(path))


def scan_raw(path: str | os.PathLike[str]) -> RawLog:
    """Topics, types and counts (the file's own statistics) without decoding messages."""
    fmt = source_format(path)
    if fmt in ("mcap", "ros1bag", "rosbag2"):
        from quadlog.io.readers import ros

        scan = {"mcap": ros.scan_mcap, "ros1bag": ros.scan_bag, "rosbag2": ros.scan_rosbag2}
        return scan[fmt](path)
    if fmt == "ulog":
        from quadlog.io.readers.ulog import scan_ulog

        return scan_ulog(path)
    raise LogReadError(str(path), f"{fmt} files hold an aligned FlightLog, not raw topics")


def read_raw(
    path: str | os.PathLike[str],
    topics: Collection[str] | None = None,
    fields: Mapping[str, Sequence[str]] | None = None,
) -> RawLog:
    """Decode ``topics`` (all decodable ones when None) into per-topic series.

    ``fields``: for ROS logs, per topic, the prefixes of the field names to decode (the
    others are not decoded at all); topics it does not name get every field.
    """
    fmt = source_format(path)
    out: RawLog
    if fmt == "mcap":
        from quadlog.io.readers.ros import read_mcap

        out = read_mcap(path, topics, fields)
        return out
    if fmt == "ros1bag":
        from quadlog.io.readers.ros import read_bag

        out = read_bag(path, topics, fields)
        return out
    if fmt == "rosbag2":
        from quadlog.io.readers.ros import read_rosbag2

        out = read_rosbag2(path, topics, fields)
        return out
    if fmt == "ulog":
        from quadlog.io.readers.ulog import read_ulog

        out = read_ulog(path, topics)
        return out
    raise LogReadError(str(path), f"{fmt} files hold an aligned FlightLog, not raw topics")
