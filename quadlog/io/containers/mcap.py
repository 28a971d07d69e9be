"""MCAP files into :class:`~quadlog.io.raw.RawLog` (:func:`scan_mcap`, :func:`read_mcap`).

Any MCAP file: Profiles ``ros2`` (CDR messages,
  ``ros2msg``/``ros2idl`` schemas), ``ros1`` (``ros1msg`` schemas) and self-describing JSON
  (``json`` messages, decoded with :mod:`json`); chunks compressed with zstd, lz4 or not at
  all, or no chunks; with a summary (schemas, channels, statistics, chunk and message indexes)
  or without one, in which case the file is read as a stream and the counts are those of the
  stream. A truncated file is read up to its last complete record, with a warning saying how
  many bytes were lost. Indexed chunks are decompressed on a few threads.

See :mod:`quadlog.io.containers._roscommon` for what every ROS reader returns and raises.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import mmap
import os
import struct
import zlib
from collections import Counter, defaultdict, deque
from collections.abc import Callable, Collection, Iterator
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from quadlog.io.containers._decode import (
    Decoded,
    DecodeError,
    RawMessages,
    StreamDecoder,
    copy_rows,
    gather,
    normalize_msgtype,
)
from quadlog.io.containers._roscommon import (
    MAX_CHUNK,
    MCAP_MAGIC,
    OP_NAMES,
    TYPES,
    BadIndexError,
    Budget,
    Conn,
    Fields,
    ReadError,
    Source,
    Streamer,
    TooLargeError,
    Want,
    assemble,
    check_encodings,
    check_file,
    check_topics,
    decompress_chunk,
    first_line,
    guarded_read,
    mapped,
    max_uncompressed,
    topic_filter,
)
from quadlog.io.errors import LogReadError
from quadlog.io.raw import RawLog

__all__ = ["check_mcap_complete", "read_mcap", "scan_mcap"]


# -- MCAP -------------------------------------------------------------------------------------
def _drop_mapped_pages(data: bytes | mmap.mmap) -> None:
    """Give back the pages of a mapped file read so far (they count as the process's memory
    while mapped; a one-hour log's message indexes are 75 MB): the file is read-only and
    in the page cache, so a page needed again is mapped again."""
    if isinstance(data, mmap.mmap) and hasattr(mmap, "MADV_DONTNEED"):
        data.madvise(mmap.MADV_DONTNEED)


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
            raise ReadError(f"the length of a {what} runs past its record")
        end = pos + 4 + self.u32(pos)
        if end > limit:
            raise ReadError(f"a {what} of {end - pos - 4} bytes runs past its record")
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
            raise ReadError("malformed map in a summary record")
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
JobT = TypeVar("JobT")
"""One job of :func:`_ordered_map`."""


def _cut(chunk: NDArray[np.uint8], pos: NDArray[np.int64], cid: int, check: bool) -> _Part:
    """(buffer, payload starts, lengths, log times) of the Message records at ``pos``."""
    n = len(chunk)
    if not len(pos):
        return chunk, pos, pos, pos
    if int(pos[0]) < 0 or int(pos[-1]) + 31 > n:
        raise BadIndexError
    lens = gather(chunk, pos + 1, 8).view("<u8")[:, 0].astype(np.int64)
    if check:
        channel = gather(chunk, pos + 9, 2).view("<u2")[:, 0]
        if (
            np.any(chunk[pos] != 0x05)
            or np.any(channel != cid)
            or np.any(lens < 22)
            or np.any(pos + 9 + lens > n)
        ):
            raise BadIndexError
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
    fn: Callable[[JobT], dict[int, _Part]], jobs: list[JobT]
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
        self.budget = Budget(len(data))
        self.want = want  # None: scan only
        self.stream = stream
        self.sinks: dict[int, StreamDecoder] = {}
        self.decoded: dict[int, tuple[Decoded, NDArray[np.int64]]] = {}
        self.schemas: dict[int, tuple[str, str, bytes]] = {}
        self.conns: dict[int, Conn] = {}
        self.channel_schema: dict[int, int] = {}  # channel id -> schema id
        self.attachments: dict[int, dict[str, Any]] = {}  # by record offset
        self.attachment_lengths: dict[int, int] = {}  # by record offset, as its index states
        self.stat_record: tuple[int, int, int, int] | None = None  # messages/attach/meta/chunks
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
        self.index_problem = ""

    # records
    def _schema(self, p: int, end: int, buf: _Buf | None = None) -> None:
        buf = buf or self.buf
        if p + 2 > end:
            raise ReadError("record too short for its fields")
        sid = buf.u16(p)
        name, p = buf.string(p + 2, end)
        enc, p = buf.string(p, end)
        data, _ = buf.blob(p, end)
        self.schemas.setdefault(sid, (name, enc, data))

    def _channel(self, p: int, end: int, buf: _Buf | None = None) -> None:
        buf = buf or self.buf
        if p + 4 > end:
            raise ReadError("record too short for its fields")
        cid = buf.u16(p)
        if cid in self.conns:
            return
        sid = buf.u16(p + 2)
        topic, p = buf.string(p + 4, end)
        enc, p = buf.string(p, end)
        self.conns[cid] = Conn(cid, topic, "", enc, "", "", None)
        self.channel_schema[cid] = sid
        self._resolve(cid)
        if self.want is not None and self.want(topic):
            self.want_ids.add(cid)

    def _resolve(self, cid: int) -> None:
        """Fill in a channel's type and definition from its schema, once that is known (the
        schema may come after the channel: in the data section after a summary without it)."""
        c = self.conns[cid]
        if c.msgtype or self.channel_schema.get(cid, 0) not in self.schemas:
            return
        name, senc, data = self.schemas[self.channel_schema[cid]]
        c.msgtype = normalize_msgtype(name) if name else ""
        c.schema_encoding = senc
        c.schema = data.decode("utf-8", "replace")

    def _resolve_all(self) -> None:
        for cid in self.conns:
            self._resolve(cid)

    def _attachment(self, pos: int, p: int, end: int) -> None:
        """An Attachment record at ``pos`` (body ``p`` to ``end``): listed, its data not read."""
        if p + 16 > end:
            raise ReadError("record too short for its fields")
        log, create = struct.unpack_from("<QQ", self.buf.data, p)
        name, p = self.buf.string(p + 16, end)
        media, p = self.buf.string(p, end)
        if p + 8 > end:
            raise ReadError("record too short for its fields")
        size = self.buf.u64(p)
        if p + 8 + size + 4 > end:
            raise ReadError(f"its {size} bytes of data run past the record")
        self._add_attachment(pos, name, media, log, create, size)

    def _attachment_index(self, p: int, end: int) -> None:
        if p + 40 > end:
            raise ReadError("record too short for its fields")
        offset, length, log, create, size = struct.unpack_from("<QQQQQ", self.buf.data, p)
        name, p = self.buf.string(p + 40, end)
        media, _ = self.buf.string(p, end)
        self._add_attachment(offset, name, media, log, create, size)
        self.attachment_lengths.setdefault(offset, length)

    def _add_attachment(
        self, offset: int, name: str, media: str, log: int, create: int, size: int
    ) -> None:
        self.attachments.setdefault(
            offset,
            {
                "name": name,
                "media_type": media,
                "log_time": log,
                "create_time": create,
                "size": size,
            },
        )

    def _metadata(self, p: int, end: int) -> None:
        name, p = self.buf.string(p, end)
        values, _ = self.buf.str_map(p, end)
        self.records[name] = values

    @staticmethod
    def _parse(op: int, pos: int, body: int, nxt: int, parse: Callable[[int, int], None]) -> None:
        """``parse(body, nxt)`` of the record at ``pos``; a bad length in it names the record."""
        try:
            parse(body, nxt)
        except (ReadError, struct.error) as err:
            what = OP_NAMES.get(op, f"opcode 0x{op:02x}")
            raise ReadError(f"{what} record at offset {pos}: {first_line(err)}") from None

    def _record_at(self, pos: int, end: int) -> tuple[int, int, int]:
        """(opcode, body start, next record) of the record at ``pos``; ReadError if cut."""
        if pos + 9 > end:
            raise ReadError(f"{self._name(pos)} record at offset {pos} runs past its section")
        op = self.buf.data[pos]
        nxt = pos + 9 + self.buf.u64(pos + 1)
        if nxt > end:
            raise ReadError(
                f"{self._name(pos)} record at offset {pos} states a length of "
                f"{nxt - pos - 9} bytes, past the end of its section"
            )
        return op, pos + 9, nxt

    def _name(self, pos: int) -> str:
        """The record type at ``pos`` (as the specification names it)."""
        op = self.buf.data[pos] if 0 <= pos < self.buf.size else -1
        return OP_NAMES.get(op, "unknown")

    # opening
    def open(self) -> None:
        size = self.buf.size
        if bytes(self.buf.data[:8]) != MCAP_MAGIC:
            raise ReadError("not an MCAP file (no MCAP magic bytes)")
        try:
            op, body, self.data_start = self._record_at(8, size)
        except ReadError:
            raise ReadError("truncated MCAP file: no complete header record") from None
        if op != 0x01:
            raise ReadError("not a valid MCAP file: the first record is not a header")
        try:
            self.profile, p = self.buf.string(body, self.data_start)
            self.library, _ = self.buf.string(p, self.data_start)
        except ReadError as err:
            raise ReadError(f"Header record at offset 8: {err}") from None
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
                    except (ReadError, struct.error, IndexError) as err:
                        self.warnings.append(
                            f"the MCAP summary is unreadable ({first_line(err)}); "
                            "the file was read as a stream"
                        )
                        self.schemas.clear()
                        self.conns.clear()
                        self.channel_schema.clear()
                        self.want_ids.clear()
                        self.stats = None
                        self.stat_record = None
                        self.chunk_indexes.clear()
                        self.attachments.clear()
                        self.attachment_lengths.clear()
                        self.metadata_offsets.clear()
                        self.records.clear()

    def _read_summary(self, start: int, end: int) -> None:
        pos = start
        if not 0 < start <= end:
            raise ReadError("summary offset outside the file")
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
                    raise ReadError(f"MetadataIndex record at offset {pos} is too short")
                self.metadata_offsets.append(self.buf.u64(body))
            elif op == 0x0A:
                self._parse(op, pos, body, nxt, self._attachment_index)
            pos = nxt
        for off in self.metadata_offsets:
            op, body, nxt = self._record_at(off, self.buf.size)
            if op == 0x0C:
                self._parse(op, off, body, nxt, self._metadata)

    def _statistics(self, p: int, end: int) -> None:
        if p + 42 > end:
            raise ReadError("record too short for its fields")
        count, _, _, attachments, metadata, chunks, t0, t1 = struct.unpack_from(
            "<QHIIIIQQ", self.buf.data, p
        )
        self.stats, _ = self.buf.id_map(p + 42, end)
        self.stat_times = (t0, t1) if count else None
        self.stat_record = (count, attachments, metadata, chunks)

    def _chunk_index(self, p: int, end: int) -> None:
        if p + 32 > end:
            raise ReadError("record too short for its fields")
        t0, t1, offset, length = struct.unpack_from("<QQQQ", self.buf.data, p)
        if offset + length > self.buf.size:
            raise ReadError(f"it points at a chunk of {length} bytes at {offset}, past the file")
        offsets, p = self.buf.id_map(p + 32, end)
        comp, _ = self.buf.string(p + 8, end)
        self.compressions.add(comp or "none")
        self.chunk_indexes.append(_ChunkIndex(t0, t1, offset, offsets))

    # reading
    def scan(self) -> None:
        """Counts without decoding: from the summary where it holds them (statistics, and the
        channels and schemas they count), else from the message indexes, else from a walk of
        the data section. Statistics and message indexes are compared where both exist; when
        they disagree the data section is walked and a warning says so."""
        described = self._summary_describes()
        indexed, problem = self._index_counts() if described else (None, "")
        if described and self.stats is not None:
            problem = problem or self._stats_disagree(indexed)
            if not problem:
                self._list_records()
                return
        elif described and indexed is not None:
            self.counts = indexed
            for ci in self.chunk_indexes:
                if any(indexed[c] for c in ci.index_offsets):
                    self.times += [ci.start_ns, ci.end_ns]
            self._list_records()
            return
        if problem:
            self._distrust(problem)
        self._walk(self.data_start, self.data_end)
        self._after_walk()

    def read(self) -> None:
        if self._summary_describes() and self.chunk_indexes:
            problem = self._stats_disagree(None) if self.stats is not None else ""
            if not problem and self._read_indexed():
                self._list_records()
                return
            if problem or self.index_problem:
                self._distrust(problem or self.index_problem)
        self.raw.clear()
        self.sinks.clear()
        self.decoded.clear()
        self.counts.clear()
        self.times.clear()
        self._walk(self.data_start, self.data_end)
        self._after_walk()

    def _summary_describes(self) -> bool:
        """Whether the summary names every channel its statistics or indexes count, with the
        schemas of those channels (channels and schemas in the summary are optional)."""
        if not self.has_summary:
            return False
        counted: set[int] = set()
        if self.stats is not None:
            counted |= {c for c, n in self.stats.items() if n}
        elif self.chunk_indexes and all(ci.index_offsets for ci in self.chunk_indexes):
            counted |= {c for ci in self.chunk_indexes for c in ci.index_offsets}
        else:
            return False  # nothing in the summary counts the messages
        if not counted <= set(self.conns):
            return False
        return all(self.channel_schema.get(c, 0) in (0, *self.schemas) for c in counted)

    def _index_counts(self) -> tuple[Counter[int] | None, str]:
        """Message counts of the message indexes (None: not every chunk has them), and what is
        wrong with an index that cannot be read."""
        if not self.chunk_indexes or not all(ci.index_offsets for ci in self.chunk_indexes):
            return None, ""
        counts: Counter[int] = Counter()
        for ci in self.chunk_indexes:
            for cid, off in ci.index_offsets.items():
                try:
                    op, body, nxt = self._record_at(off, self.buf.size)
                    ok = op == 0x07 and body + 6 <= nxt and self.buf.u16(body) == cid
                except (ReadError, struct.error):
                    ok = False
                if not ok:
                    return None, f"the message index at offset {off} is not one"
                counts[cid] += self.buf.u32(body + 2) // 16
        return counts, ""

    def _stats_disagree(self, indexed: Counter[int] | None) -> str:
        """What in the statistics contradicts itself or the indexes ("" when nothing)."""
        assert self.stats is not None
        stated = {c: n for c, n in self.stats.items() if n}
        if self.stat_record is not None:
            total, _, _, chunks = self.stat_record
            if total != sum(stated.values()):
                return (
                    f"its statistics count {total} messages but {sum(stated.values())} "
                    "over the channels"
                )
            if self.chunk_indexes and chunks != len(self.chunk_indexes):
                return (
                    f"its statistics count {chunks} chunks, its chunk indexes "
                    f"{len(self.chunk_indexes)}"
                )
            spans = [(ci.start_ns, ci.end_ns) for ci in self.chunk_indexes]
            if total and spans and self.stat_times is not None:
                # the chunks' spans bound the messages' times (a writer may start a chunk's
                # span at 0: rosbag2's does), so only statistics outside them contradict
                span = (min(a for a, _ in spans), max(b for _, b in spans))
                t0, t1 = self.stat_times
                if not span[0] <= t0 <= t1 <= span[1]:
                    return (
                        f"its statistics give the log times {self.stat_times}, its chunk "
                        f"indexes {span}"
                    )
        if indexed is not None:
            found = {c: n for c, n in indexed.items() if n}
            if found != stated:
                return (
                    f"its statistics count {sum(stated.values())} messages, the message "
                    f"indexes {sum(found.values())}"
                )
        return ""

    def _distrust(self, problem: str) -> None:
        self.warnings.append(
            f"the MCAP summary disagrees with the file ({problem}); topics and counts are those "
            "of the data section"
        )
        self.stats = None
        self.stat_times = None

    def _after_walk(self) -> None:
        """After a walk of the data section: channels get the schemas found there, and the
        statistics (if any) are checked against what was found."""
        self._resolve_all()
        if self.stats is None or self.truncated:
            return
        stated = {c: n for c, n in self.stats.items() if n}
        found = {c: n for c, n in self.counts.items() if n}
        times = (min(self.times), max(self.times)) if self.times else None
        if found != stated or (found and times != self.stat_times):
            what = (
                f"its statistics count {sum(stated.values())} messages, the data section holds "
                f"{sum(found.values())}"
                if found != stated
                else f"its statistics give the log times {self.stat_times}, the data section "
                f"{times}"
            )
            self.warnings.append(
                f"the MCAP summary disagrees with the file ({what}); topics and counts are "
                "those of the data section"
            )
            self.stats = None
            self.stat_times = None

    def _list_records(self) -> None:
        """Metadata and attachments the summary does not index: from the data section's
        top-level records (chunks are skipped, not decompressed)."""
        if self.stat_record is not None:
            _, attachments, metadata, _ = self.stat_record
            if attachments <= len(self.attachments) and metadata <= len(self.metadata_offsets):
                return
        pos, end = self.data_start, self.data_end
        while pos < end:
            if pos + 9 > end or pos + 9 + self.buf.u64(pos + 1) > end:
                raise ReadError(
                    f"{self._name(pos)} record at offset {pos} runs into the summary section"
                )
            op, body, nxt = self.buf.data[pos], pos + 9, pos + 9 + self.buf.u64(pos + 1)
            if op == 0x0C:
                self._parse(op, pos, body, nxt, self._metadata)
            elif op == 0x09:
                self._parse(op, pos, body, nxt, functools.partial(self._attachment, pos))
            elif op in (0x0F, 0x02):
                break
            pos = nxt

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
        except BadIndexError:
            self.sinks.clear()
            self.decoded.clear()
            return False
        if self.stats is not None and any(
            self.counts[c] != self.stats.get(c, 0) for c in self.conns
        ):
            self.index_problem = "its statistics and its message indexes count other messages"
            return False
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
            raise ReadError(f"chunk index points at a {OP_NAMES.get(op, 'unknown')} record")
        chunk = np.frombuffer(self._chunk_body(body, nxt, offset)[1], dtype=np.uint8)
        parts = {cid: _cut(chunk, pos, cid, check=True) for cid, pos in wanted.items()}
        streamed = {cid: p for cid, p in parts.items() if cid in self.sinks}
        rest = {cid: p for cid, p in parts.items() if cid not in self.sinks}
        return {**streamed, **_compact(chunk, rest)} if rest else streamed

    def _index_positions(self, off: int) -> NDArray[np.int64]:
        op, body, nxt = self._record_at(off, self.buf.size)
        n = self.buf.u32(body + 2)
        if op != 0x07 or n % 16 or body + 6 + n > nxt:
            raise BadIndexError
        entries = np.frombuffer(bytes(self.buf.data[body + 6 : body + 6 + n]), dtype="<u8")
        positions = entries.reshape(-1, 2)[:, 1].astype(np.int64)
        positions.sort(kind="stable")  # file order
        return positions

    def _chunk_body(self, body: int, nxt: int, pos: int) -> tuple[str, bytes]:
        """Compression and decompressed records of the chunk record at ``pos``."""
        if body + 32 > nxt:
            raise ReadError(f"chunk at offset {pos} is malformed (too short for its fields)")
        usize = self.buf.u64(body + 16)
        try:
            comp, p = self.buf.string(body + 28, nxt)
        except ReadError as err:
            raise ReadError(f"chunk at offset {pos} is malformed: {err}") from None
        n = self.buf.u64(p) if p + 8 <= nxt else nxt
        if p + 8 + n > nxt:
            raise ReadError(f"chunk at offset {pos} is malformed: its records run past it")
        if usize > max_uncompressed(comp, n):
            raise ReadError(
                f"chunk at offset {pos} states {usize} uncompressed bytes, which {n} bytes of "
                f"{comp or 'uncompressed'} records cannot hold (limit {MAX_CHUNK} bytes)"
            )
        if comp:
            self.budget.take(pos, f"chunk at offset {pos}", n, usize)
        try:
            records = decompress_chunk(comp, self.buf.data[p + 8 : p + 8 + n], usize)
        except ReadError:
            raise
        except Exception as err:
            raise ReadError(f"chunk at offset {pos} cannot be decompressed ({comp})") from err
        crc = self.buf.u32(body + 24)  # of the uncompressed records; 0: not computed
        if crc and zlib.crc32(records) != crc:
            raise ReadError(f"chunk at offset {pos} fails its CRC check (the file is damaged)")
        return comp, records

    def _walk(self, start: int, end: int) -> None:
        """Read records one by one (no summary, unchunked or truncated files)."""
        pos = start
        buf = self.buf
        top: dict[int, tuple[list[bytes], list[int]]] = defaultdict(lambda: ([], []))
        while pos < end:
            if pos + 9 > end or pos + 9 + buf.u64(pos + 1) > end:
                if self.has_summary:
                    raise ReadError(
                        f"{self._name(pos)} record at offset {pos} runs into the summary section"
                    )
                self._truncated(pos, end)
                break
            op = buf.data[pos]
            body = pos + 9
            nxt = body + buf.u64(pos + 1)
            if op == 0x05:
                if nxt - body < 22:
                    raise ReadError(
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
                try:
                    comp, data = self._chunk_body(body, nxt, pos)
                    self.compressions.add(comp or "none")
                    self._walk_chunk(data)
                except (ReadError, struct.error) as err:
                    if self.has_summary or isinstance(err, TooLargeError):
                        raise
                    self.warnings.append(
                        f"chunk at offset {pos} is corrupt ({first_line(err)}); the "
                        f"{end - pos} bytes from there on were not read, topic counts are "
                        "those of the readable part"
                    )
                    self.truncated = True
                    break
            elif op == 0x09:
                self._parse(op, pos, body, nxt, functools.partial(self._attachment, pos))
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
        lo, hi = 1 << 64, -1
        while pos < n:
            if pos + 9 > n:
                raise ReadError("chunk records run past the chunk")
            op = data[pos]
            nxt = pos + 9 + unpack("<Q", data, pos + 1)[0]
            if nxt > n:
                raise ReadError("chunk records run past the chunk")
            if op == 0x05:
                if nxt - pos - 9 < 22:
                    raise ReadError(
                        f"Message record at chunk offset {pos}: {nxt - pos - 9} bytes, shorter "
                        "than its 22 bytes of fields"
                    )
                cid, log = unpack("<H4xQ", data, pos + 9)
                self.counts[cid] += 1
                lo, hi = min(lo, log), max(hi, log)
                if cid in self.want_ids:
                    found[cid].append(pos)
            elif op == 0x03:
                self._chunk_record(op, pos, nxt, lambda p, e: self._schema(p, e, sub))
            elif op == 0x04:
                self._chunk_record(op, pos, nxt, lambda p, e: self._channel(p, e, sub))
            pos = nxt
        if hi >= 0:
            self.times += [lo, hi]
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
        except (ReadError, struct.error) as err:
            what = OP_NAMES.get(op, f"opcode 0x{op:02x}")
            raise ReadError(f"{what} record at chunk offset {pos}: {first_line(err)}") from None

    def _truncated(self, pos: int, end: int) -> None:
        self.truncated = True
        lost = end - pos
        what = OP_NAMES.get(self.buf.data[pos], "unknown") if pos < end else "unknown"
        total = sum(self.counts.values())
        self.warnings.append(
            f"file is truncated: the last {lost} bytes (from offset {pos}, an incomplete "
            f"{what} record) were lost; messages and topic counts are those of the readable "
            f"prefix ({total} messages)"
        )

    def attachment_data(self, name: str) -> bytes | None:
        """The data of the attachment ``name`` once its CRC is checked, or None when the file
        has none (or its record states no CRC: nobody vouched for those bytes, and a warning
        says so). ReadError when the record is not where its index says, or fails its CRC.

        The CRC covers everything in the record after its opcode and length, up to the CRC
        itself (the ``mcap`` library skips attachment CRCs when reading, mcap 1.6
        ``records.Attachment.read``).
        """
        size = self.buf.size
        for off in sorted(self.attachments):
            if self.attachments[off]["name"] != name:
                continue
            length = self.attachment_lengths.get(off)
            if length is None and off >= 0 and off + 9 <= size:
                length = 9 + self.buf.u64(off + 1)  # listed from the data section
            if length is None or off < 0 or length < 9 + 32 or off + length > size:
                raise ReadError(f"attachment {name!r}: index points outside the file")
            # a view of the record, released before the mmap closes: only the data is copied
            # (the record was copied whole, then its data again: 2 x 100 MB for a one-hour log)
            _drop_mapped_pages(self.buf.data)
            with memoryview(self.buf.data) as whole:
                return self._attachment_body(name, whole[off : off + length])
        return None

    def _attachment_body(self, name: str, rec: memoryview) -> bytes | None:
        with rec, rec[9:] as body:
            if rec[0] != 0x09 or int.from_bytes(rec[1:9], "little") != len(body):
                raise ReadError(f"attachment {name!r}: index points at another record")
            stored = int.from_bytes(body[-4:], "little")
            if stored == 0:
                self.warnings.append(f"attachment {name!r} states no CRC; its data is not used")
                return None
            if zlib.crc32(body[:-4]) != stored:
                raise ReadError(f"attachment {name!r} fails its CRC check (the file is damaged)")
            pos = 16  # log_time, create_time
            for _ in range(2):  # name, media type
                pos += 4 + int.from_bytes(body[pos : pos + 4], "little")
            n = int.from_bytes(body[pos : pos + 8], "little")
            if pos + 8 + n + 4 != len(body):
                raise ReadError(f"attachment {name!r}: its lengths do not add up")
            return bytes(body[pos + 8 : pos + 8 + n])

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

    def metadata(self) -> dict[str, object]:
        return {
            "profile": self.profile,
            "library": self.library,
            "summary": self.has_summary,
            "chunk_compression": sorted(self.compressions),
            "records": dict(self.records),
            "attachments": [self.attachments[k] for k in sorted(self.attachments)],
        }


def mcap_source(
    data: bytes | mmap.mmap,
    source: str,
    want: Want | None,
    stream: Streamer | None = None,
    attachments: Collection[str] = (),
) -> Source:
    m = _Mcap(data, want, stream)
    m.open()
    if want is None:
        m.scan()
    else:
        m.read()
    found = {name: m.attachment_data(name) for name in attachments}
    conns = list(m.conns.values())
    for c in conns:
        c.count = m.count(c.id)
    start, end = m.time_range()
    src = Source(source, "mcap", conns, metadata=m.metadata(), warnings=m.warnings)
    src.metadata_records = {name: dict(values) for name, values in m.records.items()}
    src.attachments = {name: data for name, data in found.items() if data is not None}
    src.start_ns, src.end_ns = start, end
    src.counts_checked = m.stats is not None and not m.truncated
    if want is not None:
        src.raw = {cid: raw for cid, raw in m.raw.items() if cid in m.want_ids}
        src.decoded = {cid: d for cid, d in m.decoded.items() if cid in m.want_ids}
        src.read_counts = {cid: len(src.raw.get(cid, RawMessages())) for cid in m.want_ids}
        for cid, (_, logs) in src.decoded.items():
            src.read_counts[cid] = len(logs)
    return src


def mcap_file_source(
    path: Path,
    want: Want | None,
    stream: Streamer | None = None,
    attachments: Collection[str] = (),
) -> Source:
    check_file(path)
    with mapped(path) as mm:
        return mcap_source(mm, str(path), want, stream, attachments)


def check_mcap_complete(path: str | os.PathLike[str]) -> None:
    """Refuse an MCAP file that does not end with its closing magic (cut, or unfinished)."""
    p = Path(path)
    size = p.stat().st_size
    with p.open("rb") as fh:
        if size < 2 * len(MCAP_MAGIC) + 9:
            raise LogReadError(str(path), "truncated MCAP file (shorter than header + footer)")
        fh.seek(-len(MCAP_MAGIC), os.SEEK_END)
        if fh.read() != MCAP_MAGIC:
            raise LogReadError(str(path), "truncated MCAP file (no closing magic; unfinished?)")


def _streamer(fields: Fields | None) -> Streamer:
    """StreamDecoders for CDR and ROS 1 channels whose type resolves (else None)."""

    def make(c: Conn, n: int) -> StreamDecoder | None:
        if c.encoding not in ("cdr", "ros1") or not c.msgtype or n <= 0:
            return None
        ros1 = c.encoding == "ros1"
        try:
            resolved = TYPES.resolve(c.msgtype, c.schema_encoding, c.schema, ros1)
        except DecodeError:
            return None
        wanted = None if fields is None else fields.get(c.topic)
        return StreamDecoder(resolved, "ros1" if ros1 else "cdr", n, wanted)

    return make


# -- public API -------------------------------------------------------------------------------
def scan_mcap(path: str | os.PathLike[str]) -> RawLog:
    """Topics and counts of an MCAP file, whatever its message encoding: the summary's where it
    holds them (statistics and the channels they count), else the message indexes', else those
    of a walk of the data section (and a warning when the summary disagrees with the file).

    Raises
    ------
    LogReadError
        Missing, empty, not MCAP, no readable header, or a malformed record.
    """

    def run() -> RawLog:
        src = mcap_file_source(Path(path), None)
        return assemble(src, None, decode_topics=False)

    return guarded_read(path, run)


def read_mcap(
    path: str | os.PathLike[str],
    topics: Collection[str] | None = None,
    fields: Fields | None = None,
    *,
    attachments: Collection[str] = (),
) -> RawLog:
    """Topics, counts and decoded series of an MCAP file (all topics when ``topics`` is None),
    with every metadata record (``RawLog.metadata_records``) and the data of the attachments
    named in ``attachments`` (``RawLog.attachments``; each CRC checked, left out when the file
    has none of that name or its record states no CRC).

    Raises
    ------
    LogReadError
        As :func:`scan_mcap`; an attachment asked for that fails its CRC or is not where its
        index says. Requested topics the file does not have are named in a warning.
    """

    def run() -> RawLog:
        if topics is not None and not isinstance(topics, str) and len(topics) == 0:
            # nothing to decode: the summary's counts, as a scan (no message index is walked)
            src = mcap_file_source(Path(path), None, None, attachments)
        else:
            src = mcap_file_source(Path(path), topic_filter(topics), _streamer(fields), attachments)
        check_topics(src, topics)
        check_encodings(src, topics)
        return assemble(src, topics, decode_topics=True, fields=fields)

    return guarded_read(path, run)
