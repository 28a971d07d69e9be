"""``quadlog run -o DIR`` writes only inside DIR and only whole files: a symbolic link among
the folders it writes is refused before the first stage, a folder it cannot write is refused
up front, and a recording that a size limit cuts fails the stage (exit 2, the old outputs
intact, the stage not marked done, no temporary left)."""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from tests.paths import REPO

TINY = 'title = "{title}"\n[[tests]]\nscenario = "hover"\nmethods = ["wso"]\nseeds = [0]\n'


def _pipeline(tmp: Path, title: str = "tiny") -> Path:
    p = tmp / "tiny.toml"
    p.write_text(TINY.format(title=title))
    return p


def test_a_symlinked_output_folder_is_refused_before_anything_runs(tmp_path: Path) -> None:
    out = tmp_path / "study"
    out.mkdir()
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (out / "tables").symlink_to(elsewhere)
    res = CliRunner().invoke(app, ["run", str(_pipeline(tmp_path)), "-o", str(out)])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "symbolic link" in lines[0] and "tables" in lines[0], lines
    assert list(elsewhere.iterdir()) == [] and not (out / "logs").exists()


@pytest.mark.skipif(os.getuid() == 0, reason="root ignores permissions")
def test_an_output_folder_that_cannot_be_written_is_refused_up_front(tmp_path: Path) -> None:
    out = tmp_path / "ro"
    out.mkdir()
    out.chmod(0o555)
    try:
        res = CliRunner().invoke(app, ["run", str(_pipeline(tmp_path)), "-o", str(out)])
    finally:
        out.chmod(0o755)
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "cannot be written" in lines[0], lines
    assert list(out.iterdir()) == []  # no stage ran


def _limited_run(pipeline: Path, out: Path, limit: int) -> subprocess.CompletedProcess[str]:
    def cap() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run(
        [sys.executable, "-m", "quadlog", "run", str(pipeline), "-o", str(out)],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
        preexec_fn=cap,
    )


@pytest.mark.slow
def test_a_recording_cut_by_a_size_limit_fails_the_stage_and_keeps_the_old_outputs(
    tmp_path: Path,
) -> None:
    out = tmp_path / "study"
    first = _limited_run(_pipeline(tmp_path), out, resource.RLIM_INFINITY)
    assert first.returncode == 0, first.stderr[-2000:]
    old = {p: p.read_bytes() for p in (out / "report.html", out / "study.rrd")}
    state = (out / ".quadlog-state.json").read_text()
    # a new title reruns the outputs stage; the recording (~1 MB) is cut at 512 KB
    cut = _limited_run(_pipeline(tmp_path, "tiny, again"), out, 512 * 1024)
    assert cut.returncode == 2, cut.stderr[-2000:]
    lines = [ln for ln in cut.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("quadlog: error: "), lines
    assert f"{out / 'study.rrd'}: cannot write output" in lines[0], lines
    for p, b in old.items():
        assert p.read_bytes() == b, p  # the old outputs, whole
    before = json.loads(state)["stages"]
    after = json.loads((out / ".quadlog-state.json").read_text())["stages"]
    assert after.get("tests") == before["tests"]  # the finished stage stays done
    assert after.get("outputs") in (None, before["outputs"])  # the failed one is not marked
    leftovers = [p for p in out.rglob(".*") if p.name != ".quadlog-state.json"]
    assert leftovers == []
    again = _limited_run(_pipeline(tmp_path, "tiny, again"), out, resource.RLIM_INFINITY)
    assert again.returncode == 0 and "outputs" in again.stdout  # not marked done: it reruns


@pytest.mark.slow
def test_a_full_disk_ends_the_run_within_seconds_in_one_line(tmp_path: Path) -> None:
    """On a 1.8 MB file system the logs fit and the recording does not: the run ends in
    seconds (no flush that waits forever), exit 2, one line naming the output, no temporary."""
    import shutil
    import time

    disk = tmp_path / "disk"
    disk.mkdir()
    mount = shutil.which("mount")
    ok = mount is not None and (
        subprocess.run(
            [mount, "-t", "tmpfs", "-o", "size=1800k", "tmpfs", str(disk)], capture_output=True
        ).returncode
        == 0
    )
    if not ok:
        pytest.skip("cannot mount a small tmpfs here (needs root): no full disk to test on")
    try:
        t0 = time.monotonic()
        r = _limited_run(_pipeline(tmp_path), disk / "out", resource.RLIM_INFINITY)
        took = time.monotonic() - t0
        assert r.returncode == 2, r.stderr[-2000:]
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and "cannot write output" in lines[0], lines
        assert took < 120  # a bound that ends a hang, not a timing
        hidden = [p.name for p in (disk / "out").rglob(".*")]
        assert hidden in ([], [".quadlog-state.json"]), hidden  # no temporary left
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True)
