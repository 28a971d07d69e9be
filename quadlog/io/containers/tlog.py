"""MAVLink telemetry logs (``.tlog``), as ground stations (Mission Planner, QGroundControl,
MAVProxy) record them: each record a big-endian ``uint64`` of microseconds since the Unix epoch
(the time the ground station received it) followed by one MAVLink v1 (``0xFE``) or v2
(``0xFD``) packet. Decoded with pymavlink (``mavutil.mavlink_connection``, the ArduPilot
dialect; the extra ``tlog``, imported only when a ``.tlog`` is read).

Topics are the message names (``ATTITUDE``, ``LOCAL_POSITION_NED``, ...) of the vehicle: the
system that sends the most non-heartbeat messages (the ground station's own heartbeats,
system 255, and other systems are counted in ``metadata["systems"]``, not decoded). Fields
keep pymavlink's names, array fields as ``name[i]``; time stamps are the records' receive times
(``stamp_source = "log_time"``); the message's own ``time_boot_ms`` / ``time_usec`` is a field.
Packets pymavlink cannot decode (a bad CRC, a cut tail) are skipped and counted.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Collection
from pathlib import Path
from types import ModuleType
from typing import Any, Protocol, TypedDict

import numpy as np

from quadlog.io.errors import LogReadError
from quadlog.io.raw import RawLog, Series, TopicInfo

__all__ = ["looks_like_tlog", "read_tlog", "scan_tlog"]

_MIN_US = 946_684_800_000_000  # 2000-01-01
_MAX_US = 4_102_444_800_000_000  # 2100-01-01
_GCS_SYSTEM = 255


def _packet_length(head: bytes, at: int) -> int | None:
    """Length of the MAVLink packet at ``head[at:]`` (None when it is not one)."""
    if at + 3 > len(head):
        return None
    stx, n = head[at], head[at + 1]
    if stx == 0xFE:
        return 8 + n
    if stx == 0xFD:
        return 12 + n + (13 if head[at + 2] & 0x01 else 0)
    return None


def looks_like_tlog(head: bytes) -> bool:
    """Whether ``head`` (the file's first bytes) starts like a telemetry log: two records,
    each a plausible Unix time in microseconds and a MAVLink start byte."""
    pos = 0
    for _ in range(2):
        if pos + 9 > len(head):
            return pos > 0 and len(head) < 4096  # a one-record file
        (us,) = struct.unpack(">Q", head[pos : pos + 8])
        if not _MIN_US <= us <= _MAX_US:
            return False
        n = _packet_length(head, pos + 8)
        if n is None:
            return False
        pos += 8 + n
    return True


def _mavutil() -> ModuleType:
    try:
        from pymavlink import mavutil
    except ImportError:
        msg = "reading .tlog needs pymavlink: pip install 'quadlog[tlog]'"
        raise LogReadError("tlog", msg) from None
    mod: ModuleType = mavutil
    return mod


class _MavMessage(Protocol):
    """What is read of a pymavlink message."""

    _timestamp: float

    def get_type(self) -> str: ...
    def get_srcSystem(self) -> int: ...
    def get_fieldnames(self) -> list[str]: ...


class _Facts(TypedDict):
    systems: dict[str, int]
    vehicle_system: int | None
    skipped_packets: int


def _parse(path: str | os.PathLike[str]) -> tuple[dict[str, list[_MavMessage]], _Facts]:
    """Every message of the file: per (system, type) the list of messages, and the facts."""
    mavutil = _mavutil()
    p = Path(path)
    try:
        conn = mavutil.mavlink_connection(str(p), dialect="ardupilotmega", notimestamps=False)
    except OSError as err:
        raise LogReadError(str(path), f"cannot read: {err.strerror or err}") from None
    by: dict[str, list[_MavMessage]] = {}
    systems: dict[int, int] = {}
    bad = 0
    try:
        while True:
            try:
                m = conn.recv_match()
            except Exception:  # pymavlink raises bare errors on damaged input: count, go on
                bad += 1
                if bad > 10_000:
                    break
                continue
            if m is None:
                break
            kind = m.get_type()
            if kind == "BAD_DATA":
                bad += 1
                continue
            sysid = int(m.get_srcSystem())
            if kind != "HEARTBEAT":
                systems[sysid] = systems.get(sysid, 0) + 1
            by.setdefault(f"{sysid}\0{kind}", []).append(m)
    finally:
        conn.close()
    vehicle = max((s for s in systems if s != _GCS_SYSTEM), key=lambda s: systems[s], default=None)
    facts: _Facts = {
        "systems": {str(k): v for k, v in sorted(systems.items())},
        "vehicle_system": vehicle,
        "skipped_packets": bad,
    }
    return by, facts


def _series(kind: str, msgs: list[_MavMessage]) -> Series:
    stamps = np.array([round(float(m._timestamp) * 1e9) for m in msgs], dtype=np.int64)
    fields: dict[str, Any] = {}
    for name in msgs[0].get_fieldnames():
        first = getattr(msgs[0], name)
        if isinstance(first, int | float) and not isinstance(first, bool):
            fields[name] = np.array([float(getattr(m, name)) for m in msgs])
        elif isinstance(first, list | tuple) and first and isinstance(first[0], int | float):
            arr = np.array([list(getattr(m, name)) for m in msgs], dtype=np.float64)
            for i in range(arr.shape[1]):
                fields[f"{name}[{i}]"] = arr[:, i]
    return Series(kind, f"mavlink/{kind}", stamps, stamps.copy(), fields, "", "log_time")


def _raw(path: str | os.PathLike[str], topics: Collection[str] | None, decode: bool) -> RawLog:
    by, facts = _parse(path)
    vid = facts["vehicle_system"]
    infos: list[TopicInfo] = []
    series: dict[str, Series] = {}
    t_lo: int | None = None
    t_hi: int | None = None
    for key in sorted(by):
        sysid, kind = key.split("\0")
        if vid is None or int(sysid) != vid:
            continue
        msgs = by[key]
        infos.append(TopicInfo(kind, f"mavlink/{kind}", len(msgs), "mavlink"))
        ts = [float(m._timestamp) for m in msgs]
        lo, hi = round(min(ts) * 1e9), round(max(ts) * 1e9)
        t_lo = lo if t_lo is None else min(t_lo, lo)
        t_hi = hi if t_hi is None else max(t_hi, hi)
        if decode and (topics is None or kind in topics):
            series[kind] = _series(kind, msgs)
    warnings = []
    if facts["skipped_packets"]:
        warnings.append(
            f"{facts['skipped_packets']} MAVLink packets could not be decoded (bad CRC or a cut "
            "record) and were skipped"
        )
    if vid is None:
        warnings.append("no vehicle messages: only the ground station's own (system 255)")
    meta = {**facts, "format": "tlog"}
    return RawLog(str(path), "tlog", infos, series, meta, warnings, start_ns=t_lo, end_ns=t_hi)


def scan_tlog(path: str | os.PathLike[str]) -> RawLog:
    """The vehicle's message types with their counts (decoding every packet: a telemetry log
    states no counts of its own)."""
    return _raw(path, None, decode=False)


def read_tlog(path: str | os.PathLike[str], topics: Collection[str] | None = None) -> RawLog:
    """Decode the vehicle's messages of ``topics`` (all when None) into series."""
    return _raw(path, topics, decode=True)
