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

import importlib
import os
from collections.abc import Callable, Collection, Mapping, Sequence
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
class _Flat:
    """A log of flat records (PX4 ULog, ArduPilot DataFlash, MAVLink telemetry): a record's
    fields are cheap, so ``fields`` is not needed. Read by ``scan_<name>`` and ``read_<name>``
    of ``quadlog.io.containers.<name>``, imported when first asked; ``candidates`` is passed
    where the reader warns of missing topics."""

    name: str
    candidates: bool = True

    def _call(self, what: str) -> Callable[..., RawLog]:
        mod = importlib.import_module(f"quadlog.io.containers.{self.name}")
        fn: Callable[..., RawLog] = getattr(mod, f"{what}_{self.name}")
        return fn

    def scan(self, path: Path_) -> RawLog:
        return self._call("scan")(path)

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
        if self.candidates:
            return self._call("read")(path, topics, candidates=candidates)
        return self._call("read")(path, topics)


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
    "ulog": _Flat("ulog"),
    "dataflash": _Flat("dataflash"),
    "tlog": _Flat("tlog", candidates=False),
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
