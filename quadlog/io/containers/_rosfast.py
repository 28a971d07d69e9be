"""The compiled fast path of the ROS decoder: a walk of the serialised bytes in numba.

A topic's messages are walked by one compiled loop that follows a flat *program* of
operations (align, copy a primitive, skip a string, check a count, ...). The program is
unrolled from the message type and the first message's sequence lengths, mimicking rosbags'
generated deserialisers (CDR alignment is rosbags' own: it tracks which alignment is already
known and pads only where its generated code pads). Sequences of messages (``points``,
``transforms``) are unrolled to the first message's lengths and checked in every message;
sequences of numbers may vary between messages (the field is then skipped, as the general
decoder does). Only the wanted columns are written; the others are stepped over.

Each message's values are one row of a single output buffer (one stream of writes), so the
fields come back as strided views of it, without per-field copies. Strings other than
``header.frame_id`` are skipped, and any non-ASCII byte in a string makes the walk give up
(the general decoder then decides, with its UTF-8 check). Any walk that does not end exactly
where rosbags would accept the message also gives up; the caller then uses the general
decoder.

Most topics repeat one layout: messages of one length whose counts and string lengths equal
the first's share every byte position (CDR alignment is relative to the payload). The walk of a
part's first message records where it read (:meth:`Runner._trace`); :func:`_gather` then
checks those counts, lengths, terminators and text in every message and copies the wanted
bytes as runs, and hands a part that does not fit back to the walk.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, Protocol, cast

from quadlog.core.jit import CACHE  # first: it settles numba's cache folder, read on import

# isort: split
import numba
import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = ["Program", "build_program", "run_program"]

_BASE, _NAME, _ARRAY, _SEQUENCE = 1, 2, 3, 4
HEADER_TYPE = "std_msgs/msg/Header"

# op codes (rows of the int64 program: code, a, b, c, d, e)
OP_ALIGN = 0  # a: alignment
OP_PRIM = 1  # a: size, b: slot (-1: skip), c: 1 for bool (normalised to 0/1)
OP_STR = 2  # a: -1 skip, -2 header.frame_id
OP_COUNT = 3  # a: expected count of a sequence of messages (must match)
OP_PSEQ = 4  # a: element size, b: alignment (0: none), c: expected, d: first slot, e: seq id
OP_STRS = 5  # a: expected count, b: seq id (strings: skipped; a varying count is noted)
OP_SKIP = 6  # a: bytes

# slot ids of the header stamp
SLOT_SEC = 0
SLOT_NSEC = 1

_SIZES = {
    "bool": 1,
    "byte": 1,
    "char": 1,
    "int8": 1,
    "uint8": 1,
    "int16": 2,
    "uint16": 2,
    "int32": 4,
    "uint32": 4,
    "int64": 8,
    "uint64": 8,
    "float32": 4,
    "float64": 8,
}


class _UnsupportedError(Exception):
    pass


@dataclasses.dataclass
class Program:
    """A compiled walk: the ops, the output slots and how slots become fields."""

    ops: NDArray[np.int64]
    slot_dtypes: list[np.dtype[Any]]  # slot 0, 1: header sec, nanosec (when has_header)
    columns: list[tuple[str, int, int]]  # (field name, slot, seq id or -1), in field order
    skipped: list[tuple[str, int]]  # (field name, seq id or -1: always skipped), in order
    n_seq: int
    has_header: bool
    frame0: bytes
    cdr: bool
    max_sequence: int


class _Items(Protocol):
    """A message field's array or sequence value (a list, or a numpy array)."""

    def __len__(self) -> int: ...
    def __getitem__(self, i: int, /) -> object: ...


def _align(desc: Any, store: Typestore) -> int:
    node, detail = desc
    if node == _BASE:
        return 4 if detail[0] == "string" else _SIZES[detail[0]]
    if node == _NAME:
        return _align(store.fielddefs[detail][1][0][1], store)
    if node == _ARRAY:
        return _align(detail[0], store)
    return 4


