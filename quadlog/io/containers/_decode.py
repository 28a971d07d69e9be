"""Decoding of serialised ROS messages (ROS 2 CDR, ROS 1, JSON) into flat numeric columns.

The ROS container readers (:mod:`quadlog.io.containers.mcap`, ``bag``, ``rosbag2``) hand
over the raw payloads of one topic as :class:`RawMessages`; :func:`decode` turns them into
a :class:`Decoded`: one array per numeric leaf field, named by its dotted path
(``pose.position.x``, ``orientation_covariance[4]``, ``points[0].transforms[0].translation.x``),
plus the header stamps and frame id.

Flattening rules (the general decoder, rosbags' deserialisers underneath):

- ints, floats and bools become columns of their own dtype (``byte``/``char`` as ``uint8``);
  strings are skipped, except ``header.frame_id`` which becomes :attr:`Decoded.frame_id`;
- a top-level ``header`` of type ``std_msgs/msg/Header`` gives the stamps
  (``sec * 1e9 + nanosec``, ROS 1 ``secs``/``nsecs`` alike) and is not repeated as columns;
- fixed-length arrays become ``name[i]``; variable-length sequences (of numbers or messages)
  too when every message has the first message's length, else the field is skipped and named
  in :attr:`Decoded.skipped`; arrays longer than :data:`MAX_ARRAY` elements are skipped.

The fast path (:func:`decode_fast`) covers every stamped message whose body after the header
(and any strings right after it, like ``child_frame_id``) is only ``float64`` scalars and
fixed arrays: ``geometry_msgs`` PoseStamped, TwistStamped, Vector3Stamped, WrenchStamped,
PointStamped, AccelStamped, ``nav_msgs/Odometry``, ``sensor_msgs/Imu`` and the like, in CDR
and ROS 1. Header and strings are the only variable-length parts of such a message, and the
float block is the fixed-size end of it, so every field is read for all messages at once with
numpy: the string lengths give each message's float-block offset (CDR aligns it to 8 bytes
from the start of the payload, after the 4-byte encapsulation header; ROS 1 packs it), and the
float blocks are gathered as rows of one ``(n, 8 k)`` byte array viewed as ``float64``. Any
layout check that fails, and any difference from the general decoder on the first, middle and
last message, sends the topic through the general decoder instead.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import re
from collections.abc import Callable, Iterator, Sequence
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.lib.stride_tricks import as_strided, sliding_window_view
from numpy.typing import NDArray

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

    from quadlog.io.containers._rosfast import Program, Walked

__all__ = [
    "MAX_ARRAY",
    "DecodeError",
    "Decoded",
    "Kind",
    "RawMessages",
    "StreamDecoder",
    "TypeLibrary",
    "copy_rows",
    "decode",
    "decode_fast",
    "decode_general",
    "decode_json",
    "gather",
    "normalize_msgtype",
    "same",
    "select_fields",
]

Kind = Literal["cdr", "ros1"]

#: Arrays (numeric or of messages) longer than this are not flattened (an image is not a signal).
MAX_ARRAY = 256

NS_PER_S = 1_000_000_000
HEADER_TYPE = "std_msgs/msg/Header"
TIME_TYPE = "builtin_interfaces/msg/Time"
_SEPARATOR = "=" * 80 + "\n"

# rosbags' parse-tree node types (rosbags.interfaces.Nodetype, an IntEnum).
_BASE, _NAME, _ARRAY, _SEQUENCE = 1, 2, 3, 4

_NUMERIC: dict[str, type[np.generic]] = {
    "bool": np.bool_,
    "byte": np.uint8,
    "char": np.uint8,
    "int8": np.int8,
    "uint8": np.uint8,
    "int16": np.int16,
    "uint16": np.uint16,
    "int32": np.int32,
    "uint32": np.uint32,
    "int64": np.int64,
    "uint64": np.uint64,
    "float32": np.float32,
    "float64": np.float64,
}


class DecodeError(Exception):
    """A topic cannot be decoded; ``str()`` is a short plain reason."""


def normalize_msgtype(name: str) -> str:
    """``pkg/Type`` -> ``pkg/msg/Type``; names that already have a kind part are kept."""
    parts = [p for p in name.strip().split("/") if p]
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return "/".join(parts) if parts else name


# -- raw messages -----------------------------------------------------------------------------
@dataclasses.dataclass
class RawMessages:
    """The serialised payloads of one topic, in file order.

    Payloads live in one or more byte buffers (``uint8`` arrays, e.g. decompressed MCAP
    chunks); message ``i`` of part ``j`` is ``buffers[j][starts[j][i] : starts[j][i] +
    lengths[j][i]]``.
    """

    buffers: list[NDArray[np.uint8]] = dataclasses.field(default_factory=list)
    starts: list[NDArray[np.int64]] = dataclasses.field(default_factory=list)
    lengths: list[NDArray[np.int64]] = dataclasses.field(default_factory=list)
    log_times: list[NDArray[np.int64]] = dataclasses.field(default_factory=list)

    @classmethod
    def from_payloads(cls, payloads: Sequence[bytes], log_times: Sequence[int]) -> RawMessages:
        raw = cls()
        raw.add_payloads(payloads, log_times)
        return raw

    def add_payloads(self, payloads: Sequence[bytes], log_times: Sequence[int]) -> None:
        """Append messages given as separate byte strings (joined into one buffer)."""
        if not payloads:
            return
        lengths = np.fromiter((len(p) for p in payloads), dtype=np.int64, count=len(payloads))
        starts = np.zeros(len(payloads), dtype=np.int64)
        np.cumsum(lengths[:-1], out=starts[1:])
        self.add(
            np.frombuffer(b"".join(payloads), dtype=np.uint8),
            starts,
            lengths,
            np.asarray(log_times, dtype=np.int64),
        )

    def add(
        self,
        buffer: NDArray[np.uint8],
        starts: NDArray[np.int64],
        lengths: NDArray[np.int64],
        log_times: NDArray[np.int64],
    ) -> None:
        if len(starts):
            self.buffers.append(buffer)
            self.starts.append(starts)
            self.lengths.append(lengths)
            self.log_times.append(log_times)

    def extend(self, other: RawMessages) -> None:
        self.buffers += other.buffers
        self.starts += other.starts
        self.lengths += other.lengths
        self.log_times += other.log_times

    def __len__(self) -> int:
        return sum(len(s) for s in self.starts)

    def log_time_ns(self) -> NDArray[np.int64]:
        if not self.log_times:
            return np.zeros(0, dtype=np.int64)
        return np.concatenate(self.log_times).astype(np.int64, copy=False)

    def payloads(self) -> Iterator[memoryview]:
        """Each message's bytes (views into the buffers)."""
        for buf, starts, lengths in zip(self.buffers, self.starts, self.lengths, strict=True):
            mv = buf.data
            for s, n in zip(starts.tolist(), lengths.tolist(), strict=True):
                yield mv[s : s + n]

    def pick(self, indices: Sequence[int]) -> list[memoryview]:
        """The payloads of the messages at the given (global, sorted) indices."""
        out: list[memoryview] = []
        offset = 0
        want = list(indices)
        k = 0
        for buf, starts, lengths in zip(self.buffers, self.starts, self.lengths, strict=True):
            n = len(starts)
            mv = buf.data
            while k < len(want) and want[k] < offset + n:
                i = want[k] - offset
                out.append(mv[int(starts[i]) : int(starts[i]) + int(lengths[i])])
                k += 1
            offset += n
        return out

    def map_payloads(self, fn: Callable[[memoryview], bytes]) -> RawMessages:
        """A copy with every payload replaced by ``fn(payload)`` (e.g. decompressed)."""
        out = RawMessages()
        out.add_payloads([fn(p) for p in self.payloads()], self.log_time_ns().tolist())
        return out


