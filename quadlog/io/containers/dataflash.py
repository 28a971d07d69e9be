"""ArduPilot DataFlash ``.BIN`` logs into :class:`~quadlog.io.raw.RawLog` (:func:`scan_dataflash`,
:func:`read_dataflash`).

The format describes itself. Every record is the header ``A3 95``, a type id (one byte) and a
fixed-layout payload; ``FMT`` records (type 128, the one layout known in advance: ``BBnNZ``,
89 bytes) give, per type id, the record length, the name, the format characters and the
column names; ``FMTU`` / ``UNIT`` / ``MULT`` give units and multipliers. Recent firmware writes
a type's ``FMT`` just before its first record, anywhere in the log ("mid-log"); a type may in
principle be defined again with another layout.

How it is read
--------------
One compiled pass (:func:`_walk`, numba) over the bytes finds the record boundaries exactly as
pymavlink's ``DFReader`` (the field's reference reader) iterates them: at each offset, a header
``A3 95`` followed by a type that has a valid definition is a record of that type's length
(``FMT`` records are parsed inside the pass, so types defined mid-log are known from their
``FMT`` on); anything else advances one byte (resynchronisation on the header). A record whose
length runs past the end of the file ends the walk (a cut tail). ``DFReader`` starts its
iteration with every definition its indexing pass found; where a header of a type defined only
later in the file was skipped, the pass is run again with those definitions, so that the two
agree on such files too. Then each (type, definition) is gathered into one contiguous
``(n, length)`` byte block and viewed as one numpy structured array (little-endian, packed),
whose fields become the columns.

Columns, per format character (pymavlink's ``FORMAT_TO_STRUCT``)
    ``b B h H i I q Q M`` integers of their width (``M``, the flight mode, is int8 as in
    pymavlink), ``f`` float32, ``d`` float64, ``g`` float16; ``c C e E`` (int16, uint16,
    int32, uint32 in hundredths) become float64 divided by 100, and ``L`` (int32 latitude or
    longitude in 1e-7 degrees) float64 divided by 1e7 degrees: the same division pymavlink
    does (it divides by ``1 / mult`` rather than multiplying), so the values are equal bit for
    bit. ``n N Z`` are byte strings of 4, 16 and 64 bytes (numpy ``S``; :func:`text` gives
    pymavlink's text: cut at the first NUL, UTF-8 else Latin-1), ``a`` is an int16 array of 32
    (shape ``(n, 32)``). ``MULT`` multipliers are not applied (nor does ``DFReader``): they are
    in ``metadata["multipliers"]``, with the units in ``metadata["units"]``.

Topics and instances
    One topic per message type, named as the log names it (``IMU``, ``XKF1``), message type
    ``ardupilot/<name>``, encoding ``"dataflash"``; its count is the number of records (the
    count ``DFReader`` yields). Instance fields (the ``#`` in a type's ``FMTU`` units: ``IMU.I``,
    ``XKF1.C``, ``ESC.Instance``, ``BARO.I``) stay a column of the one topic, named as in the log,
    and are listed in ``metadata["instance_fields"]``: a consumer picks an instance with a mask
    (:func:`instance_mask`), and the counts stay those of the file. Older firmware logs instances
    as separate types (``IMU2``, ``NKF6`` for the second EKF2 core): those are separate topics.

Time
    ``stamp_ns = log_time_ns = TimeUS * 1000`` (microseconds since boot; ``TimeMS`` * 1e6 on very
    old logs), ``stamp_source = "log_time"``. A type without a time column (``FMT`` itself) takes
    the time of the last timed record before it in the file (the first timed one for records
    before any). ``start_ns``/``end_ns`` are the smallest and largest time stamps.

Damage
    Bytes that belong to no record (garbage between records, a damaged record's remains) are
    counted and named in one warning line (``metadata["skipped_bytes"]``, the offset of the first
    run); a record cut by the end of the file ends the read, with one warning line
    (``metadata["truncated"]``). Missing, empty or header-less files, and files with no record
    besides ``FMT``, are :class:`LogReadError`.

Metadata
    ``parameters`` (``PARM``: the first value logged for each name, the values the flight started
    with), ``changed_parameters`` (``[time_us, name, value]`` for later changes), ``firmware``
    (the first ``MSG`` that names the vehicle firmware, e.g. ``ArduCopter V4.1.0-dev (...)``),
    ``vehicle_type`` (``copter``, ``plane``, ``rover``, ``sub``, ``tracker``, ``blimp`` or None),
    ``frame`` (``MSG`` "Frame: ..."), ``messages`` (the first occurrence of each distinct ``MSG``
    text with its time, at most 200; ``n_messages`` counts them all),
    ``is_simulation`` (``SIM`` records or ``SIM_*`` parameters: ArduPilot's SITL), ``formats``
    (per topic: format characters and columns), ``units``, ``multipliers``, ``instance_fields``.
"""

