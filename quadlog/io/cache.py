"""A cache of aligned logs, so that opening the same log again costs almost nothing.

Entries are FlightLogs as uncompressed Arrow IPC files (memory-mapped on load, so reopening
costs little more than reading the metadata) in the user's cache directory
(``$QUADLOG_CACHE_DIR``, else ``$XDG_CACHE_HOME/quadlog``, else ``~/.cache/quadlog``), never
beside the user's log.

Freshness: the key is a fingerprint of the log plus everything that shapes the result (topic
map, alignment settings, mass, quadlog's version and a hash of its code,
:func:`quadlog._version.code_version`). The fingerprint is the XXH3-128 hash of the whole
content of the file (of every file, for a rosbag2 directory) with its name, size and
modification time: any changed byte, even with the size and time kept, gives another key, and
so does ``touch``. XXH3 hashes several GB/s, so a one-hour log costs a fraction of a second.

Integrity: each entry ``KEY.arrow`` has a checksum beside it (``KEY.arrow.xxh3``, the XXH3-128
of the entry's bytes), checked on every load; an entry that fails it (damaged, or rewritten by
hand) is removed and the log is read again from its source. Entries are written atomically.

Privacy: the folder is used only when it is one the user owns with mode 0700 (checked with
``lstat``: a directory, not a symlink, not writable by group or others; created so when
absent), else there is no cache at all: an entry another local user could plant would be read
as the user's flight log.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Mapping
from pathlib import Path

import xxhash

from quadlog._private_dir import private_dir
from quadlog._version import code_version
from quadlog.model.flightlog import FlightLog

__all__ = ["cache_dir", "cache_key", "fingerprint", "load_cached", "store_cached"]

_READ = 8 * 1024 * 1024


def cache_dir() -> Path:
    env = os.environ.get("QUADLOG_CACHE_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "quadlog"


def _hash_file(p: Path, h: xxhash.xxh3_128, name: str) -> None:
    with p.open("rb") as fh:
        st = os.fstat(fh.fileno())
        h.update(f"{name}:{st.st_size}:{st.st_mtime_ns};".encode("utf-8", "surrogateescape"))
        buf = bytearray(_READ)
        view = memoryview(buf)
        while n := fh.readinto(buf):
            h.update(view[:n])


def _digest_of(p: Path) -> str:
    h = xxhash.xxh3_128()
    with p.open("rb") as fh:
        buf = bytearray(_READ)
        view = memoryview(buf)
        while n := fh.readinto(buf):
            h.update(view[:n])
    return str(h.hexdigest())


def fingerprint(path: str | os.PathLike[str]) -> str:
    """Content fingerprint of a file, or of every file in a directory (rosbag2): XXH3-128 of
    each file's name, size, modification time and whole content."""
    p = Path(path)
    h = xxhash.xxh3_128()
    if p.is_dir():
        for f in sorted(f for f in p.rglob("*") if f.is_file()):
            _hash_file(f, h, f.relative_to(p).as_posix())
    else:
        _hash_file(p, h, p.name)
    return str(h.hexdigest())


def cache_key(path: str | os.PathLike[str], settings: Mapping[str, object]) -> str:
    h = xxhash.xxh3_128()
    h.update(fingerprint(path).encode())
    h.update(json.dumps(settings, sort_keys=True, default=str).encode())
    h.update(code_version().encode())
    return str(h.hexdigest())


def _entry(key: str) -> Path:
    return cache_dir() / f"{key}.arrow"


def _checksum_file(entry: Path) -> Path:
    return entry.with_name(entry.name + ".xxh3")


def _drop(entry: Path) -> None:
    for f in (entry, _checksum_file(entry)):
        with contextlib.suppress(OSError):
            f.unlink()


def load_cached(key: str) -> FlightLog | None:
    """The cached log for ``key``, or None (a damaged entry is removed and ignored)."""
    import pyarrow as pa

    from quadlog.io.containers.tabular import float64_values
    from quadlog.model.flightlog import LogMeta

    p = _entry(key)
    try:
        if not private_dir(p.parent, create=False) or not p.is_file():
            return None
    except OSError:  # a cache directory the user cannot enter: no cache
        return None
    try:
        expected = _checksum_file(p).read_text(encoding="ascii").strip()
        # the bytes checked are the bytes parsed: one map of the entry for both (it stays
        # open while the arrays use it, and is closed when they are collected)
        data = pa.memory_map(str(p), "r").read_buffer()
        if str(xxhash.xxh3_128(memoryview(data)).hexdigest()) != expected:
            _drop(p)
            return None
        table = pa.ipc.open_file(data).read_all()
        meta = LogMeta.from_dict(json.loads((table.schema.metadata or {})[b"quadlog"]))
        cols = {
            n: float64_values(c) for n, c in zip(table.column_names, table.columns, strict=True)
        }
        return FlightLog.from_validated(cols, meta, source=str(meta.extra.get("source", "")))
    except Exception:
        _drop(p)
        return None


def store_cached(key: str, log: FlightLog) -> None:
    """Store ``log`` under ``key``; a cache that cannot be written is silently skipped."""
    import pyarrow as pa

    from quadlog.io.atomic import atomic_output
    from quadlog.io.writers.tabular import float64_array

    d = cache_dir()
    try:
        if not private_dir(d):
            return
        schema = pa.schema(
            [pa.field(n, pa.float64(), nullable=False) for n in log.columns],
            metadata={"quadlog": log.meta.to_json()},
        )
        table = pa.Table.from_arrays([float64_array(log[n]) for n in log.columns], schema=schema)
        entry = _entry(key)
        with atomic_output(entry) as tmp:
            with pa.OSFile(str(tmp), "wb") as sink, pa.ipc.new_file(sink, schema) as writer:
                writer.write_table(table)
            # the checksum first: killed between the two renames, the old entry fails it
            with atomic_output(_checksum_file(entry)) as tmp_sum:
                tmp_sum.write_text(_digest_of(tmp) + "\n", encoding="ascii")
    except Exception:
        return