@dataclasses.dataclass
class Decoded:
    """Numeric columns of one topic, header stamps (None: no header) and frame id."""

    fields: dict[str, NDArray[Any]]
    stamp_ns: NDArray[np.int64] | None
    frame_id: str = ""
    frame_id_varies: bool = False
    skipped: list[str] = dataclasses.field(default_factory=list)
    fast: bool = False


# -- type library -----------------------------------------------------------------------------
_SERVICE_EVENT_INFO = """\
uint8 REQUEST_SENT = 0
uint8 REQUEST_RECEIVED = 1
uint8 RESPONSE_SENT = 2
uint8 RESPONSE_RECEIVED = 3
uint8 event_type
builtin_interfaces/msg/Time stamp
char[16] client_gid
int64 sequence_number
"""


def _service_event_text(msgtype: str, text: str) -> str | None:
    """An ``X_Event`` message definition for a service whose schema is the ``.srv`` text.

    rosbag2 records service events with the service definition (request ``---`` response)
    as schema; the event message itself is ``info``, ``request[<=1]``, ``response[<=1]``.
    """
    m = re.fullmatch(r"([a-z][a-z0-9_]*)/srv/([A-Za-z][A-Za-z0-9_]*)_Event", msgtype)
    parts = re.split(r"^---[ \t]*$", text, flags=re.MULTILINE)
    if m is None or len(parts) != 2:
        return None
    pkg, name = m.groups()
    request, response = parts
    return (
        "service_msgs/msg/ServiceEventInfo info\n"
        f"{pkg}/srv/{name}_Request[<=1] request\n"
        f"{pkg}/srv/{name}_Response[<=1] response\n"
        f"{_SEPARATOR}MSG: service_msgs/msg/ServiceEventInfo\n{_SERVICE_EVENT_INFO}"
        f"{_SEPARATOR}MSG: {pkg}/srv/{name}_Request\n{request.strip()}\n"
        f"{_SEPARATOR}MSG: {pkg}/srv/{name}_Response\n{response.strip()}\n"
    )