from __future__ import annotations

import mmap
import os
import re
from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from quadlog.core.jit import jit
from quadlog.io.errors import LogReadError, check_input_file
from quadlog.io.raw import RawLog, Series, TopicInfo

__all__ = [
    "DATAFLASH_HEADER",
    "FORMAT_CHARS",
    "instance_mask",
    "read_dataflash",
    "scan_dataflash",
    "text",
]

DATAFLASH_HEADER = b"\xa3\x95"
"""The two bytes every DataFlash record starts with."""

FMT_TYPE = 0x80
FMT_LENGTH = 89  # header 3 + Type 1 + Length 1 + Name 4 + Format 16 + Columns 64
_FORMAT_AT = 3 + 1 + 1 + 4  # where the 16 format characters start in an FMT record
_STOP_WINDOW = 528  # pymavlink: a bad record this close to the end ends the log

FORMAT_CHARS: dict[str, tuple[str, float | None]] = {
    "a": ("(32,)<i2", None),
    "b": ("i1", None),
    "B": ("u1", None),
    "g": ("<f2", None),
    "h": ("<i2", None),
    "H": ("<u2", None),
    "i": ("<i4", None),
    "I": ("<u4", None),
    "f": ("<f4", None),
    "n": ("S4", None),
    "N": ("S16", None),
    "Z": ("S64", None),
    "c": ("<i2", 0.01),
    "C": ("<u2", 0.01),
    "e": ("<i4", 0.01),
    "E": ("<u4", 0.01),
    "L": ("<i4", 1.0e-7),
    "d": ("<f8", None),
    "M": ("i1", None),
    "q": ("<i8", None),
    "Q": ("<u8", None),
}
"""Format character -> (numpy dtype of the stored value, the scale pymavlink applies)."""

_SIZES = np.zeros(256, dtype=np.int64)
for _c, (_dt, _) in FORMAT_CHARS.items():
    _SIZES[ord(_c)] = np.dtype(_dt).itemsize


