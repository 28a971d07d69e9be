"""PX4 ULog files into :class:`~quadlog.io.raw.RawLog` (:func:`scan_ulog`, :func:`read_ulog`).

Files are parsed with pyulog. Every (topic, multi_id) becomes one :class:`~quadlog.io.raw.Series`
keyed ``name`` for instance 0 and ``name_1``, ``name_2``, ... otherwise, message type
``px4/<name>``, encoding ``"ulog"``. Fields keep pyulog's flattened names (``x``, ``q[0]``,
``esc[2].esc_rpm``) and dtypes (the arrays are pyulog's own, not copied); pyulog's ``_padding``
bytes are dropped. ``stamp_ns = log_time_ns = timestamp (us) * 1000`` as int64 (a ULog has one
clock, microseconds since boot), ``stamp_source = "ulog_timestamp"``. Topic counts are the number
of samples in the file (a ULog has no index: the whole file is parsed to count them).

``start_ns`` / ``end_ns`` are the file header's start timestamp and pyulog's last data timestamp.
Not the smallest data timestamp: PX4 logs latched topics with the time they were last
published, which may be long before logging started (``0`` in one of the test logs).

Failure modes. Missing, empty, not a ULog (the first 7 bytes are not ``ULog\\x01\\x12\\x35``)
and anything pyulog raises on become :class:`LogReadError` (one line, naming the file).
A *truncated* file (the last message runs past the end of the file, e.g. a log cut by a power
loss or a partial copy) is read up to the cut: pyulog keeps the complete messages before it
without saying anything, so this reader walks the message framing itself, and returns the
:class:`RawLog` with ``metadata["truncated"] = True`` and a warning that says so. A cut before
the first data message is a LogReadError. Files in which pyulog found corrupt messages (and
skipped them) are returned with ``metadata["file_corruption"] = True`` and a warning.
pyulog prints its diagnostics on stdout; they are captured and become warnings (stdout must stay
clean for ``--json``).

PX4 profile
-----------

The PX4 profile (:mod:`quadlog.io.profiles.px4`) turns the raw topics into FlightLog columns.
"""

from __future__ import annotations

import contextlib
import io
import mmap
import os
import struct
from collections.abc import Callable, Collection
from pathlib import Path
from typing import Any

import numpy as np
from pyulog import ULog
from pyulog.exceptions import ULogException

from quadlog.io.errors import LogReadError, check_input_file
from quadlog.io.raw import RawLog, Series, TopicInfo

__all__ = ["ULOG_MAGIC", "read_ulog", "scan_ulog"]

ULOG_MAGIC = b"ULog\x01\x12\x35"
"""The first 7 bytes of every ULog file (the 8th is the file version, the next 8 the start time)."""

_HEADER_SIZE = 16
_MSG_DATA = ord("D")


def scan_ulog(path: str | os.PathLike[str]) -> RawLog:
    """Topics (with their sample counts), metadata and warnings of a ULog; no series decoded.

    Raises
    ------
    LogReadError
        Missing, empty, not a ULog, unreadable by pyulog, or cut before its first data message.
    """
    return _read(path, wanted=lambda _key, _name: False, requested=())


def read_ulog(
    path: str | os.PathLike[str],
    topics: Collection[str] | None = None,
    *,
    candidates: bool = False,
) -> RawLog:
    """Read a ULog: every topic listed with its count, and series for ``topics`` (all if None).

    ``topics`` holds topic names (``"vehicle_attitude"``: every instance) or series keys
    (``"actuator_outputs_1"``: that instance only). Names not in the file are reported in
    ``warnings``, unless they are ``candidates`` (a profile's topics, any of which a log may
    lack). The file is opened read-only and never modified.

    Raises
    ------
    LogReadError
        Missing, empty, not a ULog, unreadable by pyulog, or cut before its first data message.
    """
    if topics is None:
        return _read(path, wanted=lambda _key, _name: True, requested=())
    names = {topics} if isinstance(topics, str) else set(topics)
    # a profile's candidate topics may be absent (a log without ESCs has no esc_status): that
    # is no warning; topics a user asked for by name are
    return _read(
        path,
        wanted=lambda key, name: key in names or name in names,
        requested=() if candidates else names,
    )