@functools.cache
def _default_store(ros1: bool) -> Typestore:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.LATEST)


def _referenced(typs: dict[str, Any]) -> set[str]:
    out: set[str] = set()
    for _, fields in typs.values():
        for _, desc in fields:
            node, detail = desc
            if node == _NAME:
                out.add(detail)
            elif node in (_ARRAY, _SEQUENCE) and detail[0][0] == _NAME:
                out.add(detail[0][1])
    return out


@dataclasses.dataclass(frozen=True)
class _Resolved:
    store: Typestore
    root: str  # the type name inside the store (may differ from the schema's own name)


class TypeLibrary:
    """Typestores built from the files' own message definitions, cached per definition.

    Each distinct definition gets its own rosbags typestore (two schemas may define the same
    type name differently); types a definition refers to but does not contain are taken from
    rosbags' bundled store (ROS 1 Noetic or the latest ROS 2). Without any definition the
    bundled store is used as it is. Building a typestore and its generated (de)serialisers
    costs ~20 ms per type, so one library is shared by all reads of a process.
    """

    def __init__(self, max_entries: int = 512) -> None:
        self._cache: dict[tuple[str, str, str, bool], _Resolved | DecodeError] = {}
        self._max = max_entries

    def resolve(self, msgtype: str, schema_encoding: str, text: str, ros1: bool) -> _Resolved:
        key = (msgtype, schema_encoding, text, ros1)
        if key not in self._cache:
            if len(self._cache) >= self._max:
                self._cache.clear()
            try:
                self._cache[key] = self._build(msgtype, schema_encoding, text, ros1)
            except DecodeError as err:
                self._cache[key] = err
        found = self._cache[key]
        if isinstance(found, DecodeError):
            raise found
        return found

    def _build(self, msgtype: str, schema_encoding: str, text: str, ros1: bool) -> _Resolved:
        from rosbags.typesys import (
            Stores,
            TypesysError,
            get_types_from_idl,
            get_types_from_msg,
            get_typestore,
        )

        default = _default_store(ros1)
        if not text.strip() and schema_encoding in ("", "none"):
            if msgtype not in default.fielddefs:
                msg = "no message definition in the file and not a standard type"
                raise DecodeError(msg)
            return _Resolved(default, msgtype)
        typs: dict[str, Any]
        try:
            if schema_encoding in ("ros2msg", "ros1msg", "msg"):
                try:
                    typs = dict(get_types_from_msg(text, msgtype))
                except TypesysError:
                    event = _service_event_text(msgtype, text)
                    if event is None:
                        raise
                    typs = dict(get_types_from_msg(event, msgtype))
            elif schema_encoding in ("ros2idl", "omgidl", "idl"):
                typs = {}
                if text.startswith(f"{_SEPARATOR}IDL: "):
                    for part in text.split(_SEPARATOR)[1:]:
                        typs.update(get_types_from_idl(part.split("\n", 1)[1]))
                else:
                    typs.update(get_types_from_idl(text))
            else:
                msg = f"unsupported schema encoding {schema_encoding!r}"
                raise DecodeError(msg)
        except TypesysError as err:
            first = str(err).strip().splitlines()[0] if str(err).strip() else "parse error"
            msg = f"message definition could not be parsed ({first})"
            raise DecodeError(msg) from err
        if not typs:
            msg = "message definition defines no type"
            raise DecodeError(msg)
        root = msgtype if msgtype in typs else next(iter(typs))
        store = get_typestore(Stores.EMPTY)
        missing = _referenced(typs) - typs.keys() - store.fielddefs.keys()
        while missing:
            name = missing.pop()
            if name not in default.fielddefs:
                msg = f"message definition refers to an undefined type {name!r}"
                raise DecodeError(msg)
            typs[name] = default.fielddefs[name]
            missing |= _referenced({name: typs[name]}) - typs.keys() - store.fielddefs.keys()
        try:
            store.register(typs)
        except TypesysError as err:
            msg = f"message definition conflicts with a builtin type ({err})"
            raise DecodeError(msg) from err
        return _Resolved(store, root)