@jit
def _walk(
    buf: NDArray[np.uint8],
    known0: NDArray[np.bool_],
    length0: NDArray[np.int64],
    valid0: NDArray[np.bool_],
    defofs0: NDArray[np.int64],
    sizes: NDArray[np.int64],
) -> tuple[
    NDArray[np.int64],
    NDArray[np.uint8],
    NDArray[np.int64],
    int,
    NDArray[np.bool_],
    NDArray[np.int64],
    NDArray[np.bool_],
    NDArray[np.int64],
    NDArray[np.bool_],
]:
    """Record boundaries of a DataFlash byte buffer, as pymavlink's ``DFReader`` iterates them.

    Per type id: ``known`` (it has a definition), ``length`` (record bytes, header included),
    ``valid`` (its format characters are all supported and add up to ``length - 3``) and
    ``defofs`` (offset of the FMT record that defined it; -1 for the built-in FMT layout).
    Returns the records' offsets, type ids and definition offsets, where the walk stopped early
    (the offset of a cut record, or -1), the final tables, and per type id whether a header of
    that type was skipped while it had no definition.
    """
    n = buf.shape[0]
    known = known0.copy()
    length = length0.copy()
    valid = valid0.copy()
    defofs = defofs0.copy()
    unknown_seen = np.zeros(256, dtype=np.bool_)
    cap = n // 3 + 1
    offs = np.empty(cap, dtype=np.int64)
    types = np.empty(cap, dtype=np.uint8)
    defs = np.empty(cap, dtype=np.int64)
    k = 0
    stop = -1
    ofs = 0
    while n - ofs >= 3:
        if buf[ofs] != 0xA3 or buf[ofs + 1] != 0x95:
            ofs += 1
            continue
        t = buf[ofs + 2]
        if not known[t]:
            unknown_seen[t] = True
            ofs += 1
            continue
        rec_len = length[t]
        if ofs + rec_len > n:  # out of data: the record is cut by the end of the file
            stop = ofs
            break
        if not valid[t]:  # pymavlink's unpack fails: near the end that ends the log ...
            if n - (ofs + 3) < 528:
                stop = ofs
                break
            ofs += 3  # ... else it resynchronises from the payload
            continue
        if t == 0x80:
            ft = buf[ofs + 3]
            fl = np.int64(buf[ofs + 4])
            size = 0
            ok = True
            for j in range(16):
                ch = buf[ofs + 9 + j]
                if ch == 0:
                    break
                s = sizes[ch]
                if s == 0:
                    ok = False
                    break
                size += s
            if not ok:  # an unsupported format character: pymavlink skips the FMT record
                ofs += 3
                continue
            known[ft] = True
            length[ft] = fl
            valid[ft] = fl >= 3 and size == fl - 3
            defofs[ft] = ofs
        offs[k] = ofs
        types[k] = t
        defs[k] = defofs[t]
        k += 1
        ofs += rec_len
    return offs[:k], types[:k], defs[:k], stop, known, length, valid, defofs, unknown_seen


@jit
def _gather(
    buf: NDArray[np.uint8], offs: NDArray[np.int64], start: int, width: int
) -> NDArray[np.uint8]:
    """``width`` bytes from ``start`` bytes into each record at ``offs``, stacked ``(n, width)``."""
    n = offs.shape[0]
    out = np.empty((n, width), dtype=np.uint8)
    for i in range(n):
        o = offs[i] + start
        for j in range(width):
            out[i, j] = buf[o + j]
    return out


def text(values: NDArray[np.generic] | bytes) -> list[str] | str:
    """pymavlink's text of ``n N Z`` bytes: cut at the first NUL, UTF-8, else Latin-1."""

    def one(b: bytes) -> str:
        b = bytes(b).split(b"\0", 1)[0]
        try:
            return b.decode("utf-8")
        except UnicodeDecodeError:
            return b.decode("ISO-8859-1")

    if isinstance(values, bytes | np.bytes_):
        return one(bytes(values))
    return [one(v) for v in np.asarray(values).tolist()]


def instance_mask(series: Series, instance: int, raw: RawLog | None = None) -> NDArray[np.bool_]:
    """The samples of one instance (IMU ``I``, EKF core ``C``, ``ESC.Instance``) of a topic.

    The instance column is the one ``metadata["instance_fields"]`` names for the topic (taken
    from ``raw`` when given), else ``I``, ``C`` or ``Instance``, whichever the topic has. A topic
    without one holds a single instance: every sample is 0's.
    """
    field = None
    if raw is not None:
        field = (raw.metadata.get("instance_fields") or {}).get(series.topic)
    if field is None:
        field = next((f for f in ("I", "C", "Instance") if f in series.fields), None)
    n = len(series)
    if field is None:
        return np.full(n, instance == 0)
    out: NDArray[np.bool_] = np.asarray(series.fields[field]) == instance
    return out


@dataclass(frozen=True)
class _Definition:
    type_id: int
    name: str
    length: int
    format: str
    columns: tuple[str, ...]


@dataclass
class _Walked:
    buf: NDArray[np.uint8]
    offs: NDArray[np.int64]
    types: NDArray[np.uint8]
    defs: NDArray[np.int64]
    stop: int
    size: int
    definitions: dict[int, _Definition]  # FMT record offset -> definition
    groups: dict[str, tuple[_Definition, NDArray[np.intp]]]  # topic -> (definition, records)
    warnings: list[str]
    skipped: int
    first_skip: int | None


def _cstr(b: bytes) -> str:
    return str(text(b))


