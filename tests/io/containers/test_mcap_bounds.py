"""Every length a ROS container states is checked against the bytes there before anything is
sliced or allocated.

Each record-length and inner length field of an MCAP file (strings, byte arrays, maps,
chunk uncompressed and record sizes, index offsets, summary offsets, attachment lengths), the
CDR lengths inside messages, and every header/field/data length of a ROS 1 bag are set to a
huge value, a negative one read as unsigned, and one past the end of the file. The reader
must then give the records it can vouch for or raise the project's error naming the file (and,
for the MCAP reader, the record), never a MemoryError, an OverflowError or any other leak.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.errors import QuadlogError
from quadlog.io import read_raw, scan_raw, write_log
from quadlog.sim import load_scenario, simulate
from tests.io.containers.mcap_fields import Field, length_fields

runner = CliRunner()
# what a reader says when something it did not expect escaped it (quadlog/io/readers/ros.py
# _run): a bound that was not checked
LEAK = re.compile(
    r"MemoryError|OverflowError|struct\.error|IndexError|corrupt or unreadable file \("
)


def _rewrite(src: Path, dst: Path, **writer: object) -> Path:
    """``src`` (quadlog's own MCAP) written again by the mcap library with ``writer``'s
    options (no compression, no chunks, no summary, ...)."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with src.open("rb") as f, dst.open("wb") as o:
        w = Writer(o, **writer)  # type: ignore[arg-type]
        w.start(profile="ros2", library="bounds-test")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for s, c, m in make_reader(f).iter_messages():
            assert s is not None
            if s.id not in schemas:
                schemas[s.id] = w.register_schema(s.name, s.encoding, s.data)
            if c.id not in channels:
                channels[c.id] = w.register_channel(
                    c.topic, c.message_encoding, schemas[s.id], c.metadata
                )
            w.add_message(channels[c.id], m.log_time, m.data, m.publish_time, m.sequence)
        f.seek(0)
        reader = make_reader(f)
        for md in reader.iter_metadata():
            w.add_metadata(md.name, md.metadata)
        for a in reader.iter_attachments():
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        w.finish()  # type: ignore[no-untyped-call]
    return dst


def _zero_chunk_crcs(b: bytes) -> bytes:
    """``b`` with every chunk's CRC set to 0 ("not computed"): a changed length inside a
    chunk then reaches the record walk instead of failing the CRC first."""
    out = bytearray(b)
    pos = 8
    while pos + 9 <= len(out) - 8:
        n = int.from_bytes(out[pos + 1 : pos + 9], "little")
        if out[pos] == 0x06:
            out[pos + 9 + 24 : pos + 9 + 28] = bytes(4)
        pos += 9 + n
    return bytes(out)


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    from mcap.writer import CompressionType, IndexType

    d = tmp_path_factory.mktemp("bounds")
    run = simulate(load_scenario("hover"), "baseline", seed=1, duration=1.0)
    own = d / "own.mcap"
    write_log(run.log, own)
    bag = d / "own.bag"
    write_log(run.log, bag)
    plain = _rewrite(own, d / "plain.mcap", compression=CompressionType.NONE)
    plain.write_bytes(_zero_chunk_crcs(plain.read_bytes()))
    bare = {
        "index_types": IndexType.NONE,
        "repeat_channels": False,
        "repeat_schemas": False,
        "use_statistics": False,
        "use_summary_offsets": False,
    }
    flat = _rewrite(own, d / "flat.mcap", use_chunking=False, **bare)
    lz4 = _rewrite(own, d / "lz4.mcap", compression=CompressionType.LZ4, **bare)
    return {"own": own, "plain": plain, "flat": flat, "lz4": lz4, "bag": bag}


def _values(field: Field, data: bytes) -> Iterator[tuple[str, int]]:
    width = field[4]
    cur = int.from_bytes(data[field[3] : field[3] + width], "little")
    yield "huge", (1 << (8 * width)) - 1
    if width == 8:
        yield "negative", 1 << 63
    yield "past the end", (cur + len(data)) & ((1 << (8 * width)) - 1)


def _one_each(fields: list[Field]) -> list[Field]:
    seen: set[tuple[str, str]] = set()
    out = []
    for f in fields:
        if (f[0], f[2]) not in seen:
            seen.add((f[0], f[2]))
            out.append(f)
    return out


def _outcome(fn: Callable[[Path], object], p: Path) -> str:
    """'' when read, else the error line (which must be the project's and name the file)."""
    try:
        fn(p)
    except QuadlogError as err:
        line = str(err)
        assert line.startswith(f"{p}: "), line
        assert "\n" not in line and not LEAK.search(line), line
        return line
    return ""


@pytest.mark.parametrize("variant", ["plain", "flat", "lz4"])
def test_every_mcap_length_field_is_bounded(
    files: dict[str, Path], tmp_path: Path, variant: str
) -> None:
    base = files[variant].read_bytes()
    fields = _one_each(length_fields(base))
    inner = {"Chunk"} if variant == "lz4" else {"Channel", "Schema"}  # lz4: inside chunks
    assert {f[0] for f in fields} >= {"Header", "Footer", *inner}
    if variant == "plain":  # the records inside chunks are walked as well
        assert {"Message in a chunk", "Schema in a chunk", "ChunkIndex"} <= {f[0] for f in fields}
    refused = 0
    for field in fields:
        for what, value in _values(field, base):
            bad = bytearray(base)
            bad[field[3] : field[3] + field[4]] = value.to_bytes(field[4], "little")
            p = tmp_path / "bad.mcap"
            p.write_bytes(bytes(bad))
            # scanning opens the file as reading does; the summary's bad lengths are seen
            # by both, the data section's by the read
            line = _outcome(read_raw if field[0] != "Footer" else scan_raw, p)
            if line:
                refused += 1
                # the hand-written reader names the record (its type and offset)
                assert re.search(r"record|chunk|MCAP|summary", line), (field, what, line)
    assert refused  # (what a summary or a CRC makes redundant may be read past, correctly)


def test_a_bad_mcap_length_is_one_line_on_the_command_line(files: dict[str, Path]) -> None:
    """Without a summary every record is walked: each bad length is one line, exit 2."""
    base = files["flat"].read_bytes()
    fields = {(f[0], f[2]): f for f in length_fields(base)}
    for key, expected in [
        (("Schema", "name"), "Schema record at offset {at}: a string of 4294967295 bytes"),
        (("Channel", "topic"), "Channel record at offset {at}: a string of 4294967295 bytes"),
        (("Metadata", "metadata"), "Metadata record at offset {at}: a map of 4294967295 bytes"),
        (("Message", "record_length"), "file is truncated"),
    ]:
        f = fields[key]
        bad = bytearray(base)
        bad[f[3] : f[3] + f[4]] = b"\xff" * f[4]
        p = files["flat"].with_name(f"{key[0]}-{key[1]}.mcap")
        p.write_bytes(bytes(bad))
        res = runner.invoke(app, ["info", str(p)])
        lines = [x for x in res.stderr.splitlines() if x.strip()]
        if key[1] == "record_length":  # a cut stream: read up to it, said in a warning
            assert res.exit_code == 0 and expected in res.output, res.output
            continue
        assert res.exit_code == 2 and len(lines) == 1, res.output
        assert lines[0].startswith(f"quadlog: error: {p}: cannot read log: "), lines[0]
        assert expected.format(at=f[1]) in lines[0], lines[0]


def test_a_chunk_that_claims_more_than_its_bytes_can_hold(
    files: dict[str, Path], tmp_path: Path
) -> None:
    base = files["lz4"].read_bytes()
    chunk = next(f for f in length_fields(base) if f[:3:2] == ("Chunk", "uncompressed_size"))
    bad = bytearray(base)
    bad[chunk[3] : chunk[3] + 8] = struct.pack("<Q", 1 << 40)
    p = tmp_path / "claims.mcap"
    p.write_bytes(bytes(bad))
    res = runner.invoke(app, ["info", str(p)])
    lines = [x for x in res.stderr.splitlines() if x.strip()]
    assert res.exit_code in (0, 2), res.output
    text = res.output if res.exit_code == 0 else lines[0]
    assert f"chunk at offset {chunk[1]} states {1 << 40} uncompressed bytes" in text, text


def _messages(b: bytes) -> dict[str, int]:
    """Topic -> file offset of the payload of its first Message record (an unchunked file)."""
    topics: dict[int, str] = {}
    first: dict[str, int] = {}
    for rec, at, _, _, _ in length_fields(b):
        if rec == "Channel" and b[at] == 0x04:
            cid = struct.unpack_from("<H", b, at + 9)[0]
            n = struct.unpack_from("<I", b, at + 13)[0]
            topics[cid] = b[at + 17 : at + 17 + n].decode()
        elif rec == "Message":
            topic = topics[struct.unpack_from("<H", b, at + 9)[0]]
            first.setdefault(topic, at + 9 + 22)
    return first


@pytest.mark.parametrize(
    "topic", ["/quadlog/pose", "/quadlog/rotor_speeds", "/quadlog/setpoint", "/quadlog/imu"]
)
def test_cdr_lengths_inside_a_message_are_bounded(
    files: dict[str, Path], tmp_path: Path, topic: str
) -> None:
    """Each aligned u32 of a message's CDR (string lengths, sequence counts, and the numbers
    between them) set to 0xFFFFFFFF: the fast walk and the general decoder both stop at the
    message's end."""
    base = files["flat"].read_bytes()
    start = _messages(base)[topic]
    n = struct.unpack_from("<Q", base, start - 22 - 8)[0] - 22
    p = tmp_path / "cdr.mcap"
    for off in range(4, min(n, 160) - 3, 4):
        bad = bytearray(base)
        bad[start + off : start + off + 4] = b"\xff" * 4
        p.write_bytes(bytes(bad))
        _outcome(lambda q: read_raw(q, [topic]), p)


def _bag_fields(b: bytes) -> list[tuple[int, str, int]]:
    """(op, which length, offset) of a ROS 1 bag's header, field and data lengths."""
    out = []
    pos = 13  # after "#ROSBAG V2.0\n"
    while pos + 4 <= len(b):
        hl = struct.unpack_from("<I", b, pos)[0]
        header = b[pos + 4 : pos + 4 + hl]
        op, q, names = -1, 0, []
        while q + 4 <= hl:
            fl = struct.unpack_from("<I", header, q)[0]
            name, _, value = header[q + 4 : q + 4 + fl].partition(b"=")
            if name == b"op":
                op = value[0]
            names.append((name.decode(), pos + 4 + q))
            q += 4 + fl
        out += [(op, f"field {n}", at) for n, at in names]
        out += [(op, "header length", pos), (op, "data length", pos + 4 + hl)]
        pos += 8 + hl + struct.unpack_from("<I", b, pos + 4 + hl)[0]
    return out


def test_every_bag_length_field_is_bounded(files: dict[str, Path], tmp_path: Path) -> None:
    base = files["bag"].read_bytes()
    fields = _bag_fields(base)
    seen: set[tuple[int, str]] = set()
    refused = 0
    for op, which, at in fields:
        if (op, which) in seen:
            continue
        seen.add((op, which))
        cur = struct.unpack_from("<I", base, at)[0]
        for value in (0xFFFFFFFF, 0x80000000, (cur + len(base)) & 0xFFFFFFFF):
            bad = bytearray(base)
            bad[at : at + 4] = struct.pack("<I", value)
            p = tmp_path / "bad.bag"
            p.write_bytes(bytes(bad))
            for fn in (scan_raw, read_raw):
                refused += bool(_outcome(fn, p))
    assert {op for op, _ in seen} >= {3, 4, 5, 6, 7}  # header, index, chunk, info, connection
    assert refused > len(seen)