# -- general decoder --------------------------------------------------------------------------
def _attr(name: str) -> str:
    import keyword

    return f"{name}_" if keyword.iskeyword(name) else name


def _column(values: list[object], dtype: type[np.generic]) -> NDArray[np.generic]:
    try:
        return np.array(values, dtype=dtype)
    except (OverflowError, ValueError, TypeError):
        return np.array(values)


def _flatten(
    store: Typestore,
    fields: Sequence[tuple[str, Any]],
    objs: list[object],
    prefix: str,
    out: dict[str, NDArray[np.generic]],
    skipped: list[str],
) -> None:
    """Column-wise flattening of ``objs`` (messages with ``fields``) into ``out``."""
    for fname, desc in fields:
        attr = _attr(fname)
        vals = [getattr(o, attr) for o in objs]
        name = prefix + fname
        node, detail = desc
        if node == _BASE:
            dtype = _NUMERIC.get(detail[0])
            if dtype is not None:
                out[name] = _column(vals, dtype)
        elif node == _NAME:
            _flatten(store, store.fielddefs[detail][1], vals, f"{name}.", out, skipped)
        elif node in (_ARRAY, _SEQUENCE):
            inner, _size = detail
            if not vals:
                continue
            k = len(vals[0])
            if any(len(v) != k for v in vals):
                skipped.append(name)
                continue
            if k > MAX_ARRAY:
                skipped.append(name)
                continue
            if inner[0] == _BASE:
                dtype = _NUMERIC.get(inner[1][0])
                if dtype is None or k == 0:
                    continue
                first = vals[0]
                own = first.dtype if isinstance(first, np.ndarray) else dtype
                try:
                    mat = np.array([np.asarray(v) for v in vals], dtype=own)
                except (OverflowError, ValueError, TypeError):
                    mat = np.array([np.asarray(v) for v in vals])
                for i in range(k):
                    out[f"{name}[{i}]"] = np.ascontiguousarray(mat[:, i])
            elif inner[0] == _NAME:
                for i in range(k):
                    elems = [v[i] for v in vals]
                    sub = store.fielddefs[inner[1]][1]
                    _flatten(store, sub, elems, f"{name}[{i}].", out, skipped)


def _has_header(store: Typestore, typename: str) -> bool:
    fields = store.fielddefs[typename][1]
    return any(f == "header" and d == (_NAME, HEADER_TYPE) for f, d in fields)


def _to_ns(sec: Sequence[int], nsec: Sequence[int]) -> NDArray[np.int64]:
    return np.array(sec, dtype=np.int64) * NS_PER_S + np.array(nsec, dtype=np.int64)


def decode_general(
    resolved: _Resolved, kind: Kind, payloads: Sequence[bytes | memoryview]
) -> Decoded:
    """Deserialise every message with rosbags and flatten the numeric fields."""
    from rosbags.serde import SerdeError

    store, root = resolved.store, resolved.root
    deser = store.deserialize_cdr if kind == "cdr" else store.deserialize_ros1
    try:
        msgs = [deser(p, root) for p in payloads]
    except (SerdeError, KeyError, ValueError, IndexError, TypeError) as err:
        text = str(err).strip().splitlines()
        msg = f"messages could not be deserialised ({text[0] if text else type(err).__name__})"
        raise DecodeError(msg) from err
    return _flatten_messages(store, root, msgs)


