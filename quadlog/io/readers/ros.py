"""Readers of ROS logs into :class:`~quadlog.io.raw.RawLog`: MCAP, ROS 1 bags, rosbag2.

- :func:`scan_mcap` / :func:`read_mcap`: any MCAP file. Profiles ``ros2`` (CDR messages,
  ``ros2msg``/``ros2idl`` schemas), ``ros1`` (``ros1msg`` schemas) and self-describing JSON
  (``json`` messages, decoded with :mod:`json`); chunks compressed with zstd, lz4 or not at
  all, or no chunks; with a summary (schemas, channels, statistics, chunk and message indexes)
  or without one, in which case the file is read as a stream and the counts are those of the
  stream. A truncated file is read up to its last complete record, with a warning saying how
  many bytes were lost. Indexed chunks are decompressed on a few threads.
- :func:`scan_bag` / :func:`read_bag`: ROS 1 bags v2.0 (rosbags' reader: uncompressed, bz2
  and lz4 chunks, unsorted chunks, gaps before the index).
- :func:`scan_rosbag2` / :func:`read_rosbag2`: rosbag2 directories (``metadata.yaml`` with
  sqlite3 or mcap storage, split files, per-message or per-file zstd compression), or a
  single ``.db3``/``.mcap`` storage file on its own. Every storage file is opened directly and
  its connections are matched to the metadata's topics by topic name and type, never by QoS
  string (rosbags' high-level reader compares the QoS too and yields no messages at all for
  bags whose metadata and storage write it differently).

``scan_*`` lists the topics with the counts the file itself states (MCAP statistics, bag
index, ``metadata.yaml``) without decoding anything; ``read_*`` also decodes the topics asked
for (all by default) into :class:`~quadlog.io.raw.Series` (see
:mod:`quadlog.io.readers._rosdecode` for the flattening rules and the vectorised fast path).
A topic that cannot be decoded (unknown type, unparsable definition, unsupported encoding) is
listed in ``topics`` but has no series, and one warning names all such topics. Where the
file's own definition of a standard type does not fit its messages, the standard definition
is used, with a warning. ``RawLog.metadata`` of a read holds ``messages_read`` (per topic, the
messages actually found; a warning says when they differ from the stated counts) and
``skipped_fields`` (variable-length fields that could not be flattened, per topic).

Every function raises :class:`~quadlog.io.errors.LogReadError` (and nothing else) for input
it cannot read: a missing or empty file, content of another format, a corrupt index, an
encoding or serialization format none of the topics can be decoded in. A file without
messages is not an error: its topics have zero counts and ``start_ns``/``end_ns`` are None.
Requested topics the file does not have are named in a warning. Inputs are only ever opened
for reading (files ``rb`` and memory-mapped read-only; sqlite databases ``immutable``, or,
when a non-empty write-ahead log must be replayed, a temporary copy).
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import mmap
import os
import shutil
import sqlite3
import struct
import tempfile
import zlib
from collections import Counter, defaultdict, deque
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from contextlib import ExitStack, contextmanager
from pathlib import Path, PurePath
from typing import Any

import numpy as np
from numpy.typing import NDArray

from quadlog.io.errors import LogReadError
from quadlog.io.raw import RawLog, Series, TopicInfo
from quadlog.io.readers._rosdecode import (
    Decoded,
    DecodeError,
    Kind,
    RawMessages,
    StreamDecoder,
    TypeLibrary,
    copy_rows,
    decode,
    decode_json,
    gather,
    normalize_msgtype,
    select_fields,
)

#: Per topic, prefixes of the field names to decode (topics not named: every field).
Fields = Mapping[str, Sequence[str]]

__all__ = ["read_bag", "read_mcap", "read_rosbag2", "scan_bag", "scan_mcap", "scan_rosbag2"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
BAG_MAGIC = b"#ROSBAG V2.0\n"
SQLITE_MAGIC = b"SQLite format 3\x00"
ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"

#: Message encodings that can be decoded, by MCAP channel ``message_encoding``.
SUPPORTED_ENCODINGS = ("cdr", "ros1", "json")

_OP_NAMES = {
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


class _ReadError(Exception):
    """The input cannot be read; ``str()`` is the plain reason (becomes a LogReadError)."""


class _BadIndexError(Exception):
    """A message index does not match its chunk (the chunk is walked instead)."""


# -- what a container holds -------------------------------------------------------------------
@dataclasses.dataclass
class _Conn:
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
class _Source:
    """What a container reader found: connections, messages read, metadata, warnings."""

    path: str
    format: str
    conns: list[_Conn]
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


Want = Callable[[str], bool]
Streamer = Callable[[_Conn, int], "StreamDecoder | None"]

#: Typestores built from the files' definitions, shared by every read of the process.
_TYPES = TypeLibrary()


def _first_line(err: BaseException) -> str:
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


def _zstd_decompress(data: bytes | memoryview) -> bytes:
    """Decompress zstd frames (content size in the header or not)."""
    return _zstd()(data)


#: The largest chunk read (uncompressed bytes): a stated size beyond it is refused before
#: anything is allocated. MCAP writers cut chunks of 1-64 MiB.
_MAX_CHUNK = 1 << 30
# the most one compressed byte can expand to: zstd (an RLE block: 4 bytes for 128 KiB) and
# LZ4 (about 255)
_RATIO = {"": 1, "zstd": 1 << 15, "lz4": 256}


def _max_uncompressed(compression: str, n: int) -> int:
    """The largest uncompressed size ``n`` stored bytes of ``compression`` can give."""
    return min(_MAX_CHUNK, _RATIO.get(compression, 1 << 15) * n + 1024)


def _decompress(compression: str, data: bytes, size: int) -> bytes:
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
            out = _zstd_decompress(data)
    elif compression == "lz4":
        import lz4.frame

        dec = lz4.frame.LZ4FrameDecompressor()
        out = dec.decompress(data, max_length=size)
        if not dec.eof or dec.unused_data:
            raise _ReadError(f"chunk does not decompress to the {size} bytes its header says")
    else:
        raise _ReadError(f"unsupported chunk compression {compression!r}")
    if len(out) != size:
        raise _ReadError(f"chunk decompresses to {len(out)} bytes, its header says {size}")
    return out


def _check_file(path: Path) -> int:
    """The size of an existing regular file; refuses missing, directories and empty files."""
    if not path.exists():
        raise _ReadError("file does not exist")
    if path.is_dir():
        raise _ReadError("is a directory, not a file")
    size = path.stat().st_size
    if size == 0:
        raise _ReadError("file is empty")
    return size


@contextmanager
def _mapped(path: Path) -> Iterator[mmap.mmap]:
    with path.open("rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        yield mm


# -- MCAP -------------------------------------------------------------------------------------
class _Buf:
    """Little-endian field access on bytes / mmap.

    Every length a record states is checked against the bytes of that record (``end``, the
    whole buffer when not given) before anything is sliced or allocated.
    """

    def __init__(self, data: bytes | mmap.mmap) -> None:
        self.data = data
        self.size = len(data)

    def u16(self, pos: int) -> int:
        return int(struct.unpack_from("<H", self.data, pos)[0])

    def u32(self, pos: int) -> int:
        return int(struct.unpack_from("<I", self.data, pos)[0])

    def u64(self, pos: int) -> int:
        return int(struct.unpack_from("<Q", self.data, pos)[0])

    def _length(self, pos: int, limit: int | None, what: str) -> tuple[int, int]:
        """(start, end) of the ``what`` whose u32 length is at ``pos``, inside ``limit``."""
        limit = self.size if limit is None else min(limit, self.size)
        if pos + 4 > limit:
            raise _ReadError(f"the length of a {what} runs past its record")
        end = pos + 4 + self.u32(pos)
        if end > limit:
            raise _ReadError(f"a {what} of {end - pos - 4} bytes runs past its record")
        return pos + 4, end

    def string(self, pos: int, limit: int | None = None) -> tuple[str, int]:
        start, end = self._length(pos, limit, "string")
        return bytes(self.data[start:end]).decode("utf-8", "replace"), end

    def blob(self, pos: int, limit: int | None = None) -> tuple[bytes, int]:
        start, end = self._length(pos, limit, "byte array")
        return bytes(self.data[start:end]), end

    def str_map(self, pos: int, limit: int | None = None) -> tuple[dict[str, str], int]:
        p, end = self._length(pos, limit, "map")
        out: dict[str, str] = {}
        while p < end:
            key, p = self.string(p, end)
            val, p = self.string(p, end)
            out[key] = val
        return out, end

    def id_map(self, pos: int, limit: int | None = None) -> tuple[dict[int, int], int]:
        _, end = self._length(pos, limit, "map")
        n = end - pos - 4
        if n % 10:
            raise _ReadError("malformed map in a summary record")
        out = {}
        for p in range(pos + 4, end, 10):
            out[self.u16(p)] = self.u64(p + 2)
        return out, end


@dataclasses.dataclass
class _ChunkIndex:
    start_ns: int
    end_ns: int
    offset: int
    index_offsets: dict[int, int]


_Part = tuple[NDArray[np.uint8], NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]


def _cut(chunk: NDArray[np.uint8], pos: NDArray[np.int64], cid: int, check: bool) -> _Part:
    """(buffer, payload starts, lengths, log times) of the Message records at ``pos``."""
    n = len(chunk)
    if not len(pos):
        return chunk, pos, pos, pos
    if int(pos[0]) < 0 or int(pos[-1]) + 31 > n:
        raise _BadIndexError
    lens = gather(chunk, pos + 1, 8).view("<u8")[:, 0].astype(np.int64)
    if check:
        channel = gather(chunk, pos + 9, 2).view("<u2")[:, 0]
        if (
            np.any(chunk[pos] != 0x05)
            or np.any(channel != cid)
            or np.any(lens < 22)
            or np.any(pos + 9 + lens > n)
        ):
            raise _BadIndexError
    log = gather(chunk, pos + 15, 8).view("<u8")[:, 0].astype(np.int64)
    return chunk, pos + 31, lens - 22, log


def _compact(chunk: NDArray[np.uint8], parts: dict[int, _Part]) -> dict[int, _Part]:
    """Copy the wanted payloads out of a chunk they fill less than half of.

    Keeps memory in proportion to what was asked for (a chunk of camera images must not stay
    alive for one pose topic); chunks that are mostly wanted are kept as they are.
    """
    wanted = sum(int(p[2].sum()) for p in parts.values())
    if 2 * wanted >= len(chunk):
        return parts
    out: dict[int, _Part] = {}
    for cid, (_, starts, lengths, logs) in parts.items():
        k = len(starts)
        if k and np.all(lengths == lengths[0]):
            size = int(lengths[0])
            rows = np.empty((k, size), dtype=np.uint8)
            if size:
                copy_rows(rows, chunk, starts, size)
            out[cid] = (rows.reshape(-1), np.arange(k, dtype=np.int64) * size, lengths, logs)
        else:
            mv = chunk.data
            pairs = zip(starts.tolist(), lengths.tolist(), strict=True)
            joined = b"".join(mv[s : s + m] for s, m in pairs)
            new = np.zeros(k, dtype=np.int64)
            np.cumsum(lengths[:-1], out=new[1:])
            out[cid] = (np.frombuffer(joined, dtype=np.uint8), new, lengths, logs)
    return out


def _ordered_map(
    fn: Callable[[Any], dict[int, _Part]], jobs: list[Any]
) -> Iterator[dict[int, _Part]]:
    """``map(fn, jobs)`` in order, on a few threads with a bounded look-ahead."""
    workers = min(4, os.cpu_count() or 1, len(jobs))
    if workers <= 1:
        yield from map(fn, jobs)
        return
    from concurrent.futures import Future, ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=workers) as pool:
        pending: deque[Future[dict[int, _Part]]] = deque()
        todo = iter(jobs)
        for job in itertools.islice(todo, 2 * workers):
            pending.append(pool.submit(fn, job))
        while pending:
            result = pending.popleft().result()
            for job in itertools.islice(todo, 1):
                pending.append(pool.submit(fn, job))
            yield result


class _Mcap:
    """One MCAP file (or in-memory image): summary if it has one, else a streaming walk."""

    def __init__(
        self, data: bytes | mmap.mmap, want: Want | None, stream: Streamer | None = None
    ) -> None:
        self.buf = _Buf(data)
        self.want = want  # None: scan only
        self.stream = stream
        self.sinks: dict[int, StreamDecoder] = {}
        self.decoded: dict[int, tuple[Decoded, NDArray[np.int64]]] = {}
        self.schemas: dict[int, tuple[str, str, bytes]] = {}
        self.conns: dict[int, _Conn] = {}
        self.want_ids: set[int] = set()
        self.stats: dict[int, int] | None = None
        self.stat_times: tuple[int, int] | None = None
        self.chunk_indexes: list[_ChunkIndex] = []
        self.metadata_offsets: list[int] = []
        self.records: dict[str, dict[str, str]] = {}
        self.compressions: set[str] = set()
        self.raw: dict[int, RawMessages] = defaultdict(RawMessages)
        self.counts: Counter[int] = Counter()
        self.times: list[int] = []  # min/max candidates of message log times
        self.warnings: list[str] = []
        self.profile = ""
        self.library = ""
        self.has_summary = False
        self.truncated = False

    # records
    def _schema(self, p: int, end: int, buf: _Buf | None = None) -> None:
        buf = buf or self.buf
        if p + 2 > end:
            raise _ReadError("record too short for its fields")
        sid = buf.u16(p)
        name, p = buf.string(p + 2, end)
        enc, p = buf.string(p, end)
        data, _ = buf.blob(p, end)
        self.schemas.setdefault(sid, (name, enc, data))

    def _channel(self, p: int, end: int, buf: _Buf | None = None) -> None:
        buf = buf or self.buf
        if p + 4 > end:
            raise _ReadError("record too short for its fields")
        cid = buf.u16(p)
        if cid in self.conns:
            return
        sid = buf.u16(p + 2)
        topic, p = buf.string(p + 4, end)
        enc, p = buf.string(p, end)
        name, senc, data = self.schemas.get(sid, ("", "", b""))
        msgtype = normalize_msgtype(name) if name else ""
        text = data.decode("utf-8", "replace")
        self.conns[cid] = _Conn(cid, topic, msgtype, enc, senc, text, None)
        if self.want is not None and self.want(topic):
            self.want_ids.add(cid)

    def _metadata(self, p: int, end: int) -> None:
        name, p = self.buf.string(p, end)
        values, _ = self.buf.str_map(p, end)
        self.records[name] = values

    @staticmethod
    def _parse(op: int, pos: int, body: int, nxt: int, parse: Callable[[int, int], None]) -> None:
        """``parse(body, nxt)`` of the record at ``pos``; a bad length in it names the record."""
        try:
            parse(body, nxt)
        except (_ReadError, struct.error) as err:
            what = _OP_NAMES.get(op, f"opcode 0x{op:02x}")
            raise _ReadError(f"{what} record at offset {pos}: {_first_line(err)}") from None

    def _record_at(self, pos: int, end: int) -> tuple[int, int, int]:
        """(opcode, body start, next record) of the record at ``pos``; _ReadError if cut."""
        if pos + 9 > end:
            raise _ReadError(f"{self._name(pos)} record at offset {pos} runs past its section")
        op = self.buf.data[pos]
        nxt = pos + 9 + self.buf.u64(pos + 1)
        if nxt > end:
            raise _ReadError(
                f"{self._name(pos)} record at offset {pos} states a length of "
                f"{nxt - pos - 9} bytes, past the end of its section"
            )
        return op, pos + 9, nxt

    def _name(self, pos: int) -> str:
        """The record type at ``pos`` (as the specification names it)."""
        op = self.buf.data[pos] if 0 <= pos < self.buf.size else -1
        return _OP_NAMES.get(op, "unknown")

    # opening
    def open(self) -> None:
        size = self.buf.size
        if bytes(self.buf.data[:8]) != MCAP_MAGIC:
            raise _ReadError("not an MCAP file (no MCAP magic bytes)")
        try:
            op, body, self.data_start = self._record_at(8, size)
        except _ReadError:
            raise _ReadError("truncated MCAP file: no complete header record") from None
        if op != 0x01:
            raise _ReadError("not a valid MCAP file: the first record is not a header")
        try:
            self.profile, p = self.buf.string(body, self.data_start)
            self.library, _ = self.buf.string(p, self.data_start)
        except _ReadError as err:
            raise _ReadError(f"Header record at offset 8: {err}") from None
        self.data_end = size
        if size >= 8 + 9 + 20 + 8 and bytes(self.buf.data[size - 8 :]) == MCAP_MAGIC:
            footer = size - 8 - 29
            if self.buf.data[footer] == 0x02 and self.buf.u64(footer + 1) == 20:
                summary = self.buf.u64(footer + 9)
                if summary:
                    try:
                        self._read_summary(summary, footer)
                        self.has_summary = True
                        self.data_end = summary
                    except (_ReadError, struct.error, IndexError) as err:
                        self.warnings.append(
                            f"the MCAP summary is unreadable ({_first_line(err)}); "
                            "the file was read as a stream"
                        )
                        self.schemas.clear()
                        self.conns.clear()
                        self.want_ids.clear()
                        self.stats = None
                        self.chunk_indexes.clear()

    def _read_summary(self, start: int, end: int) -> None:
        pos = start
        if not 0 < start <= end:
            raise _ReadError("summary offset outside the file")
        while pos < end:
            op, body, nxt = self._record_at(pos, end)
            if op == 0x03:
                self._parse(op, pos, body, nxt, self._schema)
            elif op == 0x04:
                self._parse(op, pos, body, nxt, self._channel)
            elif op == 0x0B:
                self._parse(op, pos, body, nxt, self._statistics)
            elif op == 0x08:
                self._parse(op, pos, body, nxt, self._chunk_index)
            elif op == 0x0D:
                if body + 8 > nxt:
                    raise _ReadError(f"MetadataIndex record at offset {pos} is too short")
                self.metadata_offsets.append(self.buf.u64(body))
            pos = nxt
        for off in self.metadata_offsets:
            op, body, nxt = self._record_at(off, self.buf.size)
            if op == 0x0C:
                self._parse(op, off, body, nxt, self._metadata)

    def _statistics(self, p: int, end: int) -> None:
        if p + 42 > end:
            raise _ReadError("record too short for its fields")
        count, _, _, _, _, _, t0, t1 = struct.unpack_from("<QHIIIIQQ", self.buf.data, p)
        self.stats, _ = self.buf.id_map(p + 42, end)
        self.stat_times = (t0, t1) if count else None

    def _chunk_index(self, p: int, end: int) -> None:
        if p + 32 > end:
            raise _ReadError("record too short for its fields")
        t0, t1, offset, length = struct.unpack_from("<QQQQ", self.buf.data, p)
        if offset + length > self.buf.size:
            raise _ReadError(f"it points at a chunk of {length} bytes at {offset}, past the file")
        offsets, p = self.buf.id_map(p + 32, end)
        comp, _ = self.buf.string(p + 8, end)
        self.compressions.add(comp or "none")
        self.chunk_indexes.append(_ChunkIndex(t0, t1, offset, offsets))

    # reading
    def scan(self) -> None:
        """Counts without decoding: statistics, else message indexes, else a stream walk."""
        if self.stats is not None:
            return
        if self.chunk_indexes and all(ci.index_offsets for ci in self.chunk_indexes):
            try:
                for ci in self.chunk_indexes:
                    before = self.counts.total()
                    for cid, off in ci.index_offsets.items():
                        op, body, _ = self._record_at(off, self.buf.size)
                        if op != 0x07 or self.buf.u16(body) != cid:
                            raise _BadIndexError
                        self.counts[cid] += self.buf.u32(body + 2) // 16
                    if self.counts.total() > before:
                        self.times += [ci.start_ns, ci.end_ns]
                return
            except (_BadIndexError, _ReadError, struct.error):
                self.counts.clear()
                self.times.clear()
        self._walk(self.data_start, self.data_end)

    def read(self) -> None:
        if self.has_summary and self.chunk_indexes and self._read_indexed():
            return
        self.raw.clear()
        self.sinks.clear()
        self.decoded.clear()
        self.counts.clear()
        self.times.clear()
        self._walk(self.data_start, self.data_end)

    def _read_indexed(self) -> bool:
        """Chunks via their message indexes; False when the result disagrees with the stats.

        Chunks are decompressed and cut into messages in worker threads (zstd and lz4 release
        the GIL), in file order.
        """
        known = set(self.conns)
        jobs: list[tuple[int, dict[int, NDArray[np.int64]]]] = []
        try:
            for ci in sorted(self.chunk_indexes, key=lambda c: c.offset):
                if not ci.index_offsets or not set(ci.index_offsets) <= known:
                    return False  # a chunk whose content the index does not describe
                before = self.counts.total()
                wanted: dict[int, NDArray[np.int64]] = {}
                for cid, off in ci.index_offsets.items():
                    if cid in self.want_ids:
                        wanted[cid] = self._index_positions(off)
                        self.counts[cid] += len(wanted[cid])
                    else:
                        op, body, _ = self._record_at(off, self.buf.size)
                        if op != 0x07:
                            return False
                        self.counts[cid] += self.buf.u32(body + 2) // 16
                if self.counts.total() > before:
                    self.times += [ci.start_ns, ci.end_ns]
                if wanted:
                    jobs.append((ci.offset, wanted))
            self._open_sinks()
            redo: set[int] = set()
            for parts in _ordered_map(self._load_chunk, jobs):
                for cid, part in parts.items():
                    sink = self.sinks.get(cid)
                    if sink is not None and sink.feed(*part):
                        continue
                    if sink is not None and sink.fed:
                        redo.add(cid)  # payloads already dropped: read again below
                    elif cid not in redo:
                        self.raw[cid].add(*part)
            for cid, sink in self.sinks.items():
                got = None if cid in redo else sink.result()
                if got is not None:
                    self.decoded[cid] = got
                elif not sink.failed or sink.fed:
                    redo.add(cid)
            if redo:
                self.sinks.clear()
                for cid in redo:
                    self.raw.pop(cid, None)
                again = [(off, {c: p for c, p in w.items() if c in redo}) for off, w in jobs]
                for parts in _ordered_map(self._load_chunk, [j for j in again if j[1]]):
                    for cid, part in parts.items():
                        self.raw[cid].add(*part)
            for cid in self.decoded:
                self.raw.pop(cid, None)
        except _BadIndexError:
            self.sinks.clear()
            self.decoded.clear()
            return False
        if self.stats is not None:
            return all(self.counts[c] == self.stats.get(c, 0) for c in self.conns)
        return True

    def _open_sinks(self) -> None:
        """A StreamDecoder for every wanted channel that is its topic's only channel."""
        if self.stream is None:
            return
        per_topic = Counter(c.topic for c in self.conns.values())
        for cid in self.want_ids:
            c = self.conns[cid]
            if per_topic[c.topic] == 1 and c.supported:
                sink = self.stream(c, self.counts[cid])
                if sink is not None:
                    self.sinks[cid] = sink

    def _load_chunk(self, job: tuple[int, dict[int, NDArray[np.int64]]]) -> dict[int, _Part]:
        """Decompress one chunk and cut out the messages of the wanted channels.

        Messages of channels decoded while reading stay in the chunk (it is dropped once they
        are decoded); the others are compacted to keep memory in proportion to them.
        """
        offset, wanted = job
        op, body, nxt = self._record_at(offset, self.buf.size)
        if op != 0x06:
            raise _ReadError(f"chunk index points at a {_OP_NAMES.get(op, 'unknown')} record")
        chunk = np.frombuffer(self._chunk_body(body, nxt, offset)[1], dtype=np.uint8)
        parts = {cid: _cut(chunk, pos, cid, check=True) for cid, pos in wanted.items()}
        streamed = {cid: p for cid, p in parts.items() if cid in self.sinks}
        rest = {cid: p for cid, p in parts.items() if cid not in self.sinks}
        return {**streamed, **_compact(chunk, rest)} if rest else streamed

    def _index_positions(self, off: int) -> NDArray[np.int64]:
        op, body, nxt = self._record_at(off, self.buf.size)
        n = self.buf.u32(body + 2)
        if op != 0x07 or n % 16 or body + 6 + n > nxt:
            raise _BadIndexError
        entries = np.frombuffer(bytes(self.buf.data[body + 6 : body + 6 + n]), dtype="<u8")
        positions = entries.reshape(-1, 2)[:, 1].astype(np.int64)
        positions.sort(kind="stable")  # file order
        return positions

    def _chunk_body(self, body: int, nxt: int, pos: int) -> tuple[str, bytes]:
        """Compression and decompressed records of the chunk record at ``pos``."""
        if body + 32 > nxt:
            raise _ReadError(f"chunk at offset {pos} is malformed (too short for its fields)")
        usize = self.buf.u64(body + 16)
        try:
            comp, p = self.buf.string(body + 28, nxt)
        except _ReadError as err:
            raise _ReadError(f"chunk at offset {pos} is malformed: {err}") from None
        n = self.buf.u64(p) if p + 8 <= nxt else nxt
        if p + 8 + n > nxt:
            raise _ReadError(f"chunk at offset {pos} is malformed: its records run past it")
        if usize > _max_uncompressed(comp, n):
            raise _ReadError(
                f"chunk at offset {pos} states {usize} uncompressed bytes, which {n} bytes of "
                f"{comp or 'uncompressed'} records cannot hold (limit {_MAX_CHUNK} bytes)"
            )
        try:
            records = _decompress(comp, self.buf.data[p + 8 : p + 8 + n], usize)
        except _ReadError:
            raise
        except Exception as err:
            raise _ReadError(f"chunk at offset {pos} cannot be decompressed ({comp})") from err
        crc = self.buf.u32(body + 24)  # of the uncompressed records; 0: not computed
        if crc and zlib.crc32(records) != crc:
            raise _ReadError(f"chunk at offset {pos} fails its CRC check (the file is damaged)")
        return comp, records

    def _walk(self, start: int, end: int) -> None:
        """Read records one by one (no summary, unchunked or truncated files)."""
        pos = start
        buf = self.buf
        top: dict[int, tuple[list[bytes], list[int]]] = defaultdict(lambda: ([], []))
        while pos < end:
            if pos + 9 > end or pos + 9 + buf.u64(pos + 1) > end:
                if self.has_summary:
                    raise _ReadError(
                        f"{self._name(pos)} record at offset {pos} runs into the summary section"
                    )
                self._truncated(pos, end)
                break
            op = buf.data[pos]
            body = pos + 9
            nxt = body + buf.u64(pos + 1)
            if op == 0x05:
                if nxt - body < 22:
                    raise _ReadError(
                        f"Message record at offset {pos}: {nxt - body} bytes, shorter than its "
                        "22 bytes of fields"
                    )
                cid = buf.u16(body)
                log = buf.u64(body + 6)
                self.counts[cid] += 1
                self.times.append(log)
                if cid in self.want_ids:
                    payloads, logs = top[cid]
                    payloads.append(bytes(buf.data[body + 22 : nxt]))
                    logs.append(log)
            elif op == 0x06:
                before = self.counts.total()
                try:
                    comp, data = self._chunk_body(body, nxt, pos)
                    self.compressions.add(comp or "none")
                    self._walk_chunk(data)
                except (_ReadError, struct.error) as err:
                    if self.has_summary:
                        raise
                    self.warnings.append(
                        f"chunk at offset {pos} is corrupt ({_first_line(err)}); the "
                        f"{end - pos} bytes from there on were not read, topic counts are "
                        "those of the readable part"
                    )
                    self.truncated = True
                    break
                if self.counts.total() > before:
                    self.times += [buf.u64(body), buf.u64(body + 8)]
            elif op == 0x03:
                self._parse(op, pos, body, nxt, self._schema)
            elif op == 0x04:
                self._parse(op, pos, body, nxt, self._channel)
            elif op == 0x0C:
                self._parse(op, pos, body, nxt, self._metadata)
            elif op in (0x0F, 0x02):  # DataEnd, Footer: the data section is over
                break
            pos = nxt
        for cid, (payloads, logs) in top.items():
            self.raw[cid].add_payloads(payloads, logs)

    def _walk_chunk(self, data: bytes) -> None:
        n = len(data)
        pos = 0
        unpack = struct.unpack_from
        found: dict[int, list[int]] = defaultdict(list)
        sub = _Buf(data)
        while pos < n:
            if pos + 9 > n:
                raise _ReadError("chunk records run past the chunk")
            op = data[pos]
            nxt = pos + 9 + unpack("<Q", data, pos + 1)[0]
            if nxt > n:
                raise _ReadError("chunk records run past the chunk")
            if op == 0x05:
                if nxt - pos - 9 < 22:
                    raise _ReadError(
                        f"Message record at chunk offset {pos}: {nxt - pos - 9} bytes, shorter "
                        "than its 22 bytes of fields"
                    )
                cid = unpack("<H", data, pos + 9)[0]
                self.counts[cid] += 1
                if cid in self.want_ids:
                    found[cid].append(pos)
            elif op == 0x03:
                self._chunk_record(op, pos, nxt, lambda p, e: self._schema(p, e, sub))
            elif op == 0x04:
                self._chunk_record(op, pos, nxt, lambda p, e: self._channel(p, e, sub))
            pos = nxt
        if found:
            chunk = np.frombuffer(data, dtype=np.uint8)
            parts = {
                cid: _cut(chunk, np.array(positions, dtype=np.int64), cid, check=False)
                for cid, positions in found.items()
            }
            for cid, part in _compact(chunk, parts).items():
                self.raw[cid].add(*part)

    @staticmethod
    def _chunk_record(op: int, pos: int, nxt: int, parse: Callable[[int, int], None]) -> None:
        try:
            parse(pos + 9, nxt)
        except (_ReadError, struct.error) as err:
            what = _OP_NAMES.get(op, f"opcode 0x{op:02x}")
            raise _ReadError(f"{what} record at chunk offset {pos}: {_first_line(err)}") from None

    def _truncated(self, pos: int, end: int) -> None:
        self.truncated = True
        lost = end - pos
        what = _OP_NAMES.get(self.buf.data[pos], "unknown") if pos < end else "unknown"
        total = sum(self.counts.values())
        self.warnings.append(
            f"file is truncated: the last {lost} bytes (from offset {pos}, an incomplete "
            f"{what} record) were lost; messages and topic counts are those of the readable "
            f"prefix ({total} messages)"
        )

    # results
    def count(self, cid: int) -> int:
        if self.stats is not None:
            return self.stats.get(cid, 0)
        return self.counts[cid]

    def time_range(self) -> tuple[int | None, int | None]:
        if self.stats is not None and self.stat_times is not None:
            return self.stat_times
        if self.stats is not None and not sum(self.stats.values()):
            return None, None
        if not self.times:
            return None, None
        return min(self.times), max(self.times)

    def metadata(self) -> dict[str, Any]:
        return {
            "profile": self.profile,
            "library": self.library,
            "summary": self.has_summary,
            "chunk_compression": sorted(self.compressions),
            "records": dict(self.records),
        }