def _align_after(desc: Any, store: Typestore) -> int:
    node, detail = desc
    if node == _BASE:
        return 1 if detail[0] == "string" else _SIZES[detail[0]]
    if node == _NAME:
        return _align_after(store.fielddefs[detail][1][-1][1], store)
    if node == _ARRAY:
        return _align_after(detail[0], store)
    return min(4, _align_after(detail[0], store))


def _attr(name: str) -> str:
    import keyword

    return f"{name}_" if keyword.iskeyword(name) else name


class _Builder:
    def __init__(
        self,
        store: Typestore,
        cdr: bool,
        want: Callable[[str], bool],
        numeric: dict[str, type[np.generic]],
        max_array: int,
    ) -> None:
        self.store = store
        self.cdr = cdr
        self.want = want
        self.numeric = numeric
        self.max_array = max_array
        self.ops: list[tuple[int, ...]] = []
        self.slot_dtypes: list[np.dtype[Any]] = []
        self.columns: list[tuple[str, int, int]] = []
        self.skipped: list[tuple[str, int]] = []
        self.n_seq = 0

    def op(self, *row: int) -> None:
        self.ops.append(row + (0,) * (6 - len(row)))

    def slot(self, dtype: np.dtype[np.generic]) -> int:
        self.slot_dtypes.append(dtype)
        return len(self.slot_dtypes) - 1

    def column(self, name: str, dtype: np.dtype[np.generic], seq: int = -1) -> int:
        if not self.want(name):
            return -1
        s = self.slot(dtype)
        self.columns.append((name, s, seq))
        return s

    def fields(
        self, fields: Sequence[tuple[str, Any]], obj: object, prefix: str, top: bool
    ) -> None:
        """Ops for a message's fields (rosbags: every generated function starts aligned 8)."""
        aligned = 8
        items = list(fields)
        for k, (fname, desc) in enumerate(items):
            if fname == "structure_needs_at_least_one_member" and not self.cdr:
                continue
            node, detail = desc
            value = getattr(obj, _attr(fname))
            name = prefix + fname
            if top and fname == "header" and desc == (_NAME, HEADER_TYPE):
                self.header(value)
                aligned = _align_after(desc, self.store)
            elif node == _NAME:
                self.fields(self.store.fielddefs[detail][1], value, f"{name}.", False)
                aligned = _align_after(desc, self.store)
            elif node == _BASE:
                aligned = self.base(detail[0], name)
            elif node == _ARRAY:
                aligned = self.array(detail, value, name)
            else:
                aligned = self.sequence(detail, value, name)
            if self.cdr and k + 1 < len(items):
                nxt = _align(items[k + 1][1], self.store)
                if aligned < nxt:
                    self.op(OP_ALIGN, nxt)
                    aligned = nxt

    def header(self, value: object) -> None:
        """std_msgs/Header: stamp into slots 0 and 1, frame_id noted, the rest stepped over."""
        hdr = self.store.fielddefs[HEADER_TYPE][1]
        names = [f for f, _ in hdr]
        if "stamp" not in names or "frame_id" not in names:
            raise _UnsupportedError
        aligned = 8
        for k, (fname, desc) in enumerate(hdr):
            node, detail = desc
            detail = cast(Any, detail)
            if fname == "stamp":
                time = self.store.fielddefs[detail][1] if node == _NAME else None
                if time is None or [f for f, _ in time] != ["sec", "nanosec"]:
                    raise _UnsupportedError
                for slot, (_, tdesc) in zip((SLOT_SEC, SLOT_NSEC), time, strict=True):
                    if tdesc[0] != _BASE or tdesc[1][0] not in ("int32", "uint32"):
                        raise _UnsupportedError
                    self.slot_dtypes[slot] = np.dtype(
                        "<" + ("i4" if "u" not in tdesc[1][0] else "u4")
                    )
                    self.op(OP_PRIM, 4, slot, 0)
                aligned = 4
            elif fname == "frame_id":
                if desc != (_BASE, ("string", 0)):
                    raise _UnsupportedError
                self.op(OP_STR, -2)
                aligned = 1
            elif node == _BASE and detail[0] in _SIZES:
                self.op(OP_PRIM, _SIZES[detail[0]], -1, 0)
                aligned = _SIZES[detail[0]]
            else:
                raise _UnsupportedError
            if self.cdr and k + 1 < len(hdr):
                nxt = _align(hdr[k + 1][1], self.store)
                if aligned < nxt:
                    self.op(OP_ALIGN, nxt)
                    aligned = nxt

    def base(self, typ: str, name: str) -> int:
        if typ == "string":
            self.op(OP_STR, -1)
            return 1
        if typ not in _SIZES or typ not in self.numeric:
            raise _UnsupportedError
        size = _SIZES[typ]
        slot = self.column(name, np.dtype(self.numeric[typ]))
        self.op(OP_PRIM, size, slot, int(typ == "bool"))
        return size

    def _elem_dtype(self, typ: str) -> np.dtype[np.generic]:
        from rosbags.serde.utils import ndtype

        dtype: np.dtype[Any] = np.dtype(getattr(np, ndtype(typ)))
        return dtype

    def array(self, detail: Any, value: _Items, name: str) -> int:
        inner, k = detail
        if inner[0] == _BASE:
            typ = inner[1][0]
            if typ == "string":
                for i in range(k):
                    if i and self.cdr:
                        self.op(OP_ALIGN, 4)
                    self.op(OP_STR, -1)
                if k > self.max_array:
                    self.skipped.append((name, -1))
                return 1
            if typ not in _SIZES:
                raise _UnsupportedError
            size = _SIZES[typ]
            if k > self.max_array:
                self.skipped.append((name, -1))
                self.op(OP_SKIP, k * size)
                return size
            dtype = self._elem_dtype(typ)
            for i in range(k):
                self.op(OP_PRIM, size, self.column(f"{name}[{i}]", dtype), 0)
            return size
        if inner[0] != _NAME or len(value) != k:
            raise _UnsupportedError
        sub = self.store.fielddefs[inner[1]][1]
        before, after = _align(inner, self.store), _align_after(inner, self.store)
        big = k > self.max_array
        want, n_skipped = self.want, len(self.skipped)
        if big:  # not flattened: stepped over
            self.want = lambda _n: False
        for i in range(k):
            if self.cdr and before > after:
                self.op(OP_ALIGN, before)
            self.fields(sub, value[i], f"{name}[{i}].", False)
        if big:
            self.want = want
            del self.skipped[n_skipped:]
            self.skipped.append((name, -1))
        return after

    def sequence(self, detail: Any, value: _Items, name: str) -> int:
        inner = detail[0]
        k = len(value)
        aligned = 4
        if inner[0] == _BASE:
            typ = inner[1][0]
            seq = self.n_seq
            self.n_seq += 1
            if typ == "string":
                self.op(OP_STRS, k, seq)
                self.skipped.append((name, -1 if k > self.max_array else seq))
                return 1
            if typ not in _SIZES:
                raise _UnsupportedError
            size = _SIZES[typ]
            al = size if self.cdr and aligned < size else 0
            if k > self.max_array:
                self.skipped.append((name, -1))
                self.op(OP_PSEQ, size, al, k, -1, seq)
            else:
                dtype = self._elem_dtype(typ)
                slots = [self.column(f"{name}[{i}]", dtype, seq) for i in range(k)]
                if any(s >= 0 for s in slots) and slots != list(range(slots[0], slots[0] + k)):
                    raise _UnsupportedError
                first = slots[0] if slots and slots[0] >= 0 else -1
                if first < 0 and any(s >= 0 for s in slots):
                    raise _UnsupportedError  # only some elements wanted: keep it simple
                self.op(OP_PSEQ, size, al, k, first, seq)
                self.skipped.append((name, seq))
            return min(4, size)
        if inner[0] != _NAME or k > self.max_array:
            raise _UnsupportedError
        self.op(OP_COUNT, k)
        sub = self.store.fielddefs[inner[1]][1]
        before = _align(inner, self.store)
        for i in range(k):
            if self.cdr:
                self.op(OP_ALIGN, before)
            self.fields(sub, value[i], f"{name}[{i}].", False)
        return min(4, _align_after(inner, self.store))