def _flatten_messages(store: Typestore, root: str, msgs: list[Any]) -> Decoded:
    fields: dict[str, NDArray[Any]] = {}
    skipped: list[str] = []
    stamp: NDArray[np.int64] | None = None
    frame_id = ""
    varies = False
    if _has_header(store, root):
        headers = [m.header for m in msgs]
        stamp = _to_ns([h.stamp.sec for h in headers], [h.stamp.nanosec for h in headers])
        if headers:
            frame_id = str(headers[0].frame_id)
            varies = any(h.frame_id != frame_id for h in headers)
    body = [
        (f, d) for f, d in store.fielddefs[root][1] if (f, d) != ("header", (_NAME, HEADER_TYPE))
    ]
    _flatten(store, body, msgs, "", fields, skipped)
    return Decoded(fields, stamp, frame_id, varies, skipped)


# -- fast path --------------------------------------------------------------------------------
def gather(arr: NDArray[np.uint8], offsets: NDArray[np.int64], width: int) -> NDArray[np.uint8]:
    """Rows ``arr[o : o + width]`` for every offset (offsets must be in bounds).

    Equally spaced offsets (fixed-size messages, also when interleaved with other fixed-size
    channels in an MCAP chunk) give a strided view without copying; others a gathered copy.
    """
    k = len(offsets)
    if k > 1 and arr.strides == (1,):
        start, step = int(offsets[0]), int(offsets[1] - offsets[0])
        if (
            step > 0
            and start >= 0
            and start + (k - 1) * step + width <= len(arr)
            and (k == 2 or bool(np.all(np.diff(offsets) == step)))
        ):
            view: NDArray[np.uint8] = as_strided(
                arr[start:], shape=(k, width), strides=(step, 1), writeable=False
            )
            return view
    rows: NDArray[np.uint8] = sliding_window_view(arr, width)[offsets]
    return rows


def copy_rows(
    out: NDArray[np.uint8], arr: NDArray[np.uint8], offsets: NDArray[np.int64], width: int
) -> None:
    """``out[i] = arr[offsets[i] : offsets[i] + width]`` (offsets checked to be in bounds)."""
    np.copyto(out, gather(arr, offsets, width))


def same(a: Decoded, b: Decoded) -> bool:
    """Bitwise equality of two decodings (field names and order, dtypes, values, stamps)."""
    if list(a.fields) != list(b.fields) or a.frame_id != b.frame_id:
        return False
    sa = None if a.stamp_ns is None else a.stamp_ns.tolist()
    sb = None if b.stamp_ns is None else b.stamp_ns.tolist()
    if sa != sb:
        return False
    return all(
        x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
        for x, y in ((a.fields[k], b.fields[k]) for k in a.fields)
    )


def _wanted(fields: Sequence[str] | None) -> Callable[[str], bool]:
    if fields is None:
        return lambda _name: True
    prefixes = tuple(fields)
    return lambda name: name.startswith(prefixes)


def select_fields(d: Decoded, fields: Sequence[str] | None) -> Decoded:
    """``d`` with only the fields whose names start with one of ``fields`` (None: all)."""
    if fields is None:
        return d
    want = _wanted(fields)
    kept = {k: v for k, v in d.fields.items() if want(k)}
    return dataclasses.replace(d, fields=kept)


def _sample(d: Decoded, idx: Sequence[int]) -> Decoded:
    sel = np.asarray(idx, dtype=np.int64)
    stamp = None if d.stamp_ns is None else d.stamp_ns[sel]
    fields = {k: np.ascontiguousarray(v[sel]) for k, v in d.fields.items()}
    return Decoded(fields, stamp, d.frame_id, skipped=list(d.skipped))


def _agrees(got: Decoded, ref: Decoded) -> bool:
    """The fast decoding matches the general one on the sampled messages.

    Fields the fast path left out because their length varies in other messages (named in
    ``got.skipped``) may be in ``ref``; everything else must be the same, bitwise.
    """
    extra = [k for k in ref.fields if k not in got.fields]
    if any(not any(k.startswith(f"{s}[") for s in got.skipped) for k in extra):
        return False
    trimmed = dataclasses.replace(
        ref, fields={k: v for k, v in ref.fields.items() if k in got.fields}
    )
    return same(got, trimmed)


