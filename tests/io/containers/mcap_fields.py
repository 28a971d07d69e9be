"""Where the length fields of an MCAP file are: a plain walk of its records (and of the records
inside uncompressed chunks), for tests that set a length to a bad value.

Each field is ``(record name, record offset, field name, field offset, width)``; the widths
are the MCAP specification's (u32 string/byte-array/map lengths, u64 record, records,
attachment data and size fields).
"""

from __future__ import annotations

import struct

from quadlog.io.containers._roscommon import MCAP_MAGIC, OP_NAMES

__all__ = ["MCAP_MAGIC", "Field", "length_fields"]

Field = tuple[str, int, str, int, int]
NAMES = OP_NAMES  # the opcodes' names, as the reader says them


def _u32(b: bytes, p: int) -> int:
    return int(struct.unpack_from("<I", b, p)[0])


def _u64(b: bytes, p: int) -> int:
    return int(struct.unpack_from("<Q", b, p)[0])


def _strings(b: bytes, p: int, names: list[str], name: str, at: int, out: list[Field]) -> int:
    for n in names:
        out.append((name, at, n, p, 4))
        p += 4 + _u32(b, p)
    return p


def _record_fields(b: bytes, op: int, at: int, body: int, out: list[Field]) -> None:
    name = NAMES.get(op, "unknown")
    if op == 0x01:
        _strings(b, body, ["profile", "library"], name, at, out)
    elif op == 0x03:
        _strings(b, body + 2, ["name", "encoding", "data"], name, at, out)
    elif op == 0x04:
        _strings(b, body + 4, ["topic", "message_encoding", "metadata"], name, at, out)
    elif op == 0x06:
        out.append((name, at, "uncompressed_size", body + 16, 8))
        p = _strings(b, body + 28, ["compression"], name, at, out)
        out.append((name, at, "records_length", p, 8))
    elif op == 0x07:
        out.append((name, at, "records", body + 2, 4))
    elif op == 0x08:
        out.append((name, at, "chunk_start_offset", body + 16, 8))
        out.append((name, at, "chunk_length", body + 24, 8))
        out.append((name, at, "message_index_offsets", body + 32, 4))
        p = body + 36 + _u32(b, body + 32)
        out.append((name, at, "message_index_length", p, 8))
        p = _strings(b, p + 8, ["compression"], name, at, out)
        out.append((name, at, "compressed_size", p, 8))
        out.append((name, at, "uncompressed_size", p + 8, 8))
    elif op == 0x09:
        p = _strings(b, body + 16, ["name", "media_type"], name, at, out)
        out.append((name, at, "data_length", p, 8))
    elif op == 0x0A:
        out.append((name, at, "offset", body, 8))
        out.append((name, at, "length", body + 8, 8))
        out.append((name, at, "data_size", body + 32, 8))
        _strings(b, body + 40, ["name", "media_type"], name, at, out)
    elif op == 0x0B:
        out.append((name, at, "channel_message_counts", body + 42, 4))
    elif op == 0x0C:
        _strings(b, body, ["name", "metadata"], name, at, out)
    elif op == 0x0D:
        out.append((name, at, "offset", body, 8))
        out.append((name, at, "length", body + 8, 8))
        _strings(b, body + 16, ["name"], name, at, out)
    elif op == 0x0E:
        out.append((name, at, "group_start", body + 1, 8))
        out.append((name, at, "group_length", body + 9, 8))
    elif op == 0x02:
        out.append((name, at, "summary_start", body, 8))
        out.append((name, at, "summary_offset_start", body + 8, 8))


def length_fields(b: bytes) -> list[Field]:
    """Every record-length and inner length field of the MCAP image ``b``."""
    out: list[Field] = []
    pos = len(MCAP_MAGIC)
    end = len(b) - len(MCAP_MAGIC)
    while pos + 9 <= end:
        op = b[pos]
        n = _u64(b, pos + 1)
        out.append((NAMES.get(op, "unknown"), pos, "record_length", pos + 1, 8))
        _record_fields(b, op, pos, pos + 9, out)
        if op == 0x06:  # the records of an uncompressed chunk are in the file as they are
            p = pos + 9 + 28
            comp_len = _u32(b, p)
            comp = b[p + 4 : p + 4 + comp_len]
            p += 4 + comp_len
            records = _u64(b, p)
            if comp == b"":
                q, qend = p + 8, p + 8 + records
                while q + 9 <= qend:
                    iop = b[q]
                    inner = NAMES.get(iop, "unknown") + " in a chunk"
                    out.append((inner, q, "record_length", q + 1, 8))
                    _record_fields(b, iop, q, q + 9, out)
                    q += 9 + _u64(b, q + 1)
        pos += 9 + n
    return out