def _series_key(name: str, multi_id: int) -> str:
    return name if multi_id == 0 else f"{name}_{multi_id}"


def _is_padding(field: str) -> bool:
    return any(part.startswith("_padding") for part in field.split("."))


def _plain(value: object) -> object:
    """JSON-friendly python scalars (pyulog mostly returns them already; numpy ones slip in)."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, bytes):
        return value.decode("utf-8", errors="replace")
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def _walk_framing(path: Path) -> tuple[int, int]:
    """Follow the ULog message framing from the header; return (end of last message, size).

    ``end > size`` means the last message is cut off (the file is truncated). With corrupt
    content the walk may go astray; its result is then only used together with pyulog's flag.
    """
    with path.open("rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        if size <= _HEADER_SIZE:
            return _HEADER_SIZE, size
        with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as buf:
            unpack = struct.Struct("<HB").unpack_from
            pos = _HEADER_SIZE
            while pos + 3 <= size:
                msg_size, _ = unpack(buf, pos)
                pos += 3 + msg_size
            if pos < size:  # 1 or 2 stray bytes: a header cut in half
                pos = size + 1
    return pos, size


_DEFINITION_TYPES = frozenset(b"BIMFPQ")  # flag bits, info, info multiple, format, parameters
_BASIC_TYPES = frozenset(
    {"int8_t", "uint8_t", "int16_t", "uint16_t", "int32_t", "uint32_t", "int64_t", "uint64_t"}
    | {"float", "double", "bool", "char"}
)
#: The most fields one ULog message type may flatten to (nested struct arrays multiply:
#: 65535 x 65535 in a 164-byte file made pyulog grow past 3 GB). PX4's largest topics have a
#: few hundred.
MAX_ULOG_FIELDS = 100_000
_MAX_NESTING = 32
_DATA_TYPES = frozenset(b"ALC")  # the first of these ends the definitions section


def _format_fields(body: bytes) -> tuple[str, list[tuple[str, int]]]:
    """(name, [(type, count)]) of a format message's text, as pyulog splits it."""
    text = body.decode("ascii", "replace").rstrip("\0")
    name, _, spec = text.partition(":")
    fields: list[tuple[str, int]] = []
    for part in spec.split(";"):
        if not part:
            continue
        typ = part.split(" ")[0]
        count = 1
        if "[" in typ:
            head, _, rest = typ.partition("[")
            try:
                count = max(int(rest.partition("]")[0]), 1)
            except ValueError:
                count = 1  # pyulog refuses it itself
            typ = head
        fields.append((typ, count))
    return name, fields


def _check_formats(formats: dict[str, list[tuple[str, int]]], source: str) -> None:
    """Refuse a message type that contains itself or flattens to more than
    :data:`MAX_ULOG_FIELDS` fields, before pyulog expands it."""
    sizes: dict[str, int] = {}

    def fields_of(name: str, chain: tuple[str, ...]) -> int:
        if name in sizes:
            return sizes[name]
        if name in chain:
            loop = " -> ".join((*chain[chain.index(name) :], name))
            raise LogReadError(
                source, f"not a readable ULog: message type {name!r} contains itself ({loop})"
            )
        if len(chain) > _MAX_NESTING:
            raise LogReadError(
                source, f"ULog message type {chain[0]!r} nests deeper than {_MAX_NESTING} types"
            )
        total = 0
        for typ, count in formats.get(name, ()):
            inner = (
                1 if typ in _BASIC_TYPES or typ not in formats else fields_of(typ, (*chain, name))
            )
            total += count * inner
            if total > MAX_ULOG_FIELDS:
                raise LogReadError(
                    source,
                    f"ULog message type {name!r} expands beyond {MAX_ULOG_FIELDS} fields "
                    "(nested arrays): the log is too large to read",
                )
        sizes[name] = total
        return total

    for name in formats:
        fields_of(name, ())


