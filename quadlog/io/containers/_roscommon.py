"""What the ROS container readers (:mod:`.mcap`, :mod:`.bag`, :mod:`.rosbag2`) share: the
connection and source records, decompression, the memory map, and the assembly of a
:class:`~quadlog.io.raw.RawLog` from the messages a container reader found (decoding on the
fast path of :mod:`quadlog.io.containers._decode`, warnings about undecodable topics and
count mismatches). Every failure becomes one :class:`~quadlog.io.errors.LogReadError`.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import mmap
import os
import sqlite3
import threading
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from quadlog.io.containers._decode import (
    Decoded,
    DecodeError,
    Kind,
    RawMessages,
    StreamDecoder,
    TypeLibrary,
    decode,
    decode_json,
    select_fields,
)
from quadlog.io.errors import LogReadError
from quadlog.io.raw import MAX_EXPANSION_ENV, SUPPORTED_ENCODINGS, RawLog, Series, TopicInfo

#: Per topic, prefixes of the field names to decode (topics not named: every field).
Fields = Mapping[str, Sequence[str]]


MCAP_MAGIC = b"\x89MCAP0\r\n"
BAG_MAGIC = b"#ROSBAG V2.0\n"
SQLITE_MAGIC = b"SQLite format 3\x00"
ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"

#: Message encodings that can be decoded, by MCAP channel ``message_encoding``.

OP_NAMES = {
    0x01: "Header",
    0x02: "Footer",
    0x03: "Schema",
    0x04: "Channel",
    0x05: "Message",
    0x06: "Chunk",
    0x07: "MessageIndex",
    0x08: "ChunkIndex",
    0x09: "Attachment",
    0x0A: "AttachmentIndex",
    0x0B: "Statistics",
    0x0C: "Metadata",
    0x0D: "MetadataIndex",
    0x0E: "SummaryOffset",
    0x0F: "DataEnd",
}


class ReadError(Exception):
    """The input cannot be read; ``str()`` is the plain reason (becomes a LogReadError)."""


class TooLargeError(ReadError):
    """The input would expand beyond the budget (:class:`Budget`): refused whole, never read
    up to that point like a truncated file."""


class BadIndexError(Exception):
    """A message index does not match its chunk (the chunk is walked instead)."""


# -- what a container holds -------------------------------------------------------------------
@dataclasses.dataclass
class Conn:
    """One connection (MCAP channel, bag connection, rosbag2 topic of one storage)."""

    id: int
    topic: str
    msgtype: str  # normalised pkg/msg/Type
    encoding: str  # message encoding: cdr | ros1 | json | anything else (unsupported)
    schema_encoding: str  # ros2msg | ros1msg | ros2idl | jsonschema | "" (none)
    schema: str  # the definition text ("" when the file has none)
    count: int | None  # the file's own statistic for this connection, None if none

    @property
    def supported(self) -> bool:
        return self.encoding in SUPPORTED_ENCODINGS


@dataclasses.dataclass
class Source:
    """What a container reader found: connections, messages read, metadata, warnings."""

    path: str
    format: str
    conns: list[Conn]
    raw: dict[int, RawMessages] = dataclasses.field(default_factory=dict)
    read_counts: dict[int, int] = dataclasses.field(default_factory=dict)
    metadata: dict[str, Any] = dataclasses.field(default_factory=dict)
    warnings: list[str] = dataclasses.field(default_factory=list)
    start_ns: int | None = None
    end_ns: int | None = None
    zstd_payloads: set[int] = dataclasses.field(default_factory=set)  # conn ids
    counts_checked: bool = True  # False: counts came from the stream, nothing to compare
    decoded: dict[int, tuple[Decoded, NDArray[np.int64]]] = dataclasses.field(
        default_factory=dict
    )  # conn ids decoded while reading (StreamDecoder), with their log times
    metadata_records: dict[str, dict[str, str]] = dataclasses.field(default_factory=dict)
    attachments: dict[str, bytes] = dataclasses.field(default_factory=dict)  # CRC checked
    texts: dict[str, str] = dataclasses.field(default_factory=dict)  # std_msgs/String by topic


Want = Callable[[str], bool]
Streamer = Callable[[Conn, int], "StreamDecoder | None"]

#: Typestores built from the files' definitions, shared by every read of the process.
TYPES = TypeLibrary()


def first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


@functools.cache
def _zstd() -> Callable[[bytes | memoryview], bytes]:
    try:
        from compression import zstd  # Python >= 3.14
    except ImportError:
        from backports import zstd
    fn: Callable[[bytes | memoryview], bytes] = zstd.decompress
    return fn


def zstd_decompress(data: bytes | memoryview) -> bytes:
    """Decompress zstd frames (content size in the header or not)."""
    return _zstd()(data)


def zstd_bounded(data: bytes | memoryview, limit: int, what: str) -> bytes:
    """zstd frames decompressed, one after another, to at most ``limit`` bytes: a stream that
    holds more is refused (:class:`TooLargeError`) having produced ``limit + 1`` bytes."""
    try:
        from compression import zstd  # Python >= 3.14
    except ImportError:
        from backports import zstd
    parts: list[bytes] = []
    left, rest = limit + 1, bytes(data)
    while rest and left > 0:
        dec = zstd.ZstdDecompressor()
        try:
            parts.append(dec.decompress(rest, max_length=left))
            left -= len(parts[-1])
            while not dec.eof and left > 0 and not dec.needs_input:
                parts.append(dec.decompress(b"", max_length=left))
                left -= len(parts[-1])
        except zstd.ZstdError as err:
            raise ReadError(f"{what} cannot be zstd-decompressed ({first_line(err)})") from err
        if left <= 0:
            break
        if not dec.eof:
            raise ReadError(f"{what} is not a complete zstd stream (the file is damaged)")
        rest = dec.unused_data
    out = b"".join(parts)
    if len(out) > limit:
        raise TooLargeError(
            f"{what} expands beyond {limit} bytes ({len(data)} stored; limit "
            f"{max_expansion():g}x, {MAX_EXPANSION_ENV} or --max-expansion)"
        )
    return out


def expansion_limit(stored: int) -> int:
    """The most ``stored`` compressed bytes may expand to (:class:`Budget`'s rule for one)."""
    return int(max(max_expansion() * stored, CHUNK_FLOOR))


#: The largest chunk read (uncompressed bytes): a stated size beyond it is refused before
#: anything is allocated. MCAP writers cut chunks of 1-64 MiB.
MAX_CHUNK = 1 << 30
# the most one compressed byte can expand to: zstd (an RLE block: 4 bytes for 128 KiB) and
# LZ4 (about 255)
_RATIO = {"": 1, "zstd": 1 << 15, "lz4": 256}

DEFAULT_MAX_EXPANSION = 64.0
#: Any chunk may expand to this many bytes, whatever its ratio (a writer's chunk of zeros or
#: of a repeated message compresses far beyond 64x: rosbag cuts 768 KiB, MCAP 1-64 MiB).
CHUNK_FLOOR = 64 << 20


def max_expansion() -> float:
    """The expansion limit: ``$QUADLOG_MAX_EXPANSION`` (a number >= 1), else the default."""
    text = os.environ.get(MAX_EXPANSION_ENV, "").strip()
    if not text:
        return DEFAULT_MAX_EXPANSION
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value >= 1.0 or value == float("inf"):
        raise ReadError(f"{MAX_EXPANSION_ENV}={text!r} is not a number of times (>= 1)")
    return value


class Budget:
    """How much a container's compressed chunks may expand to: each chunk at most
    ``max_expansion()`` times its stored size (or :data:`CHUNK_FLOOR`), all of them together at
    most that many times the file's size (or four floors). A chunk beyond either is refused
    before it is decompressed, in one line naming it."""

    def __init__(self, file_size: int) -> None:
        self.ratio = max_expansion()
        self.total = max(self.ratio * file_size, 4 * CHUNK_FLOOR)
        self.used = 0
        self._seen: set[int] = set()
        self._lock = threading.Lock()

    def limit(self) -> str:
        return f"limit {self.ratio:g}x, {MAX_EXPANSION_ENV} or --max-expansion"

    def take(self, key: int, what: str, stored: int, declared: int) -> None:
        """Account for the chunk at ``key`` (its offset; counted once however often it is
        read), ``what`` (``chunk 3``): ``stored`` bytes said to expand to ``declared``."""
        if declared > max(self.ratio * stored, CHUNK_FLOOR):
            raise TooLargeError(
                f"{what} expands beyond {self.ratio:g}x its size ({declared} bytes stated "
                f"for {stored}; {self.limit()})"
            )
        with self._lock:
            if key not in self._seen:
                self._seen.add(key)
                self.used += declared
            used = self.used
        if used > self.total:
            raise TooLargeError(
                f"{what} takes the decompressed chunks beyond {self.ratio:g}x the file's size "
                f"({used} bytes; {self.limit()})"
            )


def max_uncompressed(compression: str, n: int) -> int:
    """The largest uncompressed size ``n`` stored bytes of ``compression`` can give."""
    return min(MAX_CHUNK, _RATIO.get(compression, 1 << 15) * n + 1024)


def bounded_decompress(compression: str, data: bytes, size: int, what: str) -> bytes:
    """``data`` decompressed (``bz2``, ``lz4``, ``none``/empty), never to more than ``size``
    bytes (the size the record states): a stream that holds more is refused, not expanded."""
    if compression in ("", "none"):
        out = data
    elif compression == "bz2":
        import bz2

        parts: list[bytes] = []
        left, rest = size + 1, data
        while rest and left > 0:  # one stream after another, as bz2.decompress reads them
            dec = bz2.BZ2Decompressor()
            parts.append(dec.decompress(rest, max_length=left))
            left -= len(parts[-1])
            if not dec.eof:
                break
            rest = dec.unused_data
        out = b"".join(parts)
    elif compression == "lz4":
        import lz4.frame

        out = lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=size + 1)
    else:
        raise ReadError(f"{what}: unsupported compression {compression!r}")
    if len(out) > size:
        raise TooLargeError(
            f"{what} expands beyond the {size} bytes it states (a damaged or hostile chunk)"
        )
    return out


