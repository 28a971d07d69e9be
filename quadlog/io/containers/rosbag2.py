"""rosbag2 into :class:`~quadlog.io.raw.RawLog` (:func:`scan_rosbag2`, :func:`read_rosbag2`):
Directories (``metadata.yaml`` with
  sqlite3 or mcap storage, split files, per-message or per-file zstd compression), or a
  single ``.db3``/``.mcap`` storage file on its own. Every storage file is opened directly and
  its connections are matched to the metadata's topics by topic name and type, never by QoS
  string (rosbags' high-level reader compares the QoS too and yields no messages at all for
  bags whose metadata and storage write it differently).
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import sqlite3
import tempfile
from collections import defaultdict
from collections.abc import Collection, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path, PurePath
from typing import Any

from quadlog.io.containers._decode import (
    RawMessages,
    normalize_msgtype,
)
from quadlog.io.containers._roscommon import (
    SQLITE_MAGIC,
    Conn,
    Fields,
    ReadError,
    Source,
    Want,
    assemble,
    check_encodings,
    check_file,
    check_topics,
    expansion_limit,
    first_line,
    guarded_read,
    topic_filter,
    zstd_bounded,
)
from quadlog.io.containers.mcap import (
    mcap_file_source,
    mcap_source,
)
from quadlog.io.raw import RawLog

__all__ = ["read_rosbag2", "scan_rosbag2"]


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
        raise ReadError(f"metadata.yaml is not valid YAML ({first_line(err)})") from err
    if not isinstance(doc, dict) or not isinstance(doc.get("rosbag2_bagfile_information"), dict):
        raise ReadError("metadata.yaml has no 'rosbag2_bagfile_information' mapping")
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
        raise ReadError(f"metadata.yaml: malformed topic entry ({first_line(err)})") from err
    return out


@contextmanager
def _sqlite(path: Path) -> Iterator[sqlite3.Connection]:
    """A read-only connection; a database with a non-empty WAL is opened as a temporary copy."""
    with path.open("rb") as fh:
        if fh.read(16) != SQLITE_MAGIC:
            raise ReadError(f"{path.name} is not an sqlite3 database")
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
) -> tuple[list[Conn], dict[int, RawMessages], dict[int, tuple[int, int]]]:
    """Connections (with the database's own counts), messages read, time range per conn."""
    with _sqlite(path) as db:
        tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if not {"topics", "messages"} <= tables:
            raise ReadError(f"{path.name} has no rosbag2 'topics' and 'messages' tables")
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
        conns: list[Conn] = []
        local: dict[int, Conn] = {}
        for tid, name, typ, fmt in db.execute(
            "SELECT id, name, type, serialization_format FROM topics ORDER BY id"
        ):
            senc, text = defs.get(str(typ), ("", ""))
            conn = Conn(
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


def _rosbag2_source(path: Path, want: Want | None) -> Source:
    if not path.exists():
        raise ReadError("does not exist")
    if path.is_file() and path.name == "metadata.yaml":
        path = path.parent
    if path.is_file():
        if path.suffix not in (".db3", ".mcap"):
            raise ReadError(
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
        raise ReadError(f"not a rosbag2 bag: the directory has no metadata.yaml{hint}")
    info = _load_metadata(meta_path)
    try:
        storage = str(info["storage_identifier"])
        names = [str(x) for x in info.get("relative_file_paths") or []]
        message_count = int(info.get("message_count", 0))
        start = int(info["starting_time"]["nanoseconds_since_epoch"])
        duration = int(info["duration"]["nanoseconds"])
    except (KeyError, TypeError, ValueError) as err:
        raise ReadError(f"metadata.yaml: missing or malformed key ({first_line(err)})") from err
    if storage not in ("sqlite3", "mcap"):
        raise ReadError(f"unsupported rosbag2 storage {storage!r} (sqlite3 and mcap are read)")
    mode = str(info.get("compression_mode") or "").lower()
    mode = "" if mode == "none" else mode
    fmt = str(info.get("compression_format") or "")
    if mode and (mode not in ("file", "message") or fmt != "zstd"):
        raise ReadError(f"unsupported rosbag2 compression {fmt!r} (mode {mode!r})")
    files = [path / PurePath(n).name for n in names]
    if missing := [f.name for f in files if not f.is_file()]:
        raise ReadError(f"storage file(s) listed in metadata.yaml are missing: {missing}")
    topics = _meta_topics(info)

    conns: list[Conn] = []
    by_key: dict[tuple[str, str], Conn] = {}
    for i, t in enumerate(topics):
        conn = Conn(i, t.name, t.msgtype, t.serialization_format, "", "", t.count)
        conns.append(conn)
        by_key.setdefault((t.name, t.msgtype), conn)
    src = Source(str(path), "rosbag2", conns)
    src.metadata = {
        "version": info.get("version"),
        "storage_identifier": storage,
        "compression_format": fmt,
        "compression_mode": mode,
        "ros_distro": info.get("ros_distro"),
        "files": [f.name for f in files],
    }
    if mode == "message":
        src.zstd_payloads = {c.id for c in conns}

    # counts and times are the storage files' own (metadata.yaml is checked against them)
    extra_ids = iter(range(len(conns), 1 << 62))
    read: dict[int, RawMessages] = defaultdict(RawMessages)
    stored_counts: dict[int, int] = defaultdict(int)
    spans: list[tuple[int, int]] = []
    for file in files:
        stored, raw, span, notes = _read_storage(file, storage, mode == "file", want, extra_ids)
        src.warnings += [f"{file.name}: {note}" for note in notes]
        if span is not None:
            spans.append(span)
        for sc in stored:
            target = by_key.get((sc.topic, sc.msgtype)) or next(
                (c for c in conns if c.topic == sc.topic), None
            )
            if target is None:  # in the storage but not in metadata.yaml
                target = dataclasses.replace(sc, count=0)
                conns.append(target)
                by_key[(sc.topic, sc.msgtype)] = target
                note = f"topic {sc.topic!r} is in {file.name} but not in metadata.yaml"
                src.warnings.append(note)
            elif not target.schema_encoding and sc.schema_encoding:
                target.schema, target.schema_encoding = sc.schema, sc.schema_encoding
            stored_counts[target.id] += sc.count or 0
            if sc.id in raw:
                read[target.id].extend(raw[sc.id])
    differ = [
        f"{c.topic} ({c.count} in metadata.yaml, {stored_counts[c.id]} stored)"
        for c in conns
        if c.id < len(topics) and c.count != stored_counts[c.id]
    ]
    if differ:
        src.warnings.append(
            "metadata.yaml disagrees with the storage files on the message counts of "
            + "; ".join(differ)
            + "; the counts are the storage's"
        )
    for c in conns:
        c.count = stored_counts[c.id]
    if spans:
        src.start_ns, src.end_ns = min(a for a, _ in spans), max(b for _, b in spans)
        stated = (start, start + max(duration, 0)) if message_count else None
        if stated != (src.start_ns, src.end_ns):
            src.warnings.append(
                "metadata.yaml disagrees with the storage files on the time span "
                f"({stated} stated, {(src.start_ns, src.end_ns)} stored, ns); the span is "
                "the storage's"
            )
    if want is not None:
        src.raw = dict(read)
        src.read_counts = _read_counts(conns, read, want)
    return src


def _read_counts(conns: list[Conn], raw: dict[int, RawMessages], want: Want) -> dict[int, int]:
    return {c.id: len(raw.get(c.id, RawMessages())) for c in conns if want(c.topic) and c.supported}


def _unzstd(file: Path) -> bytes:
    """A zstd-compressed storage file (compression mode ``file``), expanded at most as far as
    the expansion limit allows (:func:`zstd_bounded`)."""
    data = file.read_bytes()
    return zstd_bounded(data, expansion_limit(len(data)), f"storage file {file.name}")


def _read_storage(
    file: Path, storage: str, compressed: bool, want: Want | None, ids: Iterator[int]
) -> tuple[list[Conn], dict[int, RawMessages], tuple[int, int] | None, list[str]]:
    """Connections (with the file's own counts), messages (none when ``want`` is None: a
    scan), the span of log times and the warnings of one storage file (zstd-decompressed
    first if ``compressed``)."""
    check_file(file)
    if storage == "mcap":
        if compressed:
            src = mcap_source(_unzstd(file), str(file), want)
        else:
            src = mcap_file_source(file, want)
        remap = {c.id: next(ids) for c in src.conns}
        for c in src.conns:
            c.id = remap[c.id]
        span = None if src.start_ns is None or src.end_ns is None else (src.start_ns, src.end_ns)
        return src.conns, {remap[k]: v for k, v in src.raw.items()}, span, src.warnings
    with ExitStack() as stack:
        if compressed:
            plain = Path(stack.enter_context(tempfile.TemporaryDirectory())) / file.stem
            plain.write_bytes(_unzstd(file))
            file = plain
        conns, raw, times = _sqlite_source(file, want, ids)
    stamps = [t for pair in times.values() for t in pair]
    return conns, raw, ((min(stamps), max(stamps)) if stamps else None), []


def _storage_only(path: Path, want: Want | None) -> Source:
    """One storage file without metadata.yaml: everything from the file itself."""
    check_file(path)
    if path.suffix == ".mcap":
        src = mcap_file_source(path, want)
        src.format = "rosbag2"
        src.metadata["storage_identifier"] = "mcap"
        return src
    conns, raw, times = _sqlite_source(path, want, iter(range(1 << 62)))
    src = Source(str(path), "rosbag2", conns, metadata={"storage_identifier": "sqlite3"})
    if stamps := [t for pair in times.values() for t in pair]:
        src.start_ns, src.end_ns = min(stamps), max(stamps)
    if want is not None:
        src.raw = raw
        src.read_counts = _read_counts(conns, raw, want)
    return src


# -- public API -------------------------------------------------------------------------------
def scan_rosbag2(path: str | os.PathLike[str]) -> RawLog:
    """Topics and counts of a rosbag2 bag: the storage files' own (their statistics, their
    tables), with a warning where ``metadata.yaml`` says other counts or another time span.
    Topics in any serialisation format are listed.

    ``path`` is the bag directory (or its ``metadata.yaml``); a single ``.db3``/``.mcap``
    storage file or a directory of them without metadata is read from the storage itself.

    Raises
    ------
    LogReadError
        Missing, not a rosbag2 bag, malformed metadata, missing or unreadable storage files,
        unsupported storage or compression.
    """

    def run() -> RawLog:
        return assemble(_rosbag2_source(Path(path), None), None, decode_topics=False)

    return guarded_read(path, run)


def read_rosbag2(
    path: str | os.PathLike[str],
    topics: Collection[str] | None = None,
    fields: Fields | None = None,
) -> RawLog:
    """Topics, counts and decoded series of a rosbag2 bag (all topics when ``topics`` is None).

    Messages are read from every storage file directly and attributed to the metadata's
    topics by topic name and type (not by QoS). Counts and times are the storage files' (a
    warning says so when ``metadata.yaml`` states others). Topics in a serialisation format
    other than CDR are not decoded (refused when nothing else was asked for).

    Raises
    ------
    LogReadError
        As :func:`scan_rosbag2`. Requested topics the bag does not have are named in a
        warning.
    """

    def run() -> RawLog:
        src = _rosbag2_source(Path(path), topic_filter(topics))
        check_topics(src, topics)
        check_encodings(src, topics)
        return assemble(src, topics, decode_topics=True, fields=fields)

    return guarded_read(path, run)