def _definition_at(buf: NDArray[np.uint8], ofs: int) -> _Definition:
    if ofs < 0:
        return _Definition(
            FMT_TYPE,
            "FMT",
            FMT_LENGTH,
            "BBnNZ",
            ("Type", "Length", "Name", "Format", "Columns"),
        )
    raw = buf[ofs : ofs + FMT_LENGTH].tobytes()
    cols = _cstr(raw[_FORMAT_AT + 16 : _FORMAT_AT + 16 + 64])
    return _Definition(
        type_id=raw[3],
        name=_cstr(raw[5:9]),
        length=raw[4],
        format=_cstr(raw[_FORMAT_AT : _FORMAT_AT + 16]),
        columns=tuple(cols.split(",")) if cols else (),
    )


def _dtype(d: _Definition) -> np.dtype[np.generic]:
    """The packed little-endian record layout of a definition (columns beyond the format
    characters, or characters beyond the columns, take positional names)."""
    names = []
    fmts = []
    seen: set[str] = set()
    for i, ch in enumerate(d.format):
        name = d.columns[i] if i < len(d.columns) and d.columns[i] else f"_{i}"
        if name in seen:
            name = f"{name}_{i}"
        seen.add(name)
        names.append(name)
        fmts.append(FORMAT_CHARS[ch][0])
    return np.dtype({"names": names, "formats": fmts})


