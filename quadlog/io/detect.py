"""The one sniffer: which format a path holds, from its content (checked against its suffix).

Formats: ``rosbag2`` (a directory with ``metadata.yaml``, or its ``.db3``), ``ulog`` (PX4),
``dataflash`` (ArduPilot ``.BIN``: it starts with its first FMT record, ``a3 95 80``), ``tlog``
(MAVLink telemetry: records of a big-endian microsecond Unix time and a MAVLink packet),
``mcap``, ``ros1bag``, and the project's own ``parquet`` and ``csv``. Every reader, the facade
and ``quadlog info`` ask this module; nothing else looks at magic bytes.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

from quadlog.io.containers.tlog import looks_like_tlog
from quadlog.io.errors import LogReadError, check_input_file

__all__ = ["FORMAT_SUFFIXES", "Format", "LogFormat", "detect_format"]

LogFormat = Literal["mcap", "ros1bag", "parquet", "csv"]
"""The formats quadlog writes (the suffix of ``-o`` picks one)."""
Format = Literal["mcap", "ros1bag", "rosbag2", "ulog", "dataflash", "tlog", "parquet", "csv"]
"""Every format quadlog reads."""

ULOG_MAGIC = b"ULog\x01\x12\x35"
DATAFLASH_MAGIC = b"\xa3\x95\x80"  # a record header and the FMT type, a DataFlash log's start
# (by content only: ".bin" is too common a suffix to claim a file by)

FORMAT_SUFFIXES: dict[str, LogFormat] = {
    ".mcap": "mcap",
    ".bag": "ros1bag",
    ".parquet": "parquet",
    ".csv": "csv",
}

_MAGIC: tuple[tuple[bytes, LogFormat], ...] = (
    (b"\x89MCAP", "mcap"),
    (b"#ROSBAG V2.0", "ros1bag"),
    (b"PAR1", "parquet"),
)
_NAMES: dict[LogFormat, str] = {
    "mcap": "an MCAP file",
    "ros1bag": "a ROS 1 bag",
    "parquet": "a Parquet file",
    "csv": "a CSV text file",
}


def _looks_like_text(head: bytes) -> bool:
    if b"\x00" in head:
        return False
    try:
        head.decode("utf-8")
    except UnicodeDecodeError as err:
        # A multi-byte character cut at the end of the sample is still text.
        return err.start >= len(head) - 3 and err.reason == "unexpected end of data"
    return True


def _has_time_header(head: bytes) -> bool:
    """Whether the first non-comment line of a text file is a CSV header with a ``t`` column."""
    for line in head.decode("utf-8", errors="replace").splitlines():
        if line.strip() and not line.startswith("#"):
            return "t" in [f.strip() for f in line.split(",")]
    return False


def detect_format(path: str | os.PathLike[str]) -> Format:
    """Detect the format by content (magic bytes; CSV when it is text), checked against suffix.

    A directory is a rosbag2 bag when it has ``metadata.yaml`` (or ``*.mcap``/``*.db3``
    storage files); a ``.db3`` file is rosbag2 storage.

    Raises
    ------
    LogReadError
        The file is missing, empty, of unknown content, or its content contradicts a known
        suffix (e.g. ``x.parquet`` that is text).
    """
    p = Path(path)
    try:
        p.stat()
    except FileNotFoundError:
        pass  # said by check_input_file below
    except OSError as err:  # a name over NAME_MAX, a symlink loop
        raise LogReadError(str(path), f"cannot access: {err.strerror or err}") from None
    try:
        if p.is_dir():
            if (p / "metadata.yaml").is_file() or any(p.glob("*.mcap")) or any(p.glob("*.db3")):
                return "rosbag2"
            raise LogReadError(str(path), "directory is not a rosbag2 bag (no metadata.yaml)")
        p = check_input_file(path)
        with p.open("rb") as fh:
            head = fh.read(4096)
    except OSError as err:  # unreadable (EACCES), a directory that cannot be listed
        raise LogReadError(str(path), f"cannot read: {err.strerror or err}") from None
    if head.startswith(ULOG_MAGIC):
        return "ulog"
    if head.startswith(DATAFLASH_MAGIC):
        return "dataflash"
    if looks_like_tlog(head):
        return "tlog"
    if p.suffix.lower() == ".tlog":
        raise LogReadError(
            str(path), "has suffix '.tlog' but is not a MAVLink telemetry log (no timed packets)"
        )
    if p.suffix.lower() == ".ulg":
        raise LogReadError(str(path), "has suffix '.ulg' but is not a PX4 ULog (bad magic bytes)")
    if p.suffix.lower() == ".db3":
        return "rosbag2"
    found: LogFormat | None = next((fmt for magic, fmt in _MAGIC if head.startswith(magic)), None)
    if found is None and _looks_like_text(head):
        found = "csv"
        if p.suffix.lower() not in FORMAT_SUFFIXES and not _has_time_header(head):
            raise LogReadError(
                str(path), "unknown format: text that is not a CSV flight log (no header with 't')"
            )
    expected = FORMAT_SUFFIXES.get(p.suffix.lower())
    if found is None:
        what = f"not {_NAMES[expected]}" if expected else "unknown format"
        raise LogReadError(
            str(path),
            f"{what} (content is not MCAP, ROS 1 bag, PX4 ULog, ArduPilot DataFlash, MAVLink "
            "telemetry, Parquet or CSV)",
        )
    if expected is not None and expected != found:
        msg = f"has suffix {p.suffix!r} but the content is {_NAMES[found]}"
        raise LogReadError(str(path), msg)
    return found
