"""The MCAP conformance suite's files (foxglove/mcap ``tests/conformance/data``), byte for byte.

The shared copy (``../shared/data/mcap_conformance``) holds each ``.json`` (the records a
conforming reader must yield) but the ``.mcap`` files only as Git-LFS pointers (``oid
sha256:...``, ``size N``). :func:`suite_file` gives the real bytes: the file itself when it is
an MCAP, else the records of its JSON serialised again as the suite's writer laid them out
(the features in its name: ``ch`` one uncompressed chunk for the data section's schemas,
channels and messages, ``mx`` its message indexes after it, ``pad`` three extra bytes
``01 ff ff`` at the end of every record outside the chunk that may carry them), checked
against the pointer's SHA-256 and size, so the bytes are the suite's own, not an approximation.
"""

from __future__ import annotations

import hashlib
import json
import re
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

MAGIC = b"\x89MCAP0\r\n"
OPCODES = {
    "Header": 0x01,
    "Footer": 0x02,
    "Schema": 0x03,
    "Channel": 0x04,
    "Message": 0x05,
    "Chunk": 0x06,
    "MessageIndex": 0x07,
    "ChunkIndex": 0x08,
    "Attachment": 0x09,
    "AttachmentIndex": 0x0A,
    "Statistics": 0x0B,
    "Metadata": 0x0C,
    "MetadataIndex": 0x0D,
    "SummaryOffset": 0x0E,
    "DataEnd": 0x0F,
}
UNPADDED = {"Footer", "Message", "Chunk", "DataEnd"}
PAD = b"\x01\xff\xff"


@dataclass(frozen=True)
class Expected:
    """What a conforming reader yields from one suite file."""

    features: list[str]
    records: list[dict[str, Any]]

    def of_type(self, kind: str) -> list[dict[str, Any]]:
        return [dict(r["fields"]) for r in self.records if r["type"] == kind]

    def data_section(self) -> list[tuple[str, dict[str, Any]]]:
        out = []
        for r in self.records:
            if r["type"] == "DataEnd":
                break
            out.append((r["type"], dict(r["fields"])))
        return out


def load_expected(json_path: Path) -> Expected:
    d = json.loads(json_path.read_text())
    return Expected(list(d["meta"]["variant"]["features"]), list(d["records"]))


def _s(text: str) -> bytes:
    b = text.encode()
    return struct.pack("<I", len(b)) + b


def _b(values: list[str]) -> bytes:
    return bytes(int(v) for v in values)


def _smap(m: dict[str, str]) -> bytes:
    body = b"".join(_s(k) + _s(v) for k, v in m.items())
    return struct.pack("<I", len(body)) + body


def _imap(m: dict[str, str], value: str = "<Q") -> bytes:
    body = b"".join(struct.pack("<H", int(k)) + struct.pack(value, int(v)) for k, v in m.items())
    return struct.pack("<I", len(body)) + body


def _body(kind: str, f: dict[str, Any]) -> bytes:
    u = int
    if kind == "Header":
        return _s(f["profile"]) + _s(f["library"])
    if kind == "Footer":
        return struct.pack(
            "<QQI", u(f["summary_start"]), u(f["summary_offset_start"]), u(f["summary_crc"])
        )
    if kind == "Schema":
        data = _b(f["data"])
        return (
            struct.pack("<H", u(f["id"]))
            + _s(f["name"])
            + _s(f["encoding"])
            + struct.pack("<I", len(data))
            + data
        )
    if kind == "Channel":
        return (
            struct.pack("<HH", u(f["id"]), u(f["schema_id"]))
            + _s(f["topic"])
            + _s(f["message_encoding"])
            + _smap(f["metadata"])
        )
    if kind == "Message":
        return struct.pack(
            "<HIQQ", u(f["channel_id"]), u(f["sequence"]), u(f["log_time"]), u(f["publish_time"])
        ) + _b(f["data"])
    if kind == "Attachment":
        data = _b(f["data"])
        fields = (
            struct.pack("<QQ", u(f["log_time"]), u(f["create_time"]))
            + _s(f["name"])
            + _s(f["media_type"])
            + struct.pack("<Q", len(data))
            + data
        )
        return fields + struct.pack("<I", zlib.crc32(fields))
    if kind == "AttachmentIndex":
        return (
            struct.pack(
                "<QQQQQ",
                u(f["offset"]),
                u(f["length"]),
                u(f["log_time"]),
                u(f["create_time"]),
                u(f["data_size"]),
            )
            + _s(f["name"])
            + _s(f["media_type"])
        )
    if kind == "Metadata":
        return _s(f["name"]) + _smap(f["metadata"])
    if kind == "MetadataIndex":
        return struct.pack("<QQ", u(f["offset"]), u(f["length"])) + _s(f["name"])
    if kind == "Statistics":
        return struct.pack(
            "<QHIIIIQQ",
            u(f["message_count"]),
            u(f["schema_count"]),
            u(f["channel_count"]),
            u(f["attachment_count"]),
            u(f["metadata_count"]),
            u(f["chunk_count"]),
            u(f["message_start_time"]),
            u(f["message_end_time"]),
        ) + _imap(f["channel_message_counts"])
    if kind == "ChunkIndex":
        return (
            struct.pack(
                "<QQQQ",
                u(f["message_start_time"]),
                u(f["message_end_time"]),
                u(f["chunk_start_offset"]),
                u(f["chunk_length"]),
            )
            + _imap(f["message_index_offsets"])
            + struct.pack("<Q", u(f["message_index_length"]))
            + _s(f["compression"])
            + struct.pack("<QQ", u(f["compressed_size"]), u(f["uncompressed_size"]))
        )
    if kind == "SummaryOffset":
        return struct.pack("<BQQ", u(f["group_opcode"]), u(f["group_start"]), u(f["group_length"]))
    if kind == "DataEnd":
        return struct.pack("<I", u(f["data_section_crc"]))
    raise ValueError(f"record type {kind!r}")