def _mcap_source(
    data: bytes | mmap.mmap, source: str, want: Want | None, stream: Streamer | None = None
) -> _Source:
    m = _Mcap(data, want, stream)
    m.open()
    if want is None:
        m.scan()
    else:
        m.read()
    conns = list(m.conns.values())
    for c in conns:
        c.count = m.count(c.id)
    start, end = m.time_range()
    src = _Source(source, "mcap", conns, metadata=m.metadata(), warnings=m.warnings)
    src.start_ns, src.end_ns = start, end
    src.counts_checked = m.stats is not None and not m.truncated
    if want is not None:
        src.raw = {cid: raw for cid, raw in m.raw.items() if cid in m.want_ids}
        src.decoded = {cid: d for cid, d in m.decoded.items() if cid in m.want_ids}
        src.read_counts = {cid: len(src.raw.get(cid, RawMessages())) for cid in m.want_ids}
        for cid, (_, logs) in src.decoded.items():
            src.read_counts[cid] = len(logs)
    return src


def _mcap_file_source(path: Path, want: Want | None, stream: Streamer | None = None) -> _Source:
    _check_file(path)
    with _mapped(path) as mm:
        return _mcap_source(mm, str(path), want, stream)


def _streamer(fields: Fields | None) -> Streamer:
    """StreamDecoders for CDR and ROS 1 channels whose type resolves (else None)."""

    def make(c: _Conn, n: int) -> StreamDecoder | None:
        if c.encoding not in ("cdr", "ros1") or not c.msgtype or n <= 0:
            return None
        ros1 = c.encoding == "ros1"
        try:
            resolved = _TYPES.resolve(c.msgtype, c.schema_encoding, c.schema, ros1)
        except DecodeError:
            return None
        wanted = None if fields is None else fields.get(c.topic)
        return StreamDecoder(resolved, "ros1" if ros1 else "cdr", n, wanted)

    return make


