"""Memory bounded by the input: compressed chunks that expand far beyond their size (built
here, a few KB each) are refused in one line before they are decompressed, and the command
that meets one stays under 1 GB (the child process's peak resident memory, ``ru_maxrss``).

Each command runs in a child of its own (forked from a process that imported the CLI once:
``tests/children.py``) with an address-space limit well above 1 GB (so a regression fails the
test by a MemoryError, not by taking the machine's memory).
"""

from __future__ import annotations

import bz2
import struct
from collections.abc import Callable
from pathlib import Path

import pytest

from quadlog.io.containers._roscommon import DEFAULT_MAX_EXPANSION
from quadlog.io.raw import MAX_EXPANSION_ENV
from tests.children import QuadlogServer

GB = 10**9
ZEROS = b"\0" * (1 << 20)
Measured = Callable[..., tuple[int, str, int]]


@pytest.fixture
def run_measured(quadlog_child: QuadlogServer) -> Measured:
    """(exit code, stderr, peak resident bytes) of ``python -m quadlog ARGS`` in a child: the
    peak of this very child (``wait4``), not of every child so far."""

    def run(*args: str, env: dict[str, str] | None = None) -> tuple[int, str, int]:
        done = quadlog_child.run(*args, env=env)
        return done.code, done.stderr, done.peak

    return run


def _one_line(err: str, path: Path, *needles: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert str(path) in lines[0] and all(n in lines[0] for n in needles), lines[0]
    return lines[0]


# -- ROS 1 bag --------------------------------------------------------------------------------
def _bag(path: Path, compression: str) -> Path:
    """A real bag (rosbags' writer) of 50 PoseStamped on /pose, one chunk of ``compression``."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    pose_t = store.types["geometry_msgs/msg/PoseStamped"]
    hdr_t, time_t = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    pt, q = store.types["geometry_msgs/msg/Point"], store.types["geometry_msgs/msg/Quaternion"]
    pose = store.types["geometry_msgs/msg/Pose"]
    w = Writer(path)
    if compression != "none":
        w.set_compression(getattr(Writer.CompressionFormat, compression.upper()))
    with w:
        conn = w.add_connection("/pose", "geometry_msgs/msg/PoseStamped", typestore=store)
        for i in range(50):
            ns = (i + 1) * 10_000_000
            msg = pose_t(
                header=hdr_t(seq=i, stamp=time_t(sec=0, nanosec=ns), frame_id="map"),
                pose=pose(position=pt(x=0.0, y=0.0, z=1.0), orientation=q(x=0, y=0, z=0, w=1)),
            )
            w.write(conn, ns, store.serialize_ros1(msg, "geometry_msgs/msg/PoseStamped"))
    return path


def _records(data: bytes, pos: int) -> tuple[dict[bytes, bytes], int, int, int]:
    """(header fields, header start, data start, next record) of the bag record at ``pos``."""
    (hlen,) = struct.unpack_from("<I", data, pos)
    fields: dict[bytes, bytes] = {}
    p = pos + 4
    while p < pos + 4 + hlen:
        (flen,) = struct.unpack_from("<I", data, p)
        name, _, value = data[p + 4 : p + 4 + flen].partition(b"=")
        fields[name] = value
        p += 4 + flen
    (dlen,) = struct.unpack_from("<I", data, p)
    return fields, pos + 4, p + 4, p + 4 + dlen


def _with_chunk(bag: Path, out: Path, payload: bytes, declared: int | None = None) -> Path:
    """``bag`` (one chunk) with the chunk's data replaced by ``payload`` (and its stated
    ``size`` by ``declared``); the bag header's ``index_pos`` follows the shift."""
    data = bytearray(bag.read_bytes())
    _, _, _, nxt = _records(bytes(data), 13)  # the bag header record
    index_pos_at = bytes(data).index(b"index_pos=") + len(b"index_pos=")
    chunk_at = nxt
    cf, hstart, dstart, cend = _records(bytes(data), chunk_at)
    assert cf[b"op"] == b"\x05"
    old = cend - dstart
    if declared is not None:
        size_at = bytes(data).index(b"size=", hstart) + len(b"size=")
        data[size_at : size_at + 4] = struct.pack("<I", declared)
    data[dstart - 4 : cend] = struct.pack("<I", len(payload)) + payload
    (index_pos,) = struct.unpack_from("<Q", data, index_pos_at)
    data[index_pos_at : index_pos_at + 8] = struct.pack("<Q", index_pos + len(payload) - old)
    out.write_bytes(bytes(data))
    return out


