"""The child server of ``tests/children.py`` against a fresh ``python -m quadlog``: the same exit
code and the same lines on stdout and stderr, and a peak resident memory that is not lower (the
memory tests bound it)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from tests.children import QuadlogServer
from tests.paths import REPO

_MEASURE = """
import os, subprocess, sys
with open(sys.argv[1], "wb") as out, open(sys.argv[2], "wb") as err:
    cmd = [sys.executable, "-m", "quadlog", *sys.argv[3:]]
    proc = subprocess.Popen(cmd, stdout=out, stderr=err)
    _, status, usage = os.wait4(proc.pid, 0)
print(os.waitstatus_to_exitcode(status), usage.ru_maxrss)
"""


def _fresh(*args: str, cwd: Path) -> tuple[int, str, str, int]:
    """A fresh ``python -m quadlog ARGS``, started by a small Python process: Linux keeps the
    resident high-water mark of the process that forks (and execs) in the child's
    ``ru_maxrss``, so a command started from pytest itself would report pytest's size."""
    res = subprocess.run(
        [sys.executable, "-c", _MEASURE, str(cwd / "out"), str(cwd / "err"), *args],
        env={**os.environ, "PYTHONPATH": str(REPO)},
        cwd=cwd,
        capture_output=True,
        text=True,
        check=True,
    )
    code, maxrss = (int(v) for v in res.stdout.split())
    texts = [(cwd / s).read_text() for s in ("out", "err")]
    return code, texts[0], texts[1], maxrss * 1024


def test_a_forked_command_is_the_fresh_command(
    quadlog_child: QuadlogServer, tmp_path: Path
) -> None:
    csv = tmp_path / "bad.csv"
    csv.write_text("t,p_x\n0,0\nx,1\n")
    code, out, err, peak = _fresh("info", str(csv), cwd=tmp_path)
    done = quadlog_child.run("info", str(csv), cwd=tmp_path)
    assert code == done.code == 2
    assert (out, err) == (done.stdout, done.stderr)
    assert len(err.strip().splitlines()) == 1 and str(csv) in err
    assert done.peak >= 0.97 * peak, (done.peak, peak)
    # the working directory is the one given (the environment per command: test_bombs.py's
    # QUADLOG_MAX_EXPANSION)
    here = quadlog_child.run("info", "bad.csv", cwd=tmp_path)
    assert (here.code, here.stdout) == (2, "")
    assert here.stderr == err.replace(str(csv), "bad.csv")