def _merge_skips(ops: list[tuple[int, ...]]) -> list[tuple[int, ...]]:
    """Runs of primitives nobody wants (and skips) become one skip."""
    out: list[tuple[int, ...]] = []
    for row in ops:
        skip = row[1] if row[0] == OP_SKIP else row[1] if row[0] == OP_PRIM and row[2] < 0 else -1
        if skip >= 0 and out and out[-1][0] == OP_SKIP:
            out[-1] = (OP_SKIP, out[-1][1] + skip, 0, 0, 0, 0)
        elif skip >= 0:
            out.append((OP_SKIP, skip, 0, 0, 0, 0))
        else:
            out.append(row)
    return out


def build_program(
    store: Typestore,
    root: str,
    cdr: bool,
    first: Any,
    want: Callable[[str], bool],
    numeric: dict[str, type[np.generic]],
    max_array: int,
) -> Program | None:
    """The program of ``root`` unrolled to the first message ``first`` (a rosbags object)."""
    fields = store.fielddefs.get(root, ([], []))[1]
    if not fields:
        return None
    b = _Builder(store, cdr, want, numeric, max_array)
    has_header = any(f == "header" and d == (_NAME, HEADER_TYPE) for f, d in fields)
    b.slot(np.dtype("<i4"))
    b.slot(np.dtype("<u4"))
    try:
        b.fields(fields, first, "", True)
    except (_UnsupportedError, KeyError, AttributeError, TypeError):
        return None
    frame0 = b""
    if has_header:
        try:
            frame0 = str(first.header.frame_id).encode("ascii")
        except UnicodeEncodeError:
            return None
    ops = np.array(_merge_skips(b.ops), dtype=np.int64).reshape(-1, 6)
    return Program(
        ops,
        b.slot_dtypes,
        b.columns,
        b.skipped,
        b.n_seq,
        has_header,
        frame0,
        cdr,
        int(getattr(store, "max_sequence_length", 2**32 - 1)),
    )


