"""ROS 1 bags v2.0 into :class:`~quadlog.io.raw.RawLog` (:func:`scan_bag`, :func:`read_bag`):
rosbags' reader (uncompressed, bz2 and lz4 chunks, unsorted chunks, gaps before the index),
messages decoded on quadlog's fast path.
"""

from __future__ import annotations

import os
import struct
from collections import defaultdict
from collections.abc import Collection
from pathlib import Path
from typing import TYPE_CHECKING, Any

from quadlog.io.containers._decode import (
    RawMessages,
    normalize_msgtype,
)
from quadlog.io.containers._roscommon import (
    BAG_MAGIC,
    Budget,
    Conn,
    Fields,
    ReadError,
    Source,
    Want,
    assemble,
    bounded_decompress,
    check_file,
    check_topics,
    first_line,
    guarded_read,
    topic_filter,
)
from quadlog.io.errors import LogReadError
from quadlog.io.raw import RawLog

if TYPE_CHECKING:
    from rosbags.rosbag1 import Reader

__all__ = ["STRING_TYPE", "read_bag", "scan_bag", "string_data"]


def bound_chunks(reader: Any, path: Path) -> None:
    """Give every chunk of an open rosbags reader a decompressor bounded by the chunk's own
    stated ``size`` and by the expansion budget (:class:`Budget`), checked before anything is
    decompressed: rosbags decompresses a chunk whole, whatever it expands to."""
    from rosbags.rosbag1.reader import Chunk, Header, RecordType

    try:
        budget = Budget(path.stat().st_size)
    except ReadError as err:
        raise LogReadError(str(path), str(err)) from None
    bio = reader.bio
    for k, (pos, chunk) in enumerate(sorted(reader.chunks.items()), start=1):
        what = f"chunk {k} of {path.name}"
        bio.seek(pos)
        header = Header.read(bio, RecordType.CHUNK)
        compression = header.get_string("compression")
        size = header.get_uint32("size")
        if compression != "none":
            try:
                budget.take(pos, what, chunk.datasize, size)
            except ReadError as err:
                raise LogReadError(str(path), str(err)) from None

        def decompress(data: bytes, c: str = compression, n: int = size, w: str = what) -> bytes:
            try:
                return bounded_decompress(c, data, n, w)
            except ReadError as err:
                raise LogReadError(str(path), str(err)) from None

        reader.chunks[pos] = Chunk(chunk.datasize, chunk.datapos, decompress)


STRING_TYPE = "std_msgs/msg/String"


def string_data(data: bytes | memoryview) -> str:
    """The ``data`` of one ROS 1 ``std_msgs/String`` message (rosbags' deserialiser)."""
    from rosbags.typesys import Stores, get_typestore

    msg: Any = get_typestore(Stores.ROS1_NOETIC).deserialize_ros1(data, STRING_TYPE)
    return str(msg.data)


def _texts(reader: Reader, texts: Collection[str]) -> dict[str, str]:
    """The first ``std_msgs/String`` of each topic in ``texts`` the bag has, by topic; a topic
    of another type is refused (ReadError)."""
    singles = [c for c in reader.connections if c.topic in texts]
    for conn in singles:
        if normalize_msgtype(conn.msgtype) != STRING_TYPE:
            msg = f"topic {conn.topic!r} has type {conn.msgtype!r}, expected {STRING_TYPE!r}"
            raise ReadError(msg)
    out: dict[str, str] = {}
    if singles:
        for conn, _, raw in reader.messages(connections=singles):
            if conn.topic not in out:
                out[conn.topic] = string_data(raw)
    return out


def _bag_source(path: Path, want: Want | None, texts: Collection[str] = ()) -> Source:
    from rosbags.rosbag1 import Reader, ReaderError

    check_file(path)
    with path.open("rb") as fh:
        head = fh.read(len(BAG_MAGIC))
    if not head.startswith(b"#ROSBAG V"):
        raise ReadError("not a ROS 1 bag (no '#ROSBAG V2.0' magic)")
    if head != BAG_MAGIC:
        version = head.decode("ascii", "replace").strip()
        raise ReadError(f"unsupported bag version {version!r} (only V2.0 is read)")
    try:
        with Reader(path) as reader:
            bound_chunks(reader, path)
            conns = [
                Conn(
                    c.id,
                    c.topic,
                    normalize_msgtype(c.msgtype),
                    "ros1",
                    "ros1msg",
                    c.msgdef.data,
                    int(c.msgcount),
                )
                for c in reader.connections
            ]
            src = Source(str(path), "ros1bag", conns)
            times = [t.time for idx in reader.indexes.values() for t in idx[:1] + idx[-1:]]
            if times:
                src.start_ns, src.end_ns = min(times), max(times)
            src.metadata = {"version": "2.0", "chunks": len(reader.chunk_infos)}
            if want is not None:
                chosen = [c for c in reader.connections if want(c.topic)]
                payloads: dict[int, list[bytes]] = defaultdict(list)
                logs: dict[int, list[int]] = defaultdict(list)
                if chosen:
                    for conn, stamp, data in reader.messages(connections=chosen):
                        payloads[conn.id].append(data)
                        logs[conn.id].append(stamp)
                src.raw = {
                    c.id: RawMessages.from_payloads(payloads[c.id], logs[c.id]) for c in chosen
                }
                src.read_counts = {c.id: len(payloads[c.id]) for c in chosen}
            if texts:
                src.texts = _texts(reader, texts)
    except ReaderError as err:
        raise ReadError(f"unreadable ROS 1 bag ({first_line(err)})") from err
    except (struct.error, AssertionError) as err:  # rosbags' own checks of the records
        reason = first_line(err) if str(err) else "a record is not as the format says"
        raise ReadError(f"unreadable ROS 1 bag ({reason})") from err
    return src


# -- public API -------------------------------------------------------------------------------
def scan_bag(path: str | os.PathLike[str]) -> RawLog:
    """Topics and counts (from the bag's index) of a ROS 1 bag.

    Raises
    ------
    LogReadError
        Missing, empty, not a v2.0 bag, or an unreadable index.
    """
    return guarded_read(
        path, lambda: assemble(_bag_source(Path(path), None), None, decode_topics=False)
    )


def read_bag(
    path: str | os.PathLike[str],
    topics: Collection[str] | None = None,
    fields: Fields | None = None,
    *,
    texts: Collection[str] = (),
) -> RawLog:
    """Topics, counts and decoded series of a ROS 1 bag (all topics when ``topics`` is None),
    with the first ``std_msgs/String`` of each topic in ``texts`` the bag has
    (``RawLog.texts``).

    Raises
    ------
    LogReadError
        As :func:`scan_bag`; a topic of ``texts`` that is not a String. Requested topics the
        bag does not have are named in a warning.
    """

    def run() -> RawLog:
        src = _bag_source(Path(path), topic_filter(topics), texts)
        check_topics(src, topics)
        return assemble(src, topics, decode_topics=True, fields=fields)

    return guarded_read(path, run)
