"""Names from a log are shown, never acted on: control characters in topic names (a terminal
would set its title or clear its screen) come out escaped from ``info``, and a refusal names
the damage that cost the pose topic before it says the topic is missing."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.io.errors import LogReadError, escape_controls
from quadlog.io.info import describe_source

HOSTILE = "/pose\x1b]0;owned\x07\x1b[2J\nnext\u2028\u202e"
SHOWN = "/pose\\u001b]0;owned\\u0007\\u001b[2J\\u000anext\\u2028\\u202e"


def _mcap(path: Path, topic: str, summary: bool = True) -> Path:
    """A real MCAP (mcap's writer) of 20 PoseStamped on ``topic``, chunks of 1 KB."""
    from mcap.writer import CompressionType, IndexType, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    typ = "geometry_msgs/msg/PoseStamped"
    T = store.types
    text, _ = store.generate_msgdef(typ, ros_version=2)
    with path.open("wb") as fh:
        opts: dict[str, object] = {}
        if not summary:
            opts = {
                "repeat_channels": False,
                "repeat_schemas": False,
                "use_statistics": False,
                "use_summary_offsets": False,
                "index_types": IndexType.NONE,
            }
        w = Writer(fh, compression=CompressionType.NONE, chunk_size=1024, **opts)  # type: ignore[arg-type]
        w.start(profile="ros2", library="clean-text test")
        cid = w.register_channel(topic, "cdr", w.register_schema(typ, "ros2msg", text.encode()))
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
            w.add_message(cid, ns, bytes(store.serialize_cdr(msg, typ)), ns)
        w.finish()  # type: ignore[no-untyped-call]
    return path


def test_escape_controls_writes_what_a_terminal_would_act_on() -> None:
    assert escape_controls(HOSTILE) == SHOWN
    assert escape_controls("/vehicle/ü/β") == "/vehicle/ü/β"  # text stays text
    err = LogReadError("x\x1b[2J.mcap", f"topic {HOSTILE!s} is odd")
    assert "\x1b" not in str(err) and "\n" not in str(err) and SHOWN in str(err)


def test_info_shows_a_hostile_topic_name_escaped(tmp_path: Path) -> None:
    path = _mcap(tmp_path / "hostile.mcap", HOSTILE)
    d = describe_source(path)
    assert [t["topic"] for t in d["topics"]] == [SHOWN]
    runner = CliRunner()
    for args in (["info", str(path)], ["info", "--json", str(path)]):
        result = runner.invoke(app, args)
        assert result.exit_code == 0, result.output
        for raw in ("\x1b", "\x07", "\u2028", "\u202e"):
            assert raw not in result.output, (args, raw)
    shown = json.loads(runner.invoke(app, ["info", "--json", str(path)]).stdout)
    assert shown["topics"][0]["topic"] == SHOWN


def test_a_corrupt_chunk_is_named_before_the_missing_pose_topic(tmp_path: Path) -> None:
    """No summary: the file is read up to its first damaged chunk (which held the pose
    channel). The refusal leads with the damaged chunk, then what the rest lacks."""
    path = _mcap(tmp_path / "flight.mcap", "/pose", summary=False)
    data = bytearray(path.read_bytes())
    chunk = data.index(b"\x06", 8 + 9 + 8)  # the first Chunk record after the header
    assert data[chunk] == 0x06
    (length,) = struct.unpack_from("<Q", data, chunk + 1)
    data[chunk + 9 + length - 10] ^= 0xFF  # a byte of its records: the CRC no longer holds
    path.write_bytes(bytes(data))
    result = CliRunner().invoke(app, ["identify", str(path)])
    assert result.exit_code == 2
    (line,) = result.output.strip().splitlines()
    reason = line.split("cannot read log: ", 1)[1]
    assert reason.startswith(f"chunk at offset {chunk} is corrupt (chunk at offset {chunk} fails")
    assert "; in what was read, no pose topic" in reason


@pytest.mark.parametrize("name", ["/a\x1b[31mred", "/b\u0085c"])
def test_a_refusal_naming_a_hostile_topic_is_one_clean_line(name: str, tmp_path: Path) -> None:
    """A log whose only topic no profile reads: the refusal lists it, escaped."""
    path = _mcap(tmp_path / "t.mcap", name)
    data = path.read_bytes().replace(
        b"geometry_msgs/msg/PoseStamped", b"geometry_msgs/msg/PoseStumped"
    )
    path.write_bytes(data)
    result = CliRunner().invoke(app, ["identify", str(path)])
    assert result.exit_code == 2
    assert result.output.count("\n") == 1
    assert "\x1b" not in result.output and "\u0085" not in result.output
    assert f"the log has: {escape_controls(name)} (geometry_msgs/msg/PoseStumped)" in result.output