@numba.njit(cache=CACHE, nogil=True, boundscheck=False, inline="always")
def _u32(buf: NDArray[np.uint8], p: int) -> np.int64:
    """The little-endian uint32 at ``buf[p]`` (as int64). Inlined at numba's IR level: a call
    that passes the array would cost reference counting per message."""
    return (
        np.int64(buf[p])
        | (np.int64(buf[p + 1]) << 8)
        | (np.int64(buf[p + 2]) << 16)
        | (np.int64(buf[p + 3]) << 24)
    )


# kinds of the walk's records (rows: kind, a, b, c, d)
REC_U32, REC_ZERO, REC_TEXT, REC_COPY, REC_FRAME = 0, 1, 2, 3, 4
_NO_RECORD = np.zeros((0, 5), dtype=np.int64)  # a walk that records nothing
_NO_COUNT = np.zeros(1, dtype=np.int64)


@numba.njit(cache=CACHE, nogil=True)
def _rec(
    rec: NDArray[np.int64], nrec: NDArray[np.int64], kind: int, a: int, b: int, c: int, d: int
) -> bool:
    """Append one record; False when ``rec`` is full. Called only while recording."""
    k = nrec[0]
    if k >= rec.shape[0]:
        return False
    rec[k, 0] = kind
    rec[k, 1] = a
    rec[k, 2] = b
    rec[k, 3] = c
    rec[k, 4] = d
    nrec[0] = k + 1
    return True


