"""quadlog's MCAP reader over the MCAP format's conformance suite (foxglove/mcap, 416 files).

Every file of ``../shared/data/mcap_conformance`` (rebuilt byte for byte where the shared copy
holds only its Git-LFS pointer, see :mod:`tests.io.containers.mcap_conformance`) must be
described by ``quadlog info`` as its ``.json`` says a conforming reader sees it: the topics
(every channel, with or without messages, whatever its message encoding), the message count of
each, the first and last log time, the metadata records and the attachments. mcap's own reader
is asked too, so a file it reads is never one quadlog refuses. The commands that decode refuse
the suite's encodings (``a``, ``text``) in one line naming the encodings they decode.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.io import read_raw
from quadlog.io.errors import LogReadError
from quadlog.io.info import describe_source
from tests.io.containers.mcap_conformance import Expected, load_expected, serialise, suite_file
from tests.paths import SHARED_DATA

SUITE = SHARED_DATA / "mcap_conformance"
FILES = sorted(SUITE.rglob("*.mcap")) if SUITE.is_dir() else []
runner = CliRunner()

pytestmark = pytest.mark.data


def _topics(e: Expected) -> dict[str, dict[str, object]]:
    """Per topic: the count of its messages, its encoding and its schema's name."""
    schemas = {s["id"]: s["name"] for s in e.of_type("Schema")}
    channels = {c["id"]: c for c in e.of_type("Channel")}
    counts = Counter(channels[m["channel_id"]]["topic"] for m in e.of_type("Message"))
    return {
        c["topic"]: {
            "count": counts[c["topic"]],
            "encoding": c["message_encoding"],
            "type": schemas.get(c["schema_id"], ""),
        }
        for c in channels.values()
    }


def _mcap_reference(path: Path) -> Counter[str]:
    """Messages per topic as mcap's own (non-seeking, streaming) reader yields them."""
    from mcap.reader import NonSeekingReader

    with path.open("rb") as fh:
        return Counter(c.topic for _, c, _ in NonSeekingReader(fh).iter_messages())


def test_the_suite_is_all_there() -> None:
    if not FILES:
        pytest.skip(f"{SUITE} is absent")
    assert len(FILES) == 416
    assert all(f.with_suffix(".json").is_file() for f in FILES)


@pytest.mark.parametrize("mcap_path", FILES, ids=[f.name for f in FILES])
def test_info_lists_every_conformance_file_as_the_suite_expects(
    mcap_path: Path, tmp_path: Path
) -> None:
    path = suite_file(mcap_path, tmp_path)
    e = load_expected(mcap_path.with_suffix(".json"))
    want = _topics(e)
    times = [int(m["log_time"]) for m in e.of_type("Message")]

    # the reference reader agrees with the suite's records
    assert _mcap_reference(path) == Counter({t: v["count"] for t, v in want.items() if v["count"]})

    result = runner.invoke(app, ["info", "--json", str(path)])
    assert result.exit_code == 0, result.output
    d = json.loads(result.stdout)
    assert d == describe_source(path) | {"path": d["path"]}
    got = {
        t["topic"]: {"count": t["count"], "encoding": t["encoding"], "type": t["type"]}
        for t in d["topics"]
    }
    assert got == want
    assert d["n_messages"] == len(times)
    if times:
        assert d["start_time_ns"] == min(times)
        assert d["duration_s"] == (max(times) - min(times)) / 1e9
    else:
        assert d["start_time_ns"] is None and d["duration_s"] == 0.0
    assert d["metadata"]["records"] == {m["name"]: m["metadata"] for m in e.of_type("Metadata")}
    assert d["metadata"]["attachments"] == [
        {
            "name": a["name"],
            "media_type": a["media_type"],
            "log_time": int(a["log_time"]),
            "create_time": int(a["create_time"]),
            "size": len(a["data"]),
        }
        for a in e.of_type("Attachment")
    ]
    assert not d["warnings"], d["warnings"]

    # decoding: the suite's message encodings are not ROS ones; one line says which are
    if want:
        with pytest.raises(LogReadError) as info:
            read_raw(path)
        encodings = sorted({repr(v["encoding"]) for v in want.values()})
        assert f"unsupported message encoding {', '.join(encodings)}" in info.value.reason
        assert "supported: cdr, ros1, json" in info.value.reason
        assert "\n" not in str(info.value)
    else:
        assert read_raw(path).topics == []


def _tampered(name: str, tmp_path: Path, **stats: object) -> Path:
    """A suite file whose Statistics record says ``stats`` instead."""
    src = next(f for f in FILES if f.name == name)
    e = load_expected(src.with_suffix(".json"))
    records = []
    for r in e.records:
        if r["type"] == "Statistics":
            fields = dict(r["fields"]) | stats
            r = {"type": "Statistics", "fields": sorted(fields.items())}
        records.append(r)
    out = tmp_path / f"tampered-{name}"
    out.write_bytes(serialise(Expected(e.features, records)))
    return out


@pytest.mark.parametrize(
    ("name", "stats", "said"),
    [
        # message indexes to compare with
        (
            "TenMessages-ch-chx-mx-rch-rsh-st-sum.mcap",
            {"message_count": "99", "channel_message_counts": {"1": "99"}},
            "its statistics count 99 messages, the message indexes 10",
        ),
        # the statistics contradict themselves
        (
            "TenMessages-rch-rsh-st.mcap",
            {"message_count": "11"},
            "its statistics count 11 messages but 10 over the channels",
        ),
        # chunk indexes only (no message indexes): their time span
        (
            "TenMessages-ch-chx-rch-rsh-st.mcap",
            {"message_end_time": "99"},
            "its statistics give the log times (0, 99), its chunk indexes (0, 9)",
        ),
    ],
)
def test_statistics_that_disagree_with_the_file_are_not_trusted(
    name: str, stats: dict[str, object], said: str, tmp_path: Path
) -> None:
    """The counts and times of the data section are listed, and the one warning says why."""
    if not FILES:
        pytest.skip(f"{SUITE} is absent")
    d = describe_source(_tampered(name, tmp_path, **stats))
    assert [(t["topic"], t["count"]) for t in d["topics"]] == [("example", 10)]
    assert (d["start_time_ns"], d["duration_s"]) == (0, 9e-9)
    (warning,) = d["warnings"]
    assert warning.startswith(f"the MCAP summary disagrees with the file ({said});")