@pytest.fixture(scope="module")
def bz2_bomb() -> bytes:
    """96 bz2 streams of 64 MiB of zeros each: 6 GiB from about 4 KB."""
    c = bz2.BZ2Compressor()
    one = b"".join(c.compress(ZEROS) for _ in range(64)) + c.flush()
    return one * 96


def test_a_valid_bag_with_the_bounded_chunks_reads_as_before(tmp_path: Path) -> None:
    from quadlog.io import read_raw

    for compression in ("bz2", "lz4", "none"):
        bag = _bag(tmp_path / f"{compression}.bag", compression)
        log = read_raw(bag)
        assert [(t.topic, t.count) for t in log.topics] == [("/pose", 50)]
        assert len(log.series["/pose"]) == 50


def test_a_bz2_chunk_that_ignores_its_stated_size_is_refused_under_1_gb(
    bz2_bomb: bytes, tmp_path: Path, run_measured: Measured
) -> None:
    """6 GiB from a 10 KB bag (rosbags decompresses a chunk whole: this peaked at 6.3 GB).
    ``info`` lists the bag from its index without decompressing anything; ``identify`` must
    decompress it and refuses."""
    bag = _bag(tmp_path / "pose.bag", "bz2")
    bomb = _with_chunk(bag, tmp_path / "bomb.bag", bz2_bomb)
    assert bomb.stat().st_size < 20_000
    code, err, peak = run_measured("info", str(bomb))
    assert code == 0 and peak < GB, (code, err, peak)
    code, err, peak = run_measured("identify", str(bomb))
    assert code == 2
    _one_line(err, bomb, "chunk 1 of bomb.bag expands beyond the", "bytes it states")
    assert "no pose topic" not in err
    assert peak < GB, f"peak {peak / 1e6:.0f} MB"


def test_a_bz2_chunk_stating_4_gib_is_refused_before_it_is_decompressed(
    bz2_bomb: bytes, tmp_path: Path, run_measured: Measured
) -> None:
    bag = _bag(tmp_path / "pose.bag", "bz2")
    bomb = _with_chunk(bag, tmp_path / "bomb.bag", bz2_bomb, declared=(1 << 32) - 1)
    code, err, peak = run_measured("identify", str(bomb))
    assert code == 2
    _one_line(
        err,
        bomb,
        f"chunk 1 of bomb.bag expands beyond {DEFAULT_MAX_EXPANSION:g}x its size",
        f"{MAX_EXPANSION_ENV} or --max-expansion",
    )
    assert peak < GB


def test_an_lz4_chunk_that_ignores_its_stated_size_is_refused(
    tmp_path: Path, run_measured: Measured
) -> None:
    """LZ4 expands at most about 255 times, so its bomb is the stated size it ignores."""
    import lz4.frame

    bag = _bag(tmp_path / "pose.bag", "lz4")
    payload = lz4.frame.compress(ZEROS * 64)  # 64 MiB from about 260 KB
    bomb = _with_chunk(bag, tmp_path / "bomb.bag", payload)
    code, err, peak = run_measured("identify", str(bomb))
    assert code == 2
    _one_line(err, bomb, "chunk 1 of bomb.bag expands beyond the", "bytes it states")
    assert peak < GB


def test_the_expansion_limit_is_the_environment_s(
    bz2_bomb: bytes, tmp_path: Path, run_measured: Measured
) -> None:
    """The stated 4 GiB is checked when the bag is opened (info too): refused at the default
    limit, let through when the limit is raised past it (info then lists the bag from its
    index, decompressing nothing). A limit that is not a number is refused."""
    bag = _bag(tmp_path / "pose.bag", "bz2")
    bomb = _with_chunk(bag, tmp_path / "bomb.bag", bz2_bomb, declared=(1 << 32) - 1)
    code, err, _ = run_measured("info", str(bomb))
    assert code == 2
    _one_line(err, bomb, f"expands beyond {DEFAULT_MAX_EXPANSION:g}x its size")
    code, err, peak = run_measured("info", str(bomb), env={MAX_EXPANSION_ENV: "1e9"})
    assert code == 0 and peak < GB, err
    code, err, _ = run_measured("info", str(bag), env={MAX_EXPANSION_ENV: "many"})
    assert code == 2
    _one_line(err, bag, f"{MAX_EXPANSION_ENV}='many' is not a number of times")