# -- ROS 1 bags -------------------------------------------------------------------------------
def _bag_source(path: Path, want: Want | None) -> _Source:
    from rosbags.rosbag1 import Reader, ReaderError

    _check_file(path)
    with path.open("rb") as fh:
        head = fh.read(len(BAG_MAGIC))
    if not head.startswith(b"#ROSBAG V"):
        raise _ReadError("not a ROS 1 bag (no '#ROSBAG V2.0' magic)")
    if head != BAG_MAGIC:
        version = head.decode("ascii", "replace").strip()
        raise _ReadError(f"unsupported bag version {version!r} (only V2.0 is read)")
    try:
        with Reader(path) as reader:
            conns = [
                _Conn(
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
            src = _Source(str(path), "ros1bag", conns)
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
    except ReaderError as err:
        raise _ReadError(f"unreadable ROS 1 bag ({_first_line(err)})") from err
    except (struct.error, AssertionError) as err:  # rosbags' own checks of the records
        reason = _first_line(err) if str(err) else "a record is not as the format says"
        raise _ReadError(f"unreadable ROS 1 bag ({reason})") from err
    return src


# -- rosbag2 ----------------------------------------------------------------------------------
@dataclasses.dataclass
class _MetaTopic:
    name: str
    msgtype: str
    serialization_format: str
    count: int


def _load_metadata(path: Path) -> dict[str, Any]:
    from ruamel.yaml import YAML
    from ruamel.yaml.error import YAMLError

    try:
        doc = YAML(typ="safe").load(path.read_text(encoding="utf-8"))
    except (YAMLError, UnicodeDecodeError) as err:
        raise _ReadError(f"metadata.yaml is not valid YAML ({_first_line(err)})") from err
    if not isinstance(doc, dict) or not isinstance(doc.get("rosbag2_bagfile_information"), dict):
        raise _ReadError("metadata.yaml has no 'rosbag2_bagfile_information' mapping")
    info: dict[str, Any] = doc["rosbag2_bagfile_information"]
    return info


def _meta_topics(info: dict[str, Any]) -> list[_MetaTopic]:
    out = []
    try:
        for entry in info.get("topics_with_message_count") or []:
            tm = entry["topic_metadata"]
            out.append(
                _MetaTopic(
                    str(tm["name"]),
                    normalize_msgtype(str(tm["type"])),
                    str(tm.get("serialization_format", "")),
                    int(entry.get("message_count", 0)),
                )
            )
    except (KeyError, TypeError, ValueError) as err:
        raise _ReadError(f"metadata.yaml: malformed topic entry ({_first_line(err)})") from err
    return out


@contextmanager
def _sqlite(path: Path) -> Iterator[sqlite3.Connection]:
    """A read-only connection; a database with a non-empty WAL is opened as a temporary copy."""
    with path.open("rb") as fh:
        if fh.read(16) != SQLITE_MAGIC:
            raise _ReadError(f"{path.name} is not an sqlite3 database")
    wal = path.with_name(path.name + "-wal")
    with ExitStack() as stack:
        if wal.exists() and wal.stat().st_size > 0:
            tmp = Path(stack.enter_context(tempfile.TemporaryDirectory()))
            copy = tmp / path.name
            shutil.copyfile(path, copy)
            shutil.copyfile(wal, tmp / wal.name)
            conn = sqlite3.connect(copy)
        else:
            uri = path.resolve().as_uri() + "?mode=ro&immutable=1"
            conn = sqlite3.connect(uri, uri=True)
        stack.callback(conn.close)
        yield conn


def _sqlite_source(
    path: Path,
    want: Want | None,
    ids: Iterator[int],
) -> tuple[list[_Conn], dict[int, RawMessages], dict[int, tuple[int, int]]]:
    """Connections (with the database's own counts), messages read, time range per conn."""
    with _sqlite(path) as db:
        tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if not {"topics", "messages"} <= tables:
            raise _ReadError(f"{path.name} has no rosbag2 'topics' and 'messages' tables")
        defs: dict[str, tuple[str, str]] = {}
        if "message_definitions" in tables:
            for name, enc, text in db.execute(
                "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions"
            ):
                if enc:
                    defs.setdefault(str(name), (str(enc), str(text or "")))
        stats = {
            int(tid): (int(n), int(t0), int(t1))
            for tid, n, t0, t1 in db.execute(
                "SELECT topic_id, COUNT(*), MIN(timestamp), MAX(timestamp) FROM messages "
                "GROUP BY topic_id"
            )
        }
        conns: list[_Conn] = []
        local: dict[int, _Conn] = {}
        for tid, name, typ, fmt in db.execute(
            "SELECT id, name, type, serialization_format FROM topics ORDER BY id"
        ):
            senc, text = defs.get(str(typ), ("", ""))
            conn = _Conn(
                next(ids),
                str(name),
                normalize_msgtype(str(typ)),
                str(fmt),
                senc,
                text,
                stats.get(int(tid), (0, 0, 0))[0],
            )
            conns.append(conn)
            local[int(tid)] = conn
        times = {local[t].id: (s[1], s[2]) for t, s in stats.items() if t in local}
        raw: dict[int, RawMessages] = {}
        if want is not None:
            chosen = [t for t, c in local.items() if want(c.topic) and c.supported]
            payloads: dict[int, list[bytes]] = defaultdict(list)
            logs: dict[int, list[int]] = defaultdict(list)
            if chosen:
                marks = ",".join("?" * len(chosen))
                query = (
                    f"SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN ({marks}) "
                    "ORDER BY id"
                )
                for tid, stamp, data in db.execute(query, chosen):
                    payloads[tid].append(bytes(data))
                    logs[tid].append(int(stamp))
            raw = {local[t].id: RawMessages.from_payloads(payloads[t], logs[t]) for t in chosen}
    return conns, raw, times


def _storage_files(directory: Path) -> list[Path]:
    return sorted(p for p in directory.iterdir() if p.is_file() and p.suffix in (".db3", ".mcap"))


def _rosbag2_source(path: Path, want: Want | None) -> _Source:
    if not path.exists():
        raise _ReadError("does not exist")
    if path.is_file() and path.name == "metadata.yaml":
        path = path.parent
    if path.is_file():
        if path.suffix not in (".db3", ".mcap"):
            raise _ReadError(
                "not a rosbag2 bag (expected a directory with metadata.yaml, "
                "or a .db3 or .mcap storage file)"
            )
        return _storage_only(path, want)
    meta_path = path / "metadata.yaml"
    if not meta_path.is_file():
        hint = (
            " (it holds storage files: read them one by one, or recreate the metadata "
            "with 'ros2 bag reindex')"
            if _storage_files(path)
            else ""
        )
        raise _ReadError(f"not a rosbag2 bag: the directory has no metadata.yaml{hint}")
    info = _load_metadata(meta_path)
    try:
        storage = str(info["storage_identifier"])
        names = [str(x) for x in info.get("relative_file_paths") or []]
        message_count = int(info.get("message_count", 0))
        start = int(info["starting_time"]["nanoseconds_since_epoch"])
        duration = int(info["duration"]["nanoseconds"])
    except (KeyError, TypeError, ValueError) as err:
        raise _ReadError(f"metadata.yaml: missing or malformed key ({_first_line(err)})") from err
    if storage not in ("sqlite3", "mcap"):
        raise _ReadError(f"unsupported rosbag2 storage {storage!r} (sqlite3 and mcap are read)")
    mode = str(info.get("compression_mode") or "").lower()
    mode = "" if mode == "none" else mode
    fmt = str(info.get("compression_format") or "")
    if mode and (mode not in ("file", "message") or fmt != "zstd"):
        raise _ReadError(f"unsupported rosbag2 compression {fmt!r} (mode {mode!r})")
    files = [path / PurePath(n).name for n in names]
    if missing := [f.name for f in files if not f.is_file()]:
        raise _ReadError(f"storage file(s) listed in metadata.yaml are missing: {missing}")
    topics = _meta_topics(info)
    bad = sorted({t.serialization_format for t in topics} - {"cdr"})
    if bad and all(t.serialization_format != "cdr" for t in topics):
        listed = ", ".join(repr(b) for b in bad)
        raise _ReadError(f"unsupported serialization format {listed} (only 'cdr' is read)")

    conns: list[_Conn] = []
    by_key: dict[tuple[str, str], _Conn] = {}
    for i, t in enumerate(topics):
        conn = _Conn(i, t.name, t.msgtype, t.serialization_format, "", "", t.count)
        conns.append(conn)
        by_key.setdefault((t.name, t.msgtype), conn)
    src = _Source(str(path), "rosbag2", conns)
    src.metadata = {
        "version": info.get("version"),
        "storage_identifier": storage,
        "compression_format": fmt,
        "compression_mode": mode,
        "ros_distro": info.get("ros_distro"),
        "files": [f.name for f in files],
    }
    if message_count:
        src.start_ns, src.end_ns = start, start + max(duration, 0)
    if mode == "message":
        src.zstd_payloads = {c.id for c in conns}
    if want is None:
        return src  # scan: metadata.yaml has everything

    extra_ids = iter(range(len(conns), 1 << 62))
    read: dict[int, RawMessages] = defaultdict(RawMessages)
    for file in files:
        stored, raw, notes = _read_storage(file, storage, mode == "file", want, extra_ids)
        src.warnings += [f"{file.name}: {note}" for note in notes]
        for sc in stored:
            target = by_key.get((sc.topic, sc.msgtype)) or next(
                (c for c in conns if c.topic == sc.topic), None
            )
            if target is None:  # in the storage but not in metadata.yaml
                target = dataclasses.replace(sc, count=sc.count)
                conns.append(target)
                by_key[(sc.topic, sc.msgtype)] = target
                note = f"topic {sc.topic!r} is in {file.name} but not in metadata.yaml"
                src.warnings.append(note)
            elif not target.schema_encoding and sc.schema_encoding:
                target.schema, target.schema_encoding = sc.schema, sc.schema_encoding
            if sc.id in raw:
                read[target.id].extend(raw[sc.id])
    src.raw = dict(read)
    src.read_counts = _read_counts(conns, read, want)
    return src


def _read_counts(conns: list[_Conn], raw: dict[int, RawMessages], want: Want) -> dict[int, int]:
    return {c.id: len(raw.get(c.id, RawMessages())) for c in conns if want(c.topic) and c.supported}


def _read_storage(
    file: Path, storage: str, compressed: bool, want: Want, ids: Iterator[int]
) -> tuple[list[_Conn], dict[int, RawMessages], list[str]]:
    """Connections, messages and warnings of one storage file (zstd-decompressed first if
    ``compressed``)."""
    _check_file(file)
    if storage == "mcap":
        if compressed:
            src = _mcap_source(_zstd_decompress(file.read_bytes()), str(file), want)
        else:
            src = _mcap_file_source(file, want)
        remap = {c.id: next(ids) for c in src.conns}
        for c in src.conns:
            c.id = remap[c.id]
        return src.conns, {remap[k]: v for k, v in src.raw.items()}, src.warnings
    if compressed:
        with tempfile.TemporaryDirectory() as tmp:
            plain = Path(tmp) / file.with_suffix("").name
            plain.write_bytes(_zstd_decompress(file.read_bytes()))
            conns, raw, _ = _sqlite_source(plain, want, ids)
        return conns, raw, []
    conns, raw, _ = _sqlite_source(file, want, ids)
    return conns, raw, []


def _storage_only(path: Path, want: Want | None) -> _Source:
    """One storage file without metadata.yaml: everything from the file itself."""
    _check_file(path)
    if path.suffix == ".mcap":
        src = _mcap_file_source(path, want)
        src.format = "rosbag2"
        src.metadata["storage_identifier"] = "mcap"
        return src
    conns, raw, times = _sqlite_source(path, want, iter(range(1 << 62)))
    src = _Source(str(path), "rosbag2", conns, metadata={"storage_identifier": "sqlite3"})
    if stamps := [t for pair in times.values() for t in pair]:
        src.start_ns, src.end_ns = min(stamps), max(stamps)
    if want is not None:
        src.raw = raw
        src.read_counts = _read_counts(conns, raw, want)
    return src


# -- assembling the RawLog --------------------------------------------------------------------
def _want(topics: Collection[str] | None) -> Want:
    if topics is None:
        return lambda _t: True
    chosen = frozenset(topics)
    return lambda t: t in chosen


def _topic_infos(conns: list[_Conn]) -> list[TopicInfo]:
    groups: dict[str, list[_Conn]] = {}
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


def _check_encodings(src: _Source, topics: Collection[str] | None) -> None:
    """Refuse when nothing could be decoded because of the encoding; else leave it to warnings."""
    conns = src.conns if topics is None else [c for c in src.conns if c.topic in topics]
    bad = [c for c in conns if not c.supported]
    if bad and len(bad) == len(conns):
        encodings = ", ".join(sorted({repr(c.encoding) for c in bad}))
        what = "serialization format" if src.format == "rosbag2" else "message encoding"
        names = ", ".join(sorted({c.topic for c in bad})[:5])
        supported = "cdr" if src.format == "rosbag2" else ", ".join(SUPPORTED_ENCODINGS)
        raise _ReadError(f"unsupported {what} {encodings} (topics {names}); supported: {supported}")


def _decode_group(
    lib: TypeLibrary,
    conns: list[_Conn],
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
        try:
            raw = raw.map_payloads(_zstd_decompress)
        except Exception as err:
            raise DecodeError(f"payloads cannot be zstd-decompressed ({_first_line(err)})") from err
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


def _assemble(
    src: _Source,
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
    )
    if log.start_ns is not None and log.end_ns is not None and log.end_ns < log.start_ns:
        log.start_ns = log.end_ns = None
    if not decode_topics:
        return log
    by_topic: dict[str, list[_Conn]] = {}
    for c in src.conns:
        if topics is None or c.topic in topics:
            by_topic.setdefault(c.topic, []).append(c)
    lib = _TYPES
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
        groups: dict[tuple[str, str, str, str], list[_Conn]] = {}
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
        except Exception as err:  # a decoder bug must not cost the other topics
            reason = f"decoder error {type(err).__name__}: {_first_line(err)}"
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


def _run(path: str | os.PathLike[str], read: Callable[[], RawLog]) -> RawLog:
    try:
        return read()
    except LogReadError:
        raise
    except _ReadError as err:
        raise LogReadError(str(path), str(err)) from err
    except OSError as err:
        raise LogReadError(str(path), f"cannot read ({err.strerror or _first_line(err)})") from err
    except sqlite3.Error as err:
        raise LogReadError(str(path), f"unreadable sqlite3 storage ({_first_line(err)})") from err
    except Exception as err:  # a reader must not leak anything but LogReadError
        reason = f"corrupt or unreadable file ({type(err).__name__}: {_first_line(err)})"
        raise LogReadError(str(path), reason) from err


def _check_topics(src: _Source, topics: Collection[str] | None) -> None:
    """Requested topics the file does not have are named in a warning (as the ULog reader)."""
    if topics is None:
        return
    if isinstance(topics, str):
        raise _ReadError("topics must be a collection of topic names, not one string")
    have = {c.topic for c in src.conns}
    if missing := sorted(set(topics) - have):
        src.warnings.append(f"requested topics not in the log: {', '.join(missing)}")


# -- public API -------------------------------------------------------------------------------
def scan_mcap(path: str | os.PathLike[str]) -> RawLog:
    """Topics and counts of an MCAP file (statistics; counted from the stream if it has none).

    Raises
    ------
    LogReadError
        Missing, empty, not MCAP, no readable header, or no topic in a supported encoding.
    """

    def run() -> RawLog:
        src = _mcap_file_source(Path(path), None)
        _check_encodings(src, None)
        return _assemble(src, None, decode_topics=False)

    return _run(path, run)


def read_mcap(
    path: str | os.PathLike[str],
    topics: Collection[str] | None = None,
    fields: Fields | None = None,
) -> RawLog:
    """Topics, counts and decoded series of an MCAP file (all topics when ``topics`` is None).

    Raises
    ------
    LogReadError
        As :func:`scan_mcap`. Requested topics the file does not have are named in a warning.
    """

    def run() -> RawLog:
        src = _mcap_file_source(Path(path), _want(topics), _streamer(fields))
        _check_topics(src, topics)
        _check_encodings(src, topics)
        return _assemble(src, topics, decode_topics=True, fields=fields)

    return _run(path, run)


def scan_bag(path: str | os.PathLike[str]) -> RawLog:
    """Topics and counts (from the bag's index) of a ROS 1 bag.

    Raises
    ------
    LogReadError
        Missing, empty, not a v2.0 bag, or an unreadable index.
    """
    return _run(path, lambda: _assemble(_bag_source(Path(path), None), None, decode_topics=False))


def read_bag(
    path: str | os.PathLike[str],
    topics: Collection[str] | None = None,
    fields: Fields | None = None,
) -> RawLog:
    """Topics, counts and decoded series of a ROS 1 bag (all topics when ``topics`` is None).

    Raises
    ------
    LogReadError
        As :func:`scan_bag`. Requested topics the bag does not have are named in a warning.
    """

    def run() -> RawLog:
        src = _bag_source(Path(path), _want(topics))
        _check_topics(src, topics)
        return _assemble(src, topics, decode_topics=True, fields=fields)

    return _run(path, run)


def scan_rosbag2(path: str | os.PathLike[str]) -> RawLog:
    """Topics and counts (from ``metadata.yaml``) of a rosbag2 bag.

    ``path`` is the bag directory (or its ``metadata.yaml``); a single ``.db3``/``.mcap``
    storage file or a directory of them without metadata is read from the storage itself.

    Raises
    ------
    LogReadError
        Missing, not a rosbag2 bag, malformed metadata, missing storage files, unsupported
        storage, compression or serialization format.
    """

    def run() -> RawLog:
        src = _rosbag2_source(Path(path), None)
        _check_encodings(src, None)
        return _assemble(src, None, decode_topics=False)

    return _run(path, run)


def read_rosbag2(
    path: str | os.PathLike[str],
    topics: Collection[str] | None = None,
    fields: Fields | None = None,
) -> RawLog:
    """Topics, counts and decoded series of a rosbag2 bag (all topics when ``topics`` is None).

    Messages are read from every storage file directly and attributed to the metadata's
    topics by topic name and type (not by QoS). Counts are those of ``metadata.yaml``; a
    warning says so when the storage holds a different number.

    Raises
    ------
    LogReadError
        As :func:`scan_rosbag2`. Requested topics the bag does not have are named in a
        warning.
    """

    def run() -> RawLog:
        src = _rosbag2_source(Path(path), _want(topics))
        _check_topics(src, topics)
        _check_encodings(src, topics)
        return _assemble(src, topics, decode_topics=True, fields=fields)

    return _run(path, run)