def decompress_chunk(compression: str, data: bytes, size: int) -> bytes:
    """A chunk's records; zstd through ``zstandard`` (mcap's own dependency) when present.

    Never produces more than ``size`` bytes (the caller has checked ``size`` against the
    compressed length and the chunk limit): a frame that claims more is an error.
    """
    if compression == "":
        out = data
    elif compression == "zstd":
        try:
            import zstandard

            out = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        except ImportError:
            out = zstd_decompress(data)
    elif compression == "lz4":
        import lz4.frame

        dec = lz4.frame.LZ4FrameDecompressor()
        out = dec.decompress(data, max_length=size)
        if not dec.eof or dec.unused_data:
            raise ReadError(f"chunk does not decompress to the {size} bytes its header says")
    else:
        raise ReadError(f"unsupported chunk compression {compression!r}")
    if len(out) != size:
        raise ReadError(f"chunk decompresses to {len(out)} bytes, its header says {size}")
    return out


def check_file(path: Path) -> int:
    """The size of an existing regular file; refuses missing, directories and empty files."""
    if not path.exists():
        raise ReadError("file does not exist")
    if path.is_dir():
        raise ReadError("is a directory, not a file")
    size = path.stat().st_size
    if size == 0:
        raise ReadError("file is empty")
    return size


