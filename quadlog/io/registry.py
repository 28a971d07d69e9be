"""The one reader registry: a :class:`ContainerReader` per raw format, and the two calls every
reader answers (``scan``: topics and the file's own counts, nothing decoded; ``read``: the
topics asked for, decoded into :class:`~quadlog.io.raw.Series`).

The format comes from :func:`quadlog.io.detect.detect_format` (the one sniffer), and every
format it knows has a reader here: the ROS containers, PX4 ULog, ArduPilot DataFlash, MAVLink
telemetry (``.tlog``), and
tables (Parquet, CSV: their columns as topics with the file's row count, the table itself in
``RawLog.table`` once read). Tests (or a plugin) can register a reader of their own with
:func:`register`.
"""

from __future__ import annotations

import os
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

from quadlog.io.detect import Format, detect_format
from quadlog.io.errors import LogReadError
from quadlog.io.raw import RawLog

__all__ = ["READERS", "ContainerReader", "read_raw", "reader_for", "register", "scan_raw"]

Path_ = str | os.PathLike[str]
Fields = Mapping[str, Sequence[str]] | None


class ContainerReader(Protocol):
    """A file format's reader: ``file -> RawLog``, raising only :class:`LogReadError`."""

    @property
    def name(self) -> str: ...

    def scan(self, path: Path_) -> RawLog: ...

    def read(
        self,
        path: Path_,
        topics: Collection[str] | None,
        fields: Fields,
        *,
        attachments: Collection[str] = (),
        texts: Collection[str] = (),
        candidates: bool = False,
    ) -> RawLog:
        """``attachments``: names of attachments whose data to hand over (CRC checked; MCAP);
        ``texts``: topics whose first ``std_msgs/String`` to hand over (ROS 1 bags);
        ``candidates``: ``topics`` are a profile's candidates, those the file lacks are not
        warned about (ULog, DataFlash). A format that has no such thing ignores them."""
        ...


@dataclass(frozen=True)
class _Ros:
    name: str

    def scan(self, path: Path_) -> RawLog:
        from quadlog.io.containers import bag, mcap, rosbag2

        scan = {"mcap": mcap.scan_mcap, "ros1bag": bag.scan_bag, "rosbag2": rosbag2.scan_rosbag2}
        return scan[self.name](path)

    def read(
        self,
        path: Path_,
        topics: Collection[str] | None,
        fields: Fields,
        *,
        attachments: Collection[str] = (),
        texts: Collection[str] = (),
        candidates: bool = False,
    ) -> RawLog:
        from quadlog.io.containers import bag, mcap, rosbag2

        if self.name == "mcap":
            return mcap.read_mcap(path, topics, fields, attachments=attachments)
        if self.name == "ros1bag":
            return bag.read_bag(path, topics, fields, texts=texts)
        return rosbag2.read_rosbag2(path, topics, fields)


@dataclass(frozen=True)
class _Ulog:
    name: str = "ulog"

    def scan(self, path: Path_) -> RawLog:
        from quadlog.io.containers.ulog import scan_ulog

        return scan_ulog(path)

    def read(
        self,
        path: Path_,
        topics: Collection[str] | None,
        fields: Fields,
        *,
        attachments: Collection[str] = (),
        texts: Collection[str] = (),
        candidates: bool = False,
    ) -> RawLog:
        from quadlog.io.containers.ulog import read_ulog

        # a ULog's topics are flat already: fields are cheap
        return read_ulog(path, topics, candidates=candidates)


@dataclass(frozen=True)
class _DataFlash:
    name: str = "dataflash"

    def scan(self, path: Path_) -> RawLog:
        from quadlog.io.containers.dataflash import scan_dataflash

        return scan_dataflash(path)

    def read(
        self,
        path: Path_,
        topics: Collection[str] | None,
        fields: Fields,
        *,
        attachments: Collection[str] = (),
        texts: Collection[str] = (),
        candidates: bool = False,
    ) -> RawLog:
        from quadlog.io.containers.dataflash import read_dataflash

        # one type is one fixed layout: fields are cheap
        return read_dataflash(path, topics, candidates=candidates)


@dataclass(frozen=True)
class _Tlog:
    name: str = "tlog"

    def scan(self, path: Path_) -> RawLog:
        from quadlog.io.containers.tlog import scan_tlog

        return scan_tlog(path)

    def read(
        self,
        path: Path_,
        topics: Collection[str] | None,
        fields: Fields,
        *,
        attachments: Collection[str] = (),
        texts: Collection[str] = (),
        candidates: bool = False,
    ) -> RawLog:
        from quadlog.io.containers.tlog import read_tlog

        return read_tlog(path, topics)


@dataclass(frozen=True)
class _Table:
    name: str  # "parquet" or "csv"

    def scan(self, path: Path_) -> RawLog:
        from quadlog.io.containers.tabular import scan_table

        return scan_table(path, self.name)

    def read(
        self,
        path: Path_,
        topics: Collection[str] | None,
        fields: Fields,
        *,
        attachments: Collection[str] = (),
        texts: Collection[str] = (),
        candidates: bool = False,
    ) -> RawLog:
        from quadlog.io.containers.tabular import read_table_raw

        # columns are converted when a profile asks for them: the whole table is handed over
        return read_table_raw(path, self.name)


READERS: dict[str, ContainerReader] = {
    "mcap": _Ros("mcap"),
    "ros1bag": _Ros("ros1bag"),
    "rosbag2": _Ros("rosbag2"),
    "ulog": _Ulog(),
    "dataflash": _DataFlash(),
    "tlog": _Tlog(),
    "parquet": _Table("parquet"),
    "csv": _Table("csv"),
}


def register(fmt: str, reader: ContainerReader) -> None:
    """Read ``fmt`` with ``reader`` from now on (replacing the built-in one, if any)."""
    READERS[fmt] = reader


def reader_for(path: Path_) -> ContainerReader:
    """The reader of the format at ``path`` (LogReadError when none is registered)."""
    fmt: Format = detect_format(path)
    reader = READERS.get(fmt)
    if reader is None:
        raise LogReadError(str(path), f"no reader is registered for {fmt} files")
    return reader


def scan_raw(path: Path_) -> RawLog:
    """Topics, types and counts (the file's own statistics) without decoding messages."""
    return reader_for(path).scan(path)


def read_raw(
    path: Path_,
    topics: Collection[str] | None = None,
    fields: Fields = None,
    *,
    attachments: Collection[str] = (),
    texts: Collection[str] = (),
    candidates: bool = False,
) -> RawLog:
    """Decode ``topics`` (all decodable ones when None) into per-topic series.

    ``fields``: for ROS logs, per topic, the prefixes of the field names to decode (the
    others are not decoded at all); topics it does not name get every field. ``attachments``
    and ``texts``: what else the file holds for a profile, handed over in the RawLog
    (:class:`~quadlog.io.raw.RawLog`), so that no profile opens a file. ``candidates``: the
    topics are a profile's candidates (ULog, DataFlash: those missing are not warned about).
    """
    reader = reader_for(path)
    return reader.read(
        path, topics, fields, attachments=attachments, texts=texts, candidates=candidates
    )
