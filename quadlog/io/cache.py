"""A cache of aligned logs, so that opening the same log again costs almost nothing.

Entries are FlightLogs as uncompressed Arrow IPC files (memory-mapped on load, so reopening
costs little more than reading the metadata) in the user's cache directory
(``$QUADLOG_CACHE_DIR``, else
``$XDG_CACHE_HOME/quadlog``, else ``~/.cache/quadlog``), never beside the user's log. The key
is a fingerprint of the file's content plus everything that shapes the result (topic map,
alignment settings, mass, quadlog version). The fingerprint hashes the size and sampled
blocks of the content (the first and last MiB and 16 blocks of 64 KiB spread over the file):
any append, truncation or rewrite of a log format with a summary or index at its end changes
it, without reading a large log in full. Entries are written atomically.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

from quadlog._version import software_version
from quadlog.model.flightlog import FlightLog

__all__ = ["cache_dir", "cache_key", "fingerprint", "load_cached", "store_cached"]

_BLOCK = 64 * 1024
_EDGE = 1024 * 1024


def cache_dir() -> Path:
    env = os.environ.get("QUADLOG_CACHE_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "quadlog"


def _file_digest(p: Path, h: Any) -> None:
    size = p.stat().st_size
    h.update(f"{p.name}:{size};".encode())
    with p.open("rb") as fh:
        if size <= 2 * _EDGE + 16 * _BLOCK:
            h.update(fh.read())
            return
        h.update(fh.read(_EDGE))
        for i in range(16):
            fh.seek(_EDGE + (size - 2 * _EDGE) * i // 16)
            h.update(fh.read(_BLOCK))
        fh.seek(size - _EDGE)
        h.update(fh.read(_EDGE))


def fingerprint(path: str | os.PathLike[str]) -> str:
    """Content fingerprint of a file or of every file in a directory (rosbag2)."""
    p = Path(path)
    h = hashlib.blake2b(digest_size=20)
    files = sorted(f for f in p.rglob("*") if f.is_file()) if p.is_dir() else [p]
    for f in files:
        _file_digest(f, h)
    return h.hexdigest()


def cache_key(path: str | os.PathLike[str], settings: dict[str, Any]) -> str:
    h = hashlib.blake2b(digest_size=20)
    h.update(fingerprint(path).encode())
    h.update(json.dumps(settings, sort_keys=True, default=str).encode())
    h.update(software_version().encode())
    return h.hexdigest()


def _entry(key: str) -> Path:
    return cache_dir() / f"{key}.arrow"


def load_cached(key: str) -> FlightLog | None:
    """The cached log for ``key``, or None (a damaged entry is removed and ignored)."""
    import pyarrow as pa

    from quadlog.model.flightlog import LogMeta

    p = _entry(key)
    if not p.is_file():
        return None
    try:
        # the map stays open while the arrays use it (closed when they are collected)
        table = pa.ipc.open_file(pa.memory_map(str(p), "r")).read_all()
        meta = LogMeta.from_dict(json.loads((table.schema.metadata or {})[b"quadlog"]))
        cols = {
            n: (c.chunk(0).to_numpy(zero_copy_only=True) if c.num_chunks == 1 else c.to_numpy())
            for n, c in zip(table.column_names, table.columns, strict=True)
        }
        return FlightLog.from_validated(cols, meta, source=str(meta.extra.get("source", "")))
    except Exception:
        p.unlink(missing_ok=True)
        return None


def store_cached(key: str, log: FlightLog) -> None:
    """Store ``log`` under ``key``; a cache that cannot be written is silently skipped."""
    import pyarrow as pa

    from quadlog.io.atomic import atomic_output

    d = cache_dir()
    try:
        d.mkdir(parents=True, exist_ok=True)
        schema = pa.schema(
            [pa.field(n, pa.float64(), nullable=False) for n in log.columns],
            metadata={"quadlog": log.meta.to_json()},
        )
        table = pa.Table.from_arrays([pa.array(log[n]) for n in log.columns], schema=schema)
        with (
            atomic_output(_entry(key)) as tmp,
            pa.OSFile(str(tmp), "wb") as sink,
            pa.ipc.new_file(sink, schema) as writer,
        ):
            writer.write_table(table)
    except Exception:
        return