def _open(path: str | os.PathLike[str]) -> tuple[Path, NDArray[np.uint8], int]:
    p = check_input_file(path)
    with p.open("rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
            buf = np.frombuffer(mm, dtype=np.uint8).copy()
    return p, buf, size


def _walk_file(path: str | os.PathLike[str]) -> _Walked:
    source = str(path)
    _, buf, size = _open(path)
    if not bytes(buf[:2]) == DATAFLASH_HEADER:
        raise LogReadError(
            source,
            f"not an ArduPilot DataFlash log (first bytes {bytes(buf[:3]).hex(' ')}, a record "
            "starts with a3 95)",
        )
    known = np.zeros(256, dtype=np.bool_)
    length = np.zeros(256, dtype=np.int64)
    valid = np.zeros(256, dtype=np.bool_)
    defofs = np.full(256, -1, dtype=np.int64)
    known[FMT_TYPE], length[FMT_TYPE], valid[FMT_TYPE] = True, FMT_LENGTH, True
    res = _walk(buf, known, length, valid, defofs, _SIZES)
    if np.any(res[8] & res[4] & ~known):  # headers of types defined later: DFReader knows them
        res = _walk(buf, res[4], res[5], res[6], res[7], _SIZES)
    offs, types, defs, stop, *_ = res
    stop = int(stop)
    definitions: dict[int, _Definition] = {}
    for o in np.unique(defs).tolist():
        definitions[int(o)] = _definition_at(buf, int(o))
    # records per (type, definition): identical definitions (a FMT written again) are one
    by_content: dict[_Definition, list[int]] = {}
    for o, d in definitions.items():
        by_content.setdefault(d, []).append(o)
    warnings: list[str] = []
    groups: dict[str, tuple[_Definition, NDArray[np.intp]]] = {}
    keys = np.array(sorted(definitions), dtype=np.int64)  # the FMT offsets, ascending
    contents = list(by_content)
    gid_of_def = np.empty(keys.shape[0], dtype=np.int64)
    for gi, d in enumerate(contents):
        for o in by_content[d]:
            gid_of_def[int(np.searchsorted(keys, o))] = gi
    gid = gid_of_def[np.searchsorted(keys, defs)]
    order = np.argsort(gid, kind="stable")
    counts = np.bincount(gid, minlength=len(contents))
    bounds = np.concatenate(([0], np.cumsum(counts)))
    names_used: dict[str, int] = {}
    for gi, d in enumerate(contents):
        idx = order[bounds[gi] : bounds[gi + 1]]
        if idx.shape[0] == 0:
            continue
        topic = d.name
        if topic in names_used:
            names_used[topic] += 1
            topic = f"{d.name}~{names_used[d.name]}"
            warnings.append(
                f"message type {d.name} is defined more than once with different layouts; "
                f"the records of its definition {names_used[d.name]} are topic {topic!r}"
            )
        else:
            names_used[topic] = 1
        groups[topic] = (d, idx)
    used = int(sum(g[0].length * g[1].shape[0] for g in groups.values()))
    cut_bytes = size - stop if stop >= 0 else 0
    skipped = size - used - cut_bytes
    first_skip = _first_gap(offs, types, groups, size if stop < 0 else stop)
    if skipped > 0:
        where = f", the first at offset {first_skip}" if first_skip is not None else ""
        warnings.append(
            f"damaged DataFlash log: {skipped} bytes outside any record were skipped{where} "
            "(resynchronised on the record header a3 95)"
        )
    if stop >= 0:
        warnings.append(
            f"file is cut: the record at offset {stop} ({cut_bytes} bytes to the end of the file) "
            "is incomplete or malformed; the complete records before it were read"
        )
    return _Walked(
        buf, offs, types, defs, stop, size, definitions, groups, warnings, skipped, first_skip
    )


def _first_gap(
    offs: NDArray[np.int64],
    types: NDArray[np.uint8],
    groups: dict[str, tuple[_Definition, NDArray[np.intp]]],
    end: int,
) -> int | None:
    """Offset of the first byte that belongs to no record (before ``end``), or None."""
    lens = np.zeros(offs.shape[0], dtype=np.int64)
    for d, idx in groups.values():
        lens[idx] = d.length
    ends = offs + lens
    starts = np.concatenate((offs, [end]))
    prev_end = np.concatenate(([0], ends))
    gap = np.flatnonzero(starts != prev_end)
    return int(prev_end[gap[0]]) if gap.shape[0] else None


def _columns(w: _Walked, d: _Definition, idx: NDArray[np.intp]) -> dict[str, NDArray[np.generic]]:
    block = _gather(w.buf, w.offs[idx], 3, d.length - 3)
    rec = block.view(_dtype(d)).reshape(idx.shape[0])
    out: dict[str, NDArray[Any]] = {}
    for i, name in enumerate(rec.dtype.names or ()):
        scale = FORMAT_CHARS[d.format[i]][1]
        col = rec[name]
        if scale is not None:
            out[name] = col.astype(np.float64) / (1.0 / scale)
        else:
            out[name] = np.ascontiguousarray(col)
    return out


def _time_us(cols: dict[str, NDArray[np.generic]]) -> NDArray[np.int64] | None:
    if "TimeUS" in cols:
        return cols["TimeUS"].astype(np.int64)
    if "TimeMS" in cols:
        return cols["TimeMS"].astype(np.int64) * 1000
    return None


_FIRMWARE = re.compile(
    r"^(ArduCopter|APM:Copter|ArduPlane|APM:Plane|ArduRover|APM:Rover|ArduSub|APM:Sub|"
    r"AntennaTracker|Blimp|APM:AntennaTracker)\b"
)
_VEHICLE = {
    "ArduCopter": "copter",
    "APM:Copter": "copter",
    "ArduPlane": "plane",
    "APM:Plane": "plane",
    "ArduRover": "rover",
    "APM:Rover": "rover",
    "ArduSub": "sub",
    "APM:Sub": "sub",
    "AntennaTracker": "tracker",
    "APM:AntennaTracker": "tracker",
    "Blimp": "blimp",
}


def _units(w: _Walked, decoded: dict[str, dict[str, NDArray[np.generic]]]) -> dict[str, object]:
    """Units, multipliers and instance fields from FMTU / UNIT / MULT (pymavlink's reading)."""
    unit_of: dict[str, str] = {}
    mult_of: dict[str, float] = {}
    if "UNIT" in decoded:
        u = decoded["UNIT"]
        for i, lab in zip(u["Id"].tolist(), text(u["Label"]), strict=True):
            unit_of[chr(int(i))] = str(lab)
    if "MULT" in decoded:
        m = decoded["MULT"]
        for i, v in zip(m["Id"].tolist(), m["Mult"].tolist(), strict=True):
            mult_of[chr(int(i))] = float(f"{v:.7g}")
    units: dict[str, dict[str, str]] = {}
    mults: dict[str, dict[str, float]] = {}
    inst: dict[str, str] = {}
    if "FMTU" not in decoded:
        return {"units": units, "multipliers": mults, "instance_fields": inst}
    f = decoded["FMTU"]
    by_type = {d.type_id: (topic, d) for topic, (d, _) in w.groups.items()}
    for ft, uids, mids in zip(
        f["FmtType"].tolist(), text(f["UnitIds"]), text(f["MultIds"]), strict=True
    ):
        if int(ft) not in by_type:
            continue
        topic, d = by_type[int(ft)]
        k = str(uids).find("#")
        if k >= 0 and k < len(d.columns):
            inst[topic] = d.columns[k]
        units[topic] = {}
        mults[topic] = {}
        for i, col in enumerate(d.columns):
            uid = str(uids)[i] if i < len(str(uids)) else ""
            mid = str(mids)[i] if i < len(str(mids)) else ""
            if uid in unit_of:
                units[topic][col] = unit_of[uid]
            if mid in mult_of and i < len(d.format) and FORMAT_CHARS[d.format[i]][1] is None:
                mults[topic][col] = mult_of[mid]
    return {"units": units, "multipliers": mults, "instance_fields": inst}


def _metadata(w: _Walked, decoded: dict[str, dict[str, NDArray[np.generic]]]) -> dict[str, object]:
    params: dict[str, float] = {}
    changed: list[list[Any]] = []
    if "PARM" in decoded:
        p = decoded["PARM"]
        t = _time_us(p)
        for k, (name, value) in enumerate(zip(text(p["Name"]), p["Value"].tolist(), strict=True)):
            v = float(value)
            if name not in params:
                params[str(name)] = v
            elif params[str(name)] != v:
                changed.append([int(t[k]) if t is not None else None, str(name), v])
    messages: list[dict[str, Any]] = []
    n_messages = 0
    if "MSG" in decoded:
        m = decoded["MSG"]
        t = _time_us(m)
        raw_text = m["Message"]
        n_messages = int(raw_text.shape[0])
        _, first = np.unique(raw_text, return_index=True)  # a log may repeat one text
        keep = np.sort(first)[:_MAX_MESSAGES]
        for k, s in zip(keep.tolist(), text(raw_text[keep]), strict=True):
            messages.append({"time_us": int(t[k]) if t is not None else None, "message": s})
    firmware = next((x["message"] for x in messages if _FIRMWARE.match(x["message"])), None)
    vehicle = None
    if firmware is not None:
        match = _FIRMWARE.match(firmware)
        assert match is not None
        vehicle = _VEHICLE[match.group(1)]
    frame = next(
        (
            x["message"].removeprefix("Frame: ")
            for x in messages
            if x["message"].startswith("Frame: ")
        ),
        None,
    )
    simulation = "SIM" in w.groups or any(k.startswith("SIM_") for k in params)
    formats = {
        topic: {
            "type_id": d.type_id,
            "format": d.format,
            "columns": list(d.columns),
            "length": d.length,
        }
        for topic, (d, _) in w.groups.items()
    }
    out: dict[str, Any] = {
        "format": "dataflash",
        "frames": "NED world / FRD body (ArduPilot native)",
        "file_size": w.size,
        "firmware": firmware,
        "vehicle_type": vehicle,
        "frame": frame,
        "is_simulation": simulation,
        "simulation": "ArduPilot SITL (SIM records / SIM_* parameters)" if simulation else None,
        "parameters": params,
        "changed_parameters": changed,
        "messages": messages,
        "n_messages": n_messages,
        "formats": formats,
        "skipped_bytes": w.skipped,
        "first_skipped_offset": w.first_skip,
        "truncated": w.stop >= 0,
        "stop_offset": w.stop if w.stop >= 0 else None,
    }
    out.update(_units(w, decoded))
    return out


_MAX_MESSAGES = 200  # distinct MSG texts kept in the metadata (first occurrences, in order)
_META_TOPICS = ("PARM", "MSG", "FMTU", "UNIT", "MULT")


def _read(
    path: str | os.PathLike[str], topics: Collection[str] | None, *, candidates: bool
) -> RawLog:
    source = str(path)
    w = _walk_file(path)
    if not any(t != "FMT" for t in w.groups):
        raise LogReadError(source, f"DataFlash log without data records ({w.size} bytes)")
    wanted = (
        set(w.groups) if topics is None else ({topics} if isinstance(topics, str) else set(topics))
    )
    decode = {t for t in w.groups if t in wanted or t in _META_TOPICS}
    decoded = {t: _columns(w, *w.groups[t]) for t in sorted(decode)}
    # time stamps, per record in file order: a type without a time column takes the last one
    n_rec = w.offs.shape[0]
    rec_t = np.full(n_rec, -1, dtype=np.int64)
    stamps: dict[str, NDArray[np.int64]] = {}
    for topic, (d, idx) in w.groups.items():
        if not ("TimeUS" in d.columns or "TimeMS" in d.columns):
            continue
        cols = decoded.get(topic)
        if cols is None:  # the time column alone, for the stamps of untimed records and the span
            tcol = "TimeUS" if "TimeUS" in d.columns else "TimeMS"
            cols = {tcol: _columns_one(w, d, idx, tcol)}
        t = _time_us(cols)
        assert t is not None
        rec_t[idx] = t
        stamps[topic] = t * 1000
    timed = rec_t >= 0
    if timed.any():
        pos = np.where(timed, np.arange(n_rec), -1)
        np.maximum.accumulate(pos, out=pos)
        first = int(np.flatnonzero(timed)[0])
        filled = np.where(pos >= 0, rec_t[np.maximum(pos, 0)], rec_t[first])
        start_ns: int | None = int(rec_t[timed].min()) * 1000
        end_ns: int | None = int(rec_t[timed].max()) * 1000
    else:
        filled = np.zeros(n_rec, dtype=np.int64)
        start_ns = end_ns = None
    metadata = _metadata(w, decoded)
    topic_list = [
        TopicInfo(topic, f"ardupilot/{topic}", int(idx.shape[0]), "dataflash")
        for topic, (_, idx) in w.groups.items()
    ]
    series: dict[str, Series] = {}
    for topic in sorted(decode & wanted):
        d, idx = w.groups[topic]
        st = stamps.get(topic)
        if st is None:
            st = filled[idx] * 1000
        series[topic] = Series(
            topic=topic,
            msgtype=f"ardupilot/{topic}",
            stamp_ns=st,
            log_time_ns=st.copy(),
            fields=decoded[topic],
            stamp_source="log_time",
        )
    warnings = list(w.warnings)
    if topics is not None and not candidates:
        missing = sorted(wanted - set(w.groups))
        if missing:
            warnings.append(f"requested topics not in the log: {', '.join(missing)}")
    return RawLog(
        path=source,
        format="dataflash",
        topics=topic_list,
        series=series,
        metadata=metadata,
        warnings=warnings,
        start_ns=start_ns,
        end_ns=end_ns,
    )


def _columns_one(
    w: _Walked, d: _Definition, idx: NDArray[np.intp], col: str
) -> NDArray[np.generic]:
    """One column of a type, gathering only its bytes."""
    dt, at = _dtype(d).fields[col][:2]  # type: ignore[index]
    block = _gather(w.buf, w.offs[idx], 3 + int(at), int(dt.itemsize))
    return np.ascontiguousarray(block.view(dt).reshape(idx.shape[0]))


def scan_dataflash(path: str | os.PathLike[str]) -> RawLog:
    """Topics (message types with their record counts) and metadata; no series decoded.

    Raises
    ------
    LogReadError
        Missing, empty, not a DataFlash log, or without data records.
    """
    return _read(path, (), candidates=True)


def read_dataflash(
    path: str | os.PathLike[str],
    topics: Collection[str] | None = None,
    *,
    candidates: bool = False,
) -> RawLog:
    """Read a DataFlash log: every message type listed with its count, and series for
    ``topics`` (message names; all when None). Names not in the log are reported in
    ``warnings`` unless they are ``candidates`` (a profile's types, any of which a log may
    lack). The file is opened read-only.

    Raises
    ------
    LogReadError
        Missing, empty, not a DataFlash log, or without data records.
    """
    return _read(path, topics, candidates=candidates)