@numba.njit(cache=CACHE, nogil=True, boundscheck=False)
def _walk(
    buf: NDArray[np.uint8],
    starts: NDArray[np.int64],
    lengths: NDArray[np.int64],
    ops: NDArray[np.int64],
    slot_off: NDArray[np.int64],
    stride: int,
    row0: int,
    out: NDArray[np.uint8],
    vflags: NDArray[np.int8],
    frame0: NDArray[np.uint8],
    frame_flag: NDArray[np.int8],
    cdr: bool,
    max_seq: int,
    rec: NDArray[np.int64],
    nrec: NDArray[np.int64],
) -> int:
    """Walk every message; -1 when all fit, else the index of the first that does not.

    With a non-empty ``rec`` (rows of ``REC_*`` kind and values, ``nrec[0]`` of them used) the
    walk also records where it read (the payload offsets of counts and string lengths with
    their values, string bytes and terminators, the frame id, the wanted values): the layout
    :meth:`Runner._trace` takes from one message for :func:`_gather`. A record that does not
    fit ends the walk as a message that does not fit."""
    count: Any
    n: Any
    nops = ops.shape[0]
    nf = frame0.shape[0]
    record = rec.shape[0] > 0
    for i in range(starts.shape[0]):
        start = starts[i]
        length = lengths[i]
        if cdr:
            if length < 4 or buf[start] != 0 or buf[start + 1] != 1:
                return i
            base = start + 4
            end = length - 4
        else:
            base = start
            end = length
        row = row0 + i
        pos = 0
        for j in range(nops):
            code = ops[j, 0]
            if code == 0:  # align
                a = ops[j, 1]
                pos = (pos + a - 1) & -a
            elif code == 1:  # primitive
                size = ops[j, 1]
                if pos + size > end:
                    return i
                slot = ops[j, 2]
                if slot >= 0:
                    if record and not _rec(rec, nrec, REC_COPY, pos, size, slot, ops[j, 3]):
                        return i
                    dst = row * stride + slot_off[slot]
                    if ops[j, 3] == 1:
                        out[dst] = 1 if buf[base + pos] != 0 else 0
                    else:
                        q = base + pos
                        for b in range(size):
                            out[dst + b] = buf[q + b]
                pos += size
            elif code == 2 or code == 5:  # string(s)
                count = 1
                if code == 5:
                    if pos + 4 > end:
                        return i
                    p = base + pos
                    count = _u32(buf, p)
                    if record and not _rec(rec, nrec, REC_U32, pos, count, 0, 0):
                        return i
                    pos += 4
                    if count > max_seq or pos + count * (5 if cdr else 4) > end:
                        return i
                    if count != ops[j, 1]:
                        vflags[ops[j, 2]] = 1
                for _ in range(count):
                    if code == 5 and cdr:
                        pos = (pos + 3) & -4
                    if pos + 4 > end:
                        return i
                    p = base + pos
                    n = _u32(buf, p)
                    if record and not _rec(rec, nrec, REC_U32, pos, n, 0, 0):
                        return i
                    s0 = pos + 4
                    pos = s0 + n
                    if pos > end:
                        return i
                    if cdr:
                        if n < 1 or buf[base + pos - 1] != 0:
                            return i
                        n -= 1
                        if record and not _rec(rec, nrec, REC_ZERO, pos - 1, 0, 0, 0):
                            return i
                    if record:
                        if not _rec(rec, nrec, REC_TEXT, s0, n, 0, 0):
                            return i
                        frame = code == 2 and ops[j, 1] == -2
                        if frame and not _rec(rec, nrec, REC_FRAME, s0, n, 0, 0):
                            return i
                    for b in range(n):
                        if buf[base + s0 + b] >= 128:
                            return i
                    if code == 2 and ops[j, 1] == -2 and frame_flag[0] == 0:
                        if n != nf:
                            frame_flag[0] = 1
                        else:
                            for b in range(n):
                                if buf[base + s0 + b] != frame0[b]:
                                    frame_flag[0] = 1
                                    break
            elif code == 3:  # count of a sequence of messages
                if pos + 4 > end:
                    return i
                p = base + pos
                n = _u32(buf, p)
                if n != ops[j, 1]:
                    return i
                if record and not _rec(rec, nrec, REC_U32, pos, n, 0, 0):
                    return i
                pos += 4
            elif code == 4:  # sequence of numbers
                if pos + 4 > end:
                    return i
                p = base + pos
                n = _u32(buf, p)
                if record and not _rec(rec, nrec, REC_U32, pos, n, 0, 0):
                    return i
                pos += 4
                size = ops[j, 1]
                if n > max_seq or pos + n * size > end:
                    return i
                a = ops[j, 2]
                if n and a:
                    pos = (pos + a - 1) & -a
                if pos + n * size > end:
                    return i
                if n != ops[j, 3]:
                    vflags[ops[j, 5]] = 1
                elif ops[j, 4] >= 0:
                    s = ops[j, 4]
                    for e in range(n):
                        if record and not _rec(rec, nrec, REC_COPY, pos + e * size, size, s + e, 0):
                            return i
                        dst = row * stride + slot_off[s + e]
                        q = base + pos + e * size
                        for b in range(size):
                            out[dst + b] = buf[q + b]
                pos += n * size
            else:  # skip
                pos += ops[j, 1]
                if pos > end:
                    return i
        if cdr:
            if pos > end or end - pos > 3:
                return i
        elif pos != end:
            return i
    return -1