def _record(kind: str, f: dict[str, Any], pad: bool) -> bytes:
    body = _body(kind, f) + (PAD if pad and kind not in UNPADDED else b"")
    return struct.pack("<BQ", OPCODES[kind], len(body)) + body


def serialise(expected: Expected) -> bytes:
    """The suite file whose reader output is ``expected`` (see the module docstring)."""
    pad = "pad" in expected.features
    chunked = "ch" in expected.features
    out = bytearray(MAGIC)
    chunk = bytearray()
    times: list[int] = []
    indexes: dict[int, list[tuple[int, int]]] = {}
    in_data = True
    for r in expected.records:
        kind, f = r["type"], dict(r["fields"])
        if kind == "DataEnd":
            if chunk:
                out += _chunk(chunk, times, indexes, pad, "mx" in expected.features)
            in_data = False
        elif chunked and in_data and kind in ("Schema", "Channel", "Message"):
            if kind == "Message":
                times.append(int(f["log_time"]))
                entries = indexes.setdefault(int(f["channel_id"]), [])
                entries.append((int(f["log_time"]), len(chunk)))
            chunk += _record(kind, f, pad=False)  # the suite pads no record in a chunk
            continue
        out += _record(kind, f, pad)
    out += MAGIC
    return bytes(out)


def _chunk(
    records: bytearray,
    times: list[int],
    indexes: dict[int, list[tuple[int, int]]],
    pad: bool,
    message_indexes: bool,
) -> bytes:
    body = (
        struct.pack("<QQQI", min(times), max(times), len(records), zlib.crc32(records))
        + _s("")
        + struct.pack("<Q", len(records))
        + bytes(records)
    )
    out = struct.pack("<BQ", OPCODES["Chunk"], len(body)) + body
    if message_indexes:
        for cid, entries in indexes.items():
            ib = struct.pack("<HI", cid, 16 * len(entries)) + b"".join(
                struct.pack("<QQ", t, o) for t, o in entries
            )
            ib += PAD if pad else b""
            out += struct.pack("<BQ", OPCODES["MessageIndex"], len(ib)) + ib
    return out


_POINTER = re.compile(
    rb"^version https://git-lfs\.github\.com/spec/v1\noid sha256:([0-9a-f]{64})"
    rb"\nsize (\d+)\n"
)


def suite_file(mcap_path: Path, out_dir: Path) -> Path:
    """The suite's real file for ``mcap_path``: itself, or rebuilt into ``out_dir`` and checked
    against its Git-LFS pointer (AssertionError when the rebuilt bytes differ)."""
    head = mcap_path.read_bytes()
    if head.startswith(MAGIC):
        return mcap_path
    m = _POINTER.match(head)
    assert m is not None, f"{mcap_path} is neither an MCAP file nor a Git-LFS pointer"
    data = serialise(load_expected(mcap_path.with_suffix(".json")))
    digest = hashlib.sha256(data).hexdigest()
    assert (digest, len(data)) == (m.group(1).decode(), int(m.group(2))), (
        f"{mcap_path.name}: rebuilt {len(data)} bytes (sha256 {digest[:12]}) differ from the "
        f"suite's file ({m.group(2).decode()} bytes, sha256 {m.group(1).decode()[:12]})"
    )
    out = out_dir / mcap_path.name
    out.write_bytes(data)
    return out