def _check_definitions(path: Path, source: str) -> None:
    """Walk the definitions section before pyulog does, and refuse content that is not one.

    pyulog's corruption recovery in that section seeks back by more than it read when a
    message runs past the end of the file (pyulog 1.2 ``_read_file_definitions``), so a ULog
    magic followed by other bytes makes it cycle over the same offsets for ever. A real log's
    definitions are messages of the types above, each inside the file, up to the first data
    message; anything else is refused here, naming the offset.
    """
    with path.open("rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        if size <= _HEADER_SIZE:
            return
        formats: dict[str, list[tuple[str, int]]] = {}
        with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as buf:
            pos = _HEADER_SIZE
            while pos + 3 <= size:
                msg_size, typ = struct.unpack_from("<HB", buf, pos)
                if typ in _DATA_TYPES:
                    break
                if typ not in _DEFINITION_TYPES:
                    shown = repr(chr(typ)) if 32 <= typ < 127 else f"0x{typ:02x}"
                    raise LogReadError(
                        source,
                        f"not a readable ULog: message type {shown} at offset {pos} of its "
                        "definitions section (corrupt, or not a ULog after its first bytes)",
                    )
                if pos + 3 + msg_size > size:
                    raise LogReadError(
                        source,
                        f"truncated ULog: the definitions section is cut at offset {pos} "
                        f"({size} bytes), before any data",
                    )
                if typ == ord("F"):
                    name, fields = _format_fields(bytes(buf[pos + 3 : pos + 3 + msg_size]))
                    formats[name] = fields
                pos += 3 + msg_size
    _check_formats(formats, source)


def _parse(path: Path, source: str) -> tuple[ULog, list[str]]:
    _check_definitions(path, source)
    captured = io.StringIO()
    try:
        # pyulog only opens str paths itself; handing it the file object also keeps it
        # read-only. It closes the handle when done.
        with path.open("rb") as fh, contextlib.redirect_stdout(captured):
            ulog = ULog(fh, None)
    except ULogException as err:
        raise LogReadError(source, f"not a readable ULog ({err})") from err
    except (OSError, struct.error, ValueError, KeyError, IndexError, OverflowError) as err:
        # pyulog seeks to negative offsets (OSError EINVAL) or fails to unpack on garbage.
        reason = f"malformed ULog content ({type(err).__name__}: {err})"
        raise LogReadError(source, reason) from err
    printed = [" ".join(line.split()) for line in captured.getvalue().splitlines()]
    return ulog, [f"pyulog: {line}" for line in printed if line]


def _read(
    path: str | os.PathLike[str],
    wanted: Callable[[str, str], bool],
    requested: Collection[str],
) -> RawLog:
    source = str(path)
    p = check_input_file(path)
    with p.open("rb") as fh:
        head = fh.read(_HEADER_SIZE)
    if not head.startswith(ULOG_MAGIC):
        msg = (
            f"not a ULog file (first bytes {head[:7].hex(' ')}, a ULog starts with "
            f"{ULOG_MAGIC.hex(' ')}, 'ULog' 01 12 35)"
        )
        raise LogReadError(source, msg)
    if len(head) < _HEADER_SIZE:
        raise LogReadError(source, f"truncated ULog header ({len(head)} of 16 bytes)")

    ulog, warnings = _parse(p, source)
    end, size = _walk_framing(p)
    truncated = end > size
    corrupt = bool(ulog.file_corruption)
    n_data = sum(len(d.data["timestamp"]) for d in ulog.data_list if "timestamp" in d.data)
    if n_data == 0 and (truncated or corrupt):
        what = "truncated" if truncated else "corrupt"
        raise LogReadError(source, f"{what} ULog: no complete data message ({size} bytes)")
    if n_data == 0 and not ulog.message_formats:
        reason = f"ULog without definitions or data ({size} bytes): the file is truncated"
        raise LogReadError(source, reason)
    if truncated:
        warnings.append(
            f"file is truncated: its last message runs past the end of the file ({size} bytes);"
            " the complete messages before the cut were read"
        )
    if corrupt:
        warnings.append("file is corrupt: pyulog skipped malformed messages")
    if n_data == 0:
        warnings.append("the log holds no data messages")

    topics: list[TopicInfo] = []
    series: dict[str, Series] = {}
    present: set[str] = set()
    for data in ulog.data_list:
        key = _series_key(data.name, data.multi_id)
        present.update((key, data.name))
        msgtype = f"px4/{data.name}"
        if "timestamp" not in data.data:
            warnings.append(f"topic {key!r} has no timestamp field; not decoded")
            topics.append(TopicInfo(key, msgtype, 0, "ulog"))
            continue
        stamp_us = data.data["timestamp"]
        topics.append(TopicInfo(key, msgtype, int(stamp_us.shape[0]), "ulog"))
        if not wanted(key, data.name):
            continue
        stamp_ns = stamp_us.astype(np.int64) * 1000
        fields = {k: v for k, v in data.data.items() if not _is_padding(k)}
        series[key] = Series(
            topic=key,
            msgtype=msgtype,
            stamp_ns=stamp_ns,
            log_time_ns=stamp_ns.copy(),
            fields=fields,
            stamp_source="ulog_timestamp",
        )
    missing = sorted(set(requested) - present)
    if missing:
        warnings.append(f"requested topics not in the log: {', '.join(missing)}")
    metadata = _metadata(ulog, size, truncated, corrupt)
    if metadata["is_simulation"]:
        warnings.append(f"simulated flight ({metadata['simulation']}), not a real vehicle")
    dropouts = metadata["dropouts"]
    if dropouts["count"]:
        warnings.append(
            f"logger dropouts: {dropouts['count']}, {dropouts['total_ms']} ms in total"
            f" (longest {dropouts['max_ms']} ms)"
        )
    return RawLog(
        path=source,
        format="ulog",
        topics=topics,
        series=series,
        metadata=metadata,
        warnings=warnings,
        start_ns=int(ulog.start_timestamp) * 1000 if n_data else None,
        end_ns=int(ulog.last_timestamp) * 1000 if n_data else None,
    )


def _metadata(ulog: ULog, size: int, truncated: bool, corrupt: bool) -> dict[str, Any]:
    info = {str(k): _plain(v) for k, v in ulog.msg_info_dict.items()}
    params = {str(k): _plain(v) for k, v in ulog.initial_parameters.items()}
    hitl = params.get("SYS_HITL")
    hw = str(info.get("ver_hw", ""))
    simulation = None
    if hitl not in (None, 0):
        simulation = f"SYS_HITL={hitl} (hardware in the loop)"
    elif "SITL" in hw.upper():
        simulation = f"ver_hw={hw} (software in the loop)"
    durations = [int(d.duration) for d in ulog.dropouts]
    vehicle_keys = ("SYS_HITL", "SYS_AUTOSTART", "MAV_TYPE", "CA_AIRFRAME", "SYS_AUTOCONFIG")
    return {
        "format": "ulog",
        "frames": "NED world / FRD body (PX4 native)",
        "file_size": size,
        "px4_version": ulog.get_version_info_str(),
        "ver_sw_release": info.get("ver_sw_release"),
        "ver_sw": info.get("ver_sw"),
        "ver_hw": info.get("ver_hw"),
        "sys_name": info.get("sys_name"),
        "info": info,
        "info_multiple_keys": sorted(str(k) for k in ulog.msg_info_multiple_dict),
        "parameters": params,
        "changed_parameters": [
            [int(t), str(name), _plain(value)] for t, name, value in ulog.changed_parameters
        ],
        "vehicle": {k: params[k] for k in vehicle_keys if k in params},
        "is_simulation": simulation is not None,
        "simulation": simulation,
        "start_timestamp_us": int(ulog.start_timestamp),
        "last_timestamp_us": int(ulog.last_timestamp),
        "dropouts": {
            "count": len(durations),
            "total_ms": int(sum(durations)),
            "max_ms": max(durations, default=0),
        },
        "logged_messages": [
            {
                "timestamp_us": int(m.timestamp),
                "level": m.log_level_str(),
                "message": m.message.strip(),
            }
            for m in ulog.logged_messages
        ],
        "appended_data": bool(ulog.has_data_appended),
        "file_corruption": corrupt,
        "truncated": truncated,
    }