# -- MCAP -------------------------------------------------------------------------------------
def _rec(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def _s(text: str) -> bytes:
    return struct.pack("<I", len(text)) + text.encode()


def _zstd_zeros(n_mib: int) -> bytes:
    import zstandard

    co = zstandard.ZstdCompressor(level=1).compressobj(size=n_mib << 20)
    return b"".join(co.compress(ZEROS) for _ in range(n_mib)) + co.flush()


def _mcap_bomb(path: Path, chunks: int) -> Path:
    """An MCAP (no summary) with a PoseStamped channel and ``chunks`` zstd chunks of 1 GiB of
    zeros each (their stated size), about 32 KB each on disk."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    text, _ = store.generate_msgdef("geometry_msgs/msg/PoseStamped", ros_version=2)
    data = _zstd_zeros(1024)
    out = b"\x89MCAP0\r\n" + _rec(0x01, _s("ros2") + _s("bomb"))
    out += _rec(
        0x03,
        struct.pack("<H", 1)
        + _s("geometry_msgs/msg/PoseStamped")
        + _s("ros2msg")
        + struct.pack("<I", len(text))
        + text.encode(),
    )
    out += _rec(0x04, struct.pack("<HH", 1, 1) + _s("/pose") + _s("cdr") + struct.pack("<I", 0))
    for _ in range(chunks):
        body = struct.pack("<QQQI", 0, 0, 1 << 30, 0) + _s("zstd")
        out += _rec(0x06, body + struct.pack("<Q", len(data)) + data)
    out += _rec(0x0F, struct.pack("<I", 0))
    out += _rec(0x02, struct.pack("<QQI", 0, 0, 0)) + b"\x89MCAP0\r\n"
    path.write_bytes(out)
    return path


@pytest.mark.parametrize(("chunks", "command"), [(3, "info"), (3, "identify"), (8, "identify")])
def test_zstd_chunks_of_1_gib_are_refused_under_1_gb(
    chunks: int, command: str, tmp_path: Path, run_measured: Measured
) -> None:
    bomb = _mcap_bomb(tmp_path / "bomb.mcap", chunks)
    assert bomb.stat().st_size < 300_000
    code, err, peak = run_measured(command, str(bomb))
    assert code == 2
    _one_line(err, bomb, f"expands beyond {DEFAULT_MAX_EXPANSION:g}x its size", "1073741824")
    assert "no pose topic" not in err
    assert peak < GB, f"peak {peak / 1e6:.0f} MB"


# -- ULog -------------------------------------------------------------------------------------
def _ulog(path: Path, *formats: str, subscribe: str) -> Path:
    """A ULog: header, flag bits, the format messages, one subscription (``A``) and one data
    message of the subscribed type."""

    def msg(typ: bytes, body: bytes) -> bytes:
        return struct.pack("<HB", len(body), typ[0]) + body

    out = b"ULog\x01\x12\x35\x01" + struct.pack("<Q", 1000)
    out += msg(b"B", bytes(40))
    for f in formats:
        out += msg(b"F", f.encode())
    out += msg(b"A", struct.pack("<BH", 0, 1) + subscribe.encode())
    out += msg(b"D", struct.pack("<HQ", 1, 2000) + bytes(8))
    path.write_bytes(out)
    return path


@pytest.mark.parametrize(
    ("formats", "said"),
    [
        (
            (
                "inner:uint64_t timestamp;uint8_t[65535] x;",
                "outer:uint64_t timestamp;inner[65535] y;",
            ),
            "ULog message type 'outer' expands beyond 100000 fields (nested arrays): the log is "
            "too large to read",
        ),
        (
            ("loop:uint64_t timestamp;loop[2] again;",),
            "not a readable ULog: message type 'loop' contains itself (loop -> loop)",
        ),
    ],
    ids=["nested-65535x65535", "contains-itself"],
)
def test_ulog_types_that_expand_without_bound_are_refused_under_1_gb(
    formats: tuple[str, ...], said: str, tmp_path: Path, run_measured: Measured
) -> None:
    """164 bytes whose nested struct arrays flatten to 4.3e9 fields (pyulog grew past 3.4 GB
    in 120 s), and a type that contains itself (RecursionError, exit 1)."""
    name = formats[-1].partition(":")[0]
    path = _ulog(tmp_path / "bomb.ulg", *formats, subscribe=name)
    assert path.stat().st_size < 300
    for command in ("info", "identify"):
        code, err, peak = run_measured(command, str(path))
        assert code == 2, err
        _one_line(err, path, said)
        assert peak < GB


# -- CSV --------------------------------------------------------------------------------------
def test_a_200_mb_csv_line_is_refused_under_1_gb(tmp_path: Path, run_measured: Measured) -> None:
    """One line of 200 MB (main held 7-11 copies of the text: 3.5-5.4 GB for 500 MB)."""
    from quadlog.io.containers.tabular import MAX_CSV_LINE

    path = tmp_path / "long.csv"
    with path.open("wb") as fh:
        fh.write(b"t,p_x,p_y,p_z,v_x,v_y,v_z,q_w,q_x,q_y,q_z\n0,0,0,0,0,0,0,1,0,0,0\n")
        fh.write(b"0.01," + b"1" * (200 * 10**6) + b"\n")
    for command in ("info", "identify"):
        code, err, peak = run_measured(command, str(path))
        assert code == 2
        _one_line(err, path, f"line 3 is longer than {MAX_CSV_LINE} bytes")
        assert peak < GB, f"peak {peak / 1e6:.0f} MB"


# -- rosbag2 ----------------------------------------------------------------------------------
def _rosbag2_poses(path: Path, mode: str) -> Path:
    """A rosbag2 bag (rosbags' writer, sqlite3) of 20 PoseStamped on /pose, zstd-compressed
    per message or per file."""
    from rosbags.rosbag2 import Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    T = store.types
    typ = "geometry_msgs/msg/PoseStamped"
    w = Writer(path, version=8)
    w.set_compression(getattr(CompressionMode, mode.upper()), CompressionFormat.ZSTD)
    with w:
        conn = w.add_connection("/pose", typ, typestore=store)
        for i in range(20):
            ns = (i + 1) * 10_000_000
            msg = T[typ](
                header=T["std_msgs/msg/Header"](
                    stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=ns), frame_id="map"
                ),
                pose=T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=1.0),
                    orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                ),
            )
            w.write(conn, ns, bytes(store.serialize_cdr(msg, typ)))
    return path


def test_a_rosbag2_message_that_expands_to_1_gib_is_refused_under_1_gb(
    tmp_path: Path, run_measured: Measured
) -> None:
    import sqlite3

    bag = _rosbag2_poses(tmp_path / "bag", "message")
    (db,) = bag.glob("*.db3")
    with sqlite3.connect(db) as con:
        con.execute("UPDATE messages SET data = ? WHERE id = 3", (_zstd_zeros(1024),))
    assert sum(f.stat().st_size for f in bag.iterdir()) < 200_000
    code, err, peak = run_measured("identify", str(bag))
    assert code == 2
    _one_line(err, bag, "a message of /pose expands beyond 67108864 bytes")
    assert peak < GB, f"peak {peak / 1e6:.0f} MB"


def test_a_rosbag2_storage_file_that_expands_to_1_gib_is_refused_under_1_gb(
    tmp_path: Path, run_measured: Measured
) -> None:
    bag = _rosbag2_poses(tmp_path / "bag", "file")
    (stored,) = [f for f in bag.iterdir() if f.name != "metadata.yaml"]
    stored.write_bytes(_zstd_zeros(1024))
    for command in ("info", "identify"):
        code, err, peak = run_measured(command, str(bag))
        assert code == 2
        _one_line(err, bag, f"storage file {stored.name} expands beyond 67108864 bytes")
        assert peak < GB, f"peak {peak / 1e6:.0f} MB"