@dataclasses.dataclass
class Layout:
    """Where one message's walk read everything: the fixed layout every message of the same
    length and the same counts and string lengths shares (CDR alignment is relative to the
    payload, so those alone decide every position)."""

    length: int
    u32: NDArray[np.int64]  # (k, 2): payload offset of a count or string length, its value
    zero: NDArray[np.int64]  # payload offsets of string terminators (CDR)
    text: NDArray[np.int64]  # (m, 2): payload offset and length of each string's bytes
    frame: tuple[int, int]  # payload offset and length of header.frame_id, (-1, 0) if none
    copies: NDArray[np.int64]  # (c, 4): payload offset, size, slot, 1 for bool
    runs: NDArray[np.int64] | None = None  # the copies as runs of bytes (Runner._runs)


@numba.njit(cache=CACHE, nogil=True, boundscheck=False)
def _gather(
    buf: NDArray[np.uint8],
    starts: NDArray[np.int64],
    lengths: NDArray[np.int64],
    length: int,
    cdr: bool,
    u32s: NDArray[np.int64],
    zero: NDArray[np.int64],
    text: NDArray[np.int64],
    frame_off: int,
    frame0: NDArray[np.uint8],
    frame_flag: NDArray[np.int8],
    runs: NDArray[np.int64],
    stride: int,
    row0: int,
    out: NDArray[np.uint8],
    o8: NDArray[np.uint64],
) -> bool:
    """Every message of one fixed layout: check what decides the layout and copy the wanted
    values; False (nothing decided) at the first message that does not share it."""
    nf = frame0.shape[0]
    for i in range(starts.shape[0]):
        if lengths[i] != length:
            return False
        base = starts[i]
        if cdr:
            if buf[base] != 0 or buf[base + 1] != 1:
                return False
            base += 4
        for k in range(u32s.shape[0]):
            if _u32(buf, base + u32s[k, 0]) != u32s[k, 1]:
                return False
        for k in range(zero.shape[0]):
            if buf[base + zero[k]] != 0:
                return False
        for k in range(text.shape[0]):
            p = base + text[k, 0]
            for b in range(text[k, 1]):
                if buf[p + b] >= 128:
                    return False
        if frame_off >= 0 and frame_flag[0] == 0:
            p = base + frame_off
            for b in range(nf):
                if buf[p + b] != frame0[b]:
                    frame_flag[0] = 1
                    break
        row = (row0 + i) * stride
        for k in range(runs.shape[0]):
            q = base + runs[k, 0]
            d = row + runs[k, 2]
            n = runs[k, 1]
            if runs[k, 3] == 1:
                out[d] = 1 if buf[q] != 0 else 0
            elif (d | n) & 7 == 0:  # whole 8-byte words (doubles): one store each
                for w in range(n >> 3):
                    p = q + 8 * w
                    o8[(d >> 3) + w] = (
                        np.uint64(buf[p])
                        | (np.uint64(buf[p + 1]) << np.uint64(8))
                        | (np.uint64(buf[p + 2]) << np.uint64(16))
                        | (np.uint64(buf[p + 3]) << np.uint64(24))
                        | (np.uint64(buf[p + 4]) << np.uint64(32))
                        | (np.uint64(buf[p + 5]) << np.uint64(40))
                        | (np.uint64(buf[p + 6]) << np.uint64(48))
                        | (np.uint64(buf[p + 7]) << np.uint64(56))
                    )
            else:
                for b in range(n):
                    out[d + b] = buf[q + b]
    return True


