"""`quadlog info` on every file of ../shared/data: exit 0 with counts, or 2 with one line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from tests.paths import SHARED_DATA

DATA = SHARED_DATA


def _inputs() -> list[Path]:
    if not DATA.is_dir():
        return []
    out: list[Path] = []
    for p in sorted(DATA.rglob("*")):
        if (p.is_dir() and (p / "metadata.yaml").is_file()) or (
            p.is_file()
            and p.suffix in {".mcap", ".bag", ".ulg", ".db3"}
            and not (p.parent / "metadata.yaml").is_file()
        ):
            out.append(p)
    return out


INPUTS = _inputs()


@pytest.mark.slow
@pytest.mark.data
@pytest.mark.skipif(not INPUTS, reason="../shared/data is absent (real logs are not shipped)")
@pytest.mark.parametrize("path", INPUTS, ids=[str(p.relative_to(DATA)) for p in INPUTS] or None)
def test_info_answers_every_shared_file(
    path: Path, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setenv("QUADLOG_CACHE_DIR", str(tmp_path))
    res = CliRunner().invoke(app, ["info", str(path), "--json"])
    assert res.exit_code in (0, 2), res.output
    assert "Traceback" not in res.output
    if res.exit_code == 0:
        d = json.loads(res.stdout)
        assert d["format"] in {"mcap", "ros1bag", "rosbag2", "ulog"}
        assert all(t["count"] >= 0 for t in d["topics"])
        assert d["duration_s"] is None or d["duration_s"] >= 0
    else:
        lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and path.name in lines[0], res.stderr


@pytest.mark.data
def test_truncated_mcap_loads_its_prefix_and_says_how_much_was_lost(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setenv("QUADLOG_CACHE_DIR", str(tmp_path))
    path = DATA / "bags" / "mcap_variants" / "waypoint_example_chunked_zstd_truncated.mcap"
    res = CliRunner().invoke(app, ["info", str(path), "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["n_messages"] == 2338
    assert any("truncated" in w and "bytes" in w for w in d["warnings"])