def decode_fast(
    resolved: _Resolved, kind: Kind, raw: RawMessages, fields: Sequence[str] | None = None
) -> Decoded | None:
    """Compiled decoding (:mod:`quadlog.io.containers._rosfast`); None when it cannot be used.

    The program is unrolled from the first message; the first, middle and last messages are
    also decoded by rosbags, and any difference sends the topic to the general decoder.
    """
    from rosbags.serde import SerdeError

    from quadlog.io.containers import _rosfast

    n = len(raw)
    if not n:
        return None
    store, root = resolved.store, resolved.root
    deser = store.deserialize_cdr if kind == "cdr" else store.deserialize_ros1
    idx = sorted({0, n // 2, n - 1})
    try:
        objs = [deser(p, root) for p in raw.pick(idx)]
    except (SerdeError, KeyError, ValueError, IndexError, TypeError):
        return None
    prog = _rosfast.build_program(
        store, root, kind == "cdr", objs[0], _wanted(fields), _NUMERIC, MAX_ARRAY
    )
    if prog is None:
        return None
    parts = zip(raw.buffers, raw.starts, raw.lengths, strict=True)
    return _checked(resolved, prog, _rosfast.run_program(prog, list(parts), n), idx, objs, fields)


def _checked(
    resolved: _Resolved,
    prog: Program,
    walked: Walked | None,
    idx: Sequence[int],
    objs: list[object],
    fields: Sequence[str] | None,
) -> Decoded | None:
    """The compiled result when it matches rosbags on the sampled messages, else None."""
    if walked is None:
        return None
    got = Decoded(
        walked.fields,
        walked.stamp_ns,
        prog.frame0.decode("ascii"),
        walked.frame_id_varies,
        walked.skipped,
        fast=True,
    )
    ref = select_fields(_flatten_messages(resolved.store, resolved.root, objs), fields)
    return got if _agrees(_sample(got, idx), ref) else None


class StreamDecoder:
    """The compiled decoding of one connection, fed part by part as a reader produces them.

    A reader that knows a connection's message count ``n`` up front (an indexed MCAP) feeds
    each decompressed chunk's messages and drops the chunk: the payloads are never all held
    at once. The result is exactly :func:`decode_fast`'s on the same messages (the program
    from the first message, the check against rosbags on messages ``0``, ``n // 2`` and
    ``n - 1``). :meth:`feed` returns False once the compiled walk cannot be used; when that
    happens after messages were fed (:attr:`fed` > 0), they must be read again.
    """

    def __init__(
        self, resolved: _Resolved, kind: Kind, n: int, fields: Sequence[str] | None
    ) -> None:
        self.resolved = resolved
        self.kind: Kind = kind
        self.n = n
        self.fields = fields
        self.idx = sorted({0, n // 2, n - 1})
        self.samples: dict[int, bytes] = {}
        self.log_times: list[NDArray[np.int64]] = []
        self.fed = 0
        self.failed = n <= 0
        self.prog: Any = None
        self.runner: Any = None

    def _deser(self, payload: bytes) -> object:
        store = self.resolved.store
        deser = store.deserialize_cdr if self.kind == "cdr" else store.deserialize_ros1
        return deser(payload, self.resolved.root)

    def feed(
        self,
        buf: NDArray[np.uint8],
        starts: NDArray[np.int64],
        lengths: NDArray[np.int64],
        log_times: NDArray[np.int64],
    ) -> bool:
        from rosbags.serde import SerdeError

        from quadlog.io.containers import _rosfast

        k = len(starts)
        if self.failed or self.fed + k > self.n:
            self.failed = True
            return False
        for g in self.idx:
            if self.fed <= g < self.fed + k:
                s = int(starts[g - self.fed])
                self.samples[g] = buf[s : s + int(lengths[g - self.fed])].tobytes()
        if self.runner is None and k:
            try:
                first = self._deser(self.samples[0])
            except (SerdeError, KeyError, ValueError, IndexError, TypeError):
                self.failed = True
                return False
            self.prog = _rosfast.build_program(
                self.resolved.store,
                self.resolved.root,
                self.kind == "cdr",
                first,
                _wanted(self.fields),
                _NUMERIC,
                MAX_ARRAY,
            )
            if self.prog is None:
                self.failed = True
                return False
            self.runner = _rosfast.Runner(self.prog, self.n)
        if k and not self.runner.feed(buf, starts, lengths):
            self.failed = True
            return False
        self.log_times.append(log_times)
        self.fed += k
        return True

    def result(self) -> tuple[Decoded, NDArray[np.int64]] | None:
        """The decoded connection and its log times; None when it must be decoded otherwise."""
        from rosbags.serde import SerdeError

        if self.failed or self.fed != self.n or self.runner is None:
            return None
        try:
            objs = [self._deser(self.samples[g]) for g in self.idx]
        except (SerdeError, KeyError, ValueError, IndexError, TypeError):
            return None
        got = _checked(self.resolved, self.prog, self.runner.result(), self.idx, objs, self.fields)
        if got is None:
            return None
        return got, np.concatenate(self.log_times).astype(np.int64, copy=False)


def decode(
    resolved: _Resolved,
    kind: Kind,
    raw: RawMessages,
    fast: bool = True,
    fields: Sequence[str] | None = None,
) -> Decoded:
    """Decode a topic: compiled fast path when it checks out, else the general decoder.

    ``fields``: prefixes of the field names wanted (None: all); others are not decoded.
    """
    if fast and len(raw):
        got = decode_fast(resolved, kind, raw, fields)
        if got is not None:
            return got
    return select_fields(decode_general(resolved, kind, list(raw.payloads())), fields)


# -- JSON -------------------------------------------------------------------------------------
_MISSING = object()


def _json_scalars(
    vals: list[Any], name: str, out: dict[str, NDArray[np.generic]], skipped: list[str]
) -> None:
    """A column from JSON scalars: all bools, or all numbers (int64 if all ints)."""
    first = vals[0]
    if isinstance(first, bool):
        if all(isinstance(v, bool) for v in vals):
            out[name] = np.array(vals, dtype=np.bool_)
        else:
            skipped.append(name)
    elif isinstance(first, int | float):
        if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in vals):
            skipped.append(name)
        elif all(isinstance(v, int) for v in vals):
            out[name] = _column(vals, np.int64)
        else:
            out[name] = np.array([float(v) for v in vals], dtype=np.float64)


def _json_dotted(
    vals: list[Any], prefix: str, out: dict[str, NDArray[np.generic]], sk: list[str]
) -> None:
    first = vals[0]
    if isinstance(first, dict):
        for key in first:
            sub = [v.get(key, _MISSING) if isinstance(v, dict) else _MISSING for v in vals]
            path = f"{prefix}.{key}" if prefix else key
            if any(s is _MISSING for s in sub):
                sk.append(path)
                continue
            _json_dotted(sub, path, out, sk)
    elif isinstance(first, list):
        k = len(first)
        if any(not isinstance(v, list) or len(v) != k for v in vals) or k > MAX_ARRAY:
            sk.append(prefix)
            return
        for i in range(k):
            _json_dotted([v[i] for v in vals], f"{prefix}[{i}]", out, sk)
    else:
        _json_scalars(vals, prefix, out, sk)


def _json_stamp(header: object) -> int | None:
    if not isinstance(header, dict) or not isinstance(header.get("stamp"), dict):
        return None
    stamp = header["stamp"]
    sec = stamp.get("sec", stamp.get("secs"))
    nsec = stamp.get("nanosec", stamp.get("nsecs", stamp.get("nsec")))
    if not isinstance(sec, int) or not isinstance(nsec, int):
        return None
    return sec * NS_PER_S + nsec


def decode_json(raw: RawMessages) -> Decoded:
    """Decode JSON-encoded messages (one JSON object per message)."""
    try:
        objs = [json.loads(bytes(p)) for p in raw.payloads()]
    except (ValueError, UnicodeDecodeError) as err:
        msg = f"a message is not valid JSON ({err})"
        raise DecodeError(msg) from err
    if objs and not all(isinstance(o, dict) for o in objs):
        msg = "messages are not JSON objects"
        raise DecodeError(msg)
    fields: dict[str, NDArray[Any]] = {}
    skipped: list[str] = []
    stamp: NDArray[np.int64] | None = None
    frame_id = ""
    varies = False
    if objs:
        stamps = [_json_stamp(o.get("header")) for o in objs]
        if all(s is not None for s in stamps):
            stamp = np.array(stamps, dtype=np.int64)
            frames = [o["header"].get("frame_id", "") for o in objs]
            frame_id = str(frames[0])
            varies = any(f != frames[0] for f in frames)
            body = [{k: v for k, v in o.items() if k != "header"} for o in objs]
        else:
            body = objs
        _json_dotted(body, "", fields, skipped)
    return Decoded(fields, stamp, frame_id, varies, skipped)