@contextmanager
def mapped(path: Path) -> Iterator[mmap.mmap]:
    with path.open("rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        yield mm


# -- assembling the RawLog --------------------------------------------------------------------
def topic_filter(topics: Collection[str] | None) -> Want:
    if topics is None:
        return lambda _t: True
    chosen = frozenset(topics)
    return lambda t: t in chosen


def _topic_infos(conns: list[Conn]) -> list[TopicInfo]:
    groups: dict[str, list[Conn]] = {}
    for c in conns:
        groups.setdefault(c.topic, []).append(c)
    return [
        TopicInfo(
            topic=topic,
            msgtype=cs[0].msgtype,
            count=sum(c.count or 0 for c in cs),
            encoding=cs[0].encoding,
            connections=len(cs),
        )
        for topic, cs in groups.items()
    ]


def check_encodings(src: Source, topics: Collection[str] | None) -> None:
    """Refuse when nothing could be decoded because of the encoding; else leave it to warnings."""
    conns = src.conns if topics is None else [c for c in src.conns if c.topic in topics]
    bad = [c for c in conns if not c.supported]
    if bad and len(bad) == len(conns):
        encodings = ", ".join(sorted({repr(c.encoding) for c in bad}))
        what = "serialization format" if src.format == "rosbag2" else "message encoding"
        names = ", ".join(sorted({c.topic for c in bad})[:5])
        supported = "cdr" if src.format == "rosbag2" else ", ".join(SUPPORTED_ENCODINGS)
        raise ReadError(f"unsupported {what} {encodings} (topics {names}); supported: {supported}")


def _decode_group(
    lib: TypeLibrary,
    conns: list[Conn],
    raw: RawMessages,
    zstd_payloads: bool,
    notes: list[str],
    fields: Sequence[str] | None = None,
) -> Decoded:
    """Decode the messages of connections that share type, encoding and definition.

    When the file's own definition does not fit its messages but the type is a standard one,
    rosbags' bundled definition is tried instead (and ``notes`` says so).
    """
    c = conns[0]
    if len(raw) and not zstd_payloads and c.encoding == "cdr":
        heads = {bytes(p[:4]) for p in raw.pick(range(min(len(raw), 8)))}
        zstd_payloads = heads == {ZSTD_MAGIC}
    if zstd_payloads:
        budget = Budget(sum(len(p) for p in raw.payloads()))
        keys = itertools.count()

        def one(payload: bytes | memoryview) -> bytes:
            n = len(payload)
            out = zstd_bounded(payload, expansion_limit(n), f"a message of {c.topic}")
            budget.take(next(keys), f"a message of {c.topic}", n, len(out))
            return out

        try:
            raw = raw.map_payloads(one)
        except TooLargeError:
            raise
        except Exception as err:
            raise DecodeError(f"payloads cannot be zstd-decompressed ({first_line(err)})") from err
    if c.encoding == "json":
        return select_fields(decode_json(raw), fields)
    if not c.msgtype:
        raise DecodeError("the channel has no schema")
    ros1 = c.encoding == "ros1"
    kind: Kind = "ros1" if ros1 else "cdr"
    try:
        resolved = lib.resolve(c.msgtype, c.schema_encoding, c.schema, ros1)
        return decode(resolved, kind, raw, fields=fields)
    except DecodeError as err:
        if not c.schema_encoding:
            raise
        try:
            decoded = decode(lib.resolve(c.msgtype, "", "", ros1), kind, raw, fields=fields)
        except DecodeError:
            raise err from None
        notes.append(
            f"{c.topic}: the file's definition of {c.msgtype} does not fit its messages; "
            "decoded with the standard definition"
        )
        return decoded


def _combine(parts: list[Decoded]) -> Decoded:
    if len(parts) == 1:
        return parts[0]
    first = parts[0]
    for p in parts[1:]:
        same_fields = [(k, v.dtype) for k, v in p.fields.items()] == [
            (k, v.dtype) for k, v in first.fields.items()
        ]
        if not same_fields or (p.stamp_ns is None) != (first.stamp_ns is None):
            raise DecodeError("its connections have different message definitions")
    fields = {k: np.concatenate([p.fields[k] for p in parts]) for k in first.fields}
    stamp = None
    if first.stamp_ns is not None:
        stamp = np.concatenate([p.stamp_ns for p in parts if p.stamp_ns is not None])
    varies = any(p.frame_id_varies or p.frame_id != first.frame_id for p in parts)
    skipped = sorted({s for p in parts for s in p.skipped})
    return Decoded(fields, stamp, first.frame_id, varies, skipped)


def assemble(
    src: Source,
    topics: Collection[str] | None,
    decode_topics: bool,
    fields: Fields | None = None,
) -> RawLog:
    log = RawLog(
        path=src.path,
        format=src.format,
        topics=_topic_infos(src.conns),
        metadata=dict(src.metadata),
        warnings=list(src.warnings),
        start_ns=src.start_ns,
        end_ns=src.end_ns,
        metadata_records=dict(src.metadata_records),
        attachments=dict(src.attachments),
        texts=dict(src.texts),
    )
    if log.start_ns is not None and log.end_ns is not None and log.end_ns < log.start_ns:
        log.start_ns = log.end_ns = None
    if not decode_topics:
        return log
    by_topic: dict[str, list[Conn]] = {}
    for c in src.conns:
        if topics is None or c.topic in topics:
            by_topic.setdefault(c.topic, []).append(c)
    lib = TYPES
    failed: list[str] = []
    varying: list[str] = []
    skipped: dict[str, list[str]] = {}
    mismatched: list[str] = []
    for topic, conns in by_topic.items():
        if src.counts_checked:
            for c in conns:
                got = src.read_counts.get(c.id)
                if got is not None and c.count is not None and got != c.count:
                    mismatched.append(f"{topic} ({got} read, {c.count} stated)")
        bad = sorted({c.encoding for c in conns if not c.supported})
        if bad:
            failed.append(f"{topic} (unsupported encoding {', '.join(map(repr, bad))})")
            continue
        groups: dict[tuple[str, str, str, str], list[Conn]] = {}
        for c in conns:
            groups.setdefault((c.msgtype, c.encoding, c.schema_encoding, c.schema), []).append(c)
        parts: list[Decoded] = []
        logs: list[NDArray[np.int64]] = []
        try:
            for group in groups.values():
                if len(group) == 1 and group[0].id in src.decoded:
                    done, done_logs = src.decoded[group[0].id]
                    parts.append(done)
                    logs.append(done_logs)
                    continue
                raw = RawMessages()
                for c in group:
                    raw.extend(src.raw.get(c.id, RawMessages()))
                zstd = group[0].id in src.zstd_payloads
                wanted = None if fields is None else fields.get(topic)
                parts.append(_decode_group(lib, group, raw, zstd, log.warnings, wanted))
                logs.append(raw.log_time_ns())
            decoded = _combine(parts)
        except DecodeError as err:
            failed.append(f"{topic} ({conns[0].msgtype or 'no type'}: {err})")
            continue
        except TooLargeError:
            raise  # the file is refused whole, not one topic of it
        except Exception as err:  # a decoder bug must not cost the other topics
            reason = f"decoder error {type(err).__name__}: {first_line(err)}"
            failed.append(f"{topic} ({conns[0].msgtype or 'no type'}: {reason})")
            continue
        log_time = np.concatenate(logs) if logs else np.zeros(0, dtype=np.int64)
        header = decoded.stamp_ns is not None
        stamp = decoded.stamp_ns if decoded.stamp_ns is not None else log_time.copy()
        log.series[topic] = Series(
            topic=topic,
            msgtype=conns[0].msgtype,
            stamp_ns=stamp.astype(np.int64, copy=False),
            log_time_ns=log_time,
            fields=decoded.fields,
            frame_id=decoded.frame_id,
            stamp_source="header" if header else "log_time",
        )
        if decoded.frame_id_varies:
            varying.append(topic)
        if decoded.skipped:
            skipped[topic] = decoded.skipped
    if failed:
        n = len(failed)
        log.warnings.append(
            f"{n} topic{'s' if n > 1 else ''} could not be decoded and "
            f"{'have' if n > 1 else 'has'} no series: " + "; ".join(failed)
        )
    if mismatched:
        log.warnings.append(
            "message counts differ from the file's own statistics: " + "; ".join(mismatched)
        )
    if varying:
        log.warnings.append(
            "header.frame_id differs between messages on "
            + ", ".join(varying)
            + "; Series.frame_id is the first message's"
        )
    if skipped:
        log.metadata["skipped_fields"] = skipped
    read: dict[str, int] = {}
    for c in src.conns:
        if c.id in src.read_counts:
            read[c.topic] = read.get(c.topic, 0) + src.read_counts[c.id]
    log.metadata["messages_read"] = read
    return log


def guarded_read(path: str | os.PathLike[str], read: Callable[[], RawLog]) -> RawLog:
    try:
        return read()
    except LogReadError:
        raise
    except ReadError as err:
        raise LogReadError(str(path), str(err)) from err
    except OSError as err:
        raise LogReadError(str(path), f"cannot read ({err.strerror or first_line(err)})") from err
    except sqlite3.Error as err:
        raise LogReadError(str(path), f"unreadable sqlite3 storage ({first_line(err)})") from err
    except Exception as err:  # a reader must not leak anything but LogReadError
        reason = f"corrupt or unreadable file ({type(err).__name__}: {first_line(err)})"
        raise LogReadError(str(path), reason) from err


def check_topics(src: Source, topics: Collection[str] | None) -> None:
    """Requested topics the file does not have are named in a warning (as the ULog reader)."""
    if topics is None:
        return
    if isinstance(topics, str):
        raise ReadError("topics must be a collection of topic names, not one string")
    have = {c.topic for c in src.conns}
    if missing := sorted(set(topics) - have):
        src.warnings.append(f"requested topics not in the log: {', '.join(missing)}")