@dataclasses.dataclass
class Walked:
    """What a run produced: columns (by name), stamps, frame id facts and skipped fields."""

    fields: dict[str, NDArray[Any]]
    stamp_ns: NDArray[np.int64] | None
    frame_id_varies: bool
    skipped: list[str]


class Runner:
    """Runs a program over parts of a topic (buffers in file order) into preallocated columns."""

    def __init__(self, prog: Program, n: int) -> None:
        self.prog = prog
        self.n = n
        # one row per message (each message's values written side by side: one stream of
        # writes, not one per field), every slot aligned to its size, rows to 8 bytes
        off = np.zeros(len(prog.slot_dtypes), dtype=np.int64)
        cur = 0
        for k, d in enumerate(prog.slot_dtypes):
            cur = -(-cur // d.itemsize) * d.itemsize
            off[k] = cur
            cur += d.itemsize
        self.stride = max(8, -(-cur // 8) * 8)
        self.slot_off = off
        self.out = np.empty(self.stride * n, dtype=np.uint8)
        self.vflags = np.zeros(max(prog.n_seq, 1), dtype=np.int8)
        self.frame_flag = np.zeros(1, dtype=np.int8)
        self.frame0 = (
            np.frombuffer(prog.frame0, dtype=np.uint8)
            if prog.frame0
            else np.zeros(0, dtype=np.uint8)
        )
        self.row = 0
        self.ok = True
        self.layout: Layout | None = None
        self.no_layout = 0

    def _runs(self, lay: Layout) -> NDArray[np.int64]:
        """The layout's copies as runs of bytes (payload offset, bytes, row offset, bool):
        neighbours in the message that are neighbours in the row are one run."""
        if lay.runs is None:
            rows: list[list[int]] = []
            for src, size, slot, flag in lay.copies.tolist():
                dst = int(self.slot_off[slot])
                last = rows[-1] if rows else None
                if (
                    last is not None
                    and not flag
                    and not last[3]
                    and last[0] + last[1] == src
                    and last[2] + last[1] == dst
                ):
                    last[1] += size
                else:
                    rows.append([src, size, dst, flag])
            lay.runs = np.array(rows, dtype=np.int64).reshape(-1, 4)
        return lay.runs

    def _walk(
        self,
        buf: NDArray[np.uint8],
        starts: NDArray[np.int64],
        lengths: NDArray[np.int64],
        rec: NDArray[np.int64] = _NO_RECORD,
        nrec: NDArray[np.int64] = _NO_COUNT,
    ) -> int:
        """:func:`_walk` of these messages into rows from :attr:`row` on."""
        return int(
            _walk(
                buf,
                starts,
                lengths,
                self.prog.ops,
                self.slot_off,
                self.stride,
                self.row,
                self.out,
                self.vflags,
                self.frame0,
                self.frame_flag,
                self.prog.cdr,
                self.prog.max_sequence,
                rec,
                nrec,
            )
        )

    def _trace(self, buf: NDArray[np.uint8], start: int, length: int) -> Layout | None:
        """The layout of the message at ``buf[start:]``: the one walk, recording where it
        reads (it also decodes that message into its row, and notes what any walk notes: a
        varied sequence, another frame id); None when the walk does not accept it."""
        rec = np.zeros((length + self.prog.ops.shape[0] + 8, 5), dtype=np.int64)
        nrec = np.zeros(1, dtype=np.int64)
        one = np.array([start], dtype=np.int64)
        if self._walk(buf, one, np.array([length], dtype=np.int64), rec, nrec) >= 0:
            return None
        r = rec[: int(nrec[0])]
        kind = r[:, 0]
        fr = r[kind == REC_FRAME]
        return Layout(
            length,
            np.ascontiguousarray(r[kind == REC_U32][:, 1:3]),
            np.ascontiguousarray(r[kind == REC_ZERO][:, 1]),
            np.ascontiguousarray(r[kind == REC_TEXT][:, 1:3]),
            (int(fr[0, 1]), int(fr[0, 2])) if fr.shape[0] else (-1, 0),
            np.ascontiguousarray(r[kind == REC_COPY][:, 1:5]),
        )

    def _fixed(
        self, buf: NDArray[np.uint8], starts: NDArray[np.int64], lengths: NDArray[np.int64]
    ) -> bool:
        """The part through :func:`_gather` when its messages share one layout (the usual
        case: one frame id, fixed covariance arrays); False leaves it to :func:`_walk`."""
        if self.no_layout > 2:  # layouts keep changing: the general walk alone
            return False
        s0, n0 = int(starts[0]), int(lengths[0])
        lay = self.layout
        for attempt in range(2):
            if lay is None or lay.length != n0:
                lay = self._trace(buf, s0, n0)
                if lay is None:
                    break
            fr_off, fr_n = lay.frame
            ok = _gather(
                buf,
                starts,
                lengths,
                lay.length,
                self.prog.cdr,
                lay.u32,
                lay.zero,
                lay.text,
                fr_off if fr_n == self.frame0.shape[0] else -1,
                self.frame0,
                self.frame_flag,
                self._runs(lay),
                self.stride,
                self.row,
                self.out,
                self.out.view(np.uint64),
            )
            if ok:
                self.layout = lay
                return True
            if attempt == 0 and lay is self.layout:
                lay = None  # the part's own first message may have another layout
                continue
            break
        self.no_layout += 1
        return False

    def feed(
        self, buf: NDArray[np.uint8], starts: NDArray[np.int64], lengths: NDArray[np.int64]
    ) -> bool:
        k = len(starts)
        if not self.ok or self.row + k > self.n:
            self.ok = False
            return False
        if k:
            starts = np.ascontiguousarray(starts, dtype=np.int64)
            lengths = np.ascontiguousarray(lengths, dtype=np.int64)
            if not self._fixed(buf, starts, lengths) and self._walk(buf, starts, lengths) >= 0:
                self.ok = False
                return False
        self.row += k
        return True

    def result(self) -> Walked | None:
        if not self.ok or self.row != self.n:
            return None
        n = self.n
        rows = self.out.reshape(n, self.stride)
        cols: list[NDArray[Any]] = []
        for s, dtype in enumerate(self.prog.slot_dtypes):
            o = int(self.slot_off[s])
            cols.append(rows[:, o : o + dtype.itemsize].view(dtype)[:, 0])
        stamp = None
        if self.prog.has_header:
            stamp = cols[SLOT_SEC].astype(np.int64) * 1_000_000_000 + cols[SLOT_NSEC].astype(
                np.int64
            )
        varied = self.vflags.astype(bool)
        fields = {
            name: cols[slot] for name, slot, seq in self.prog.columns if seq < 0 or not varied[seq]
        }
        skipped = [name for name, seq in self.prog.skipped if seq < 0 or varied[seq]]
        return Walked(fields, stamp, bool(self.frame_flag[0]), skipped)


def run_program(
    prog: Program,
    parts: Sequence[tuple[NDArray[np.uint8], NDArray[np.int64], NDArray[np.int64]]],
    n: int,
) -> Walked | None:
    """Run ``prog`` over ``(buffer, starts, lengths)`` parts holding ``n`` messages."""
    r = Runner(prog, n)
    for buf, starts, lengths in parts:
        if not r.feed(buf, starts, lengths):
            return None
    return r.result()
