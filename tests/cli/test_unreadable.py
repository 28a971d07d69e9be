"""An input the user cannot read is one line and exit 2 (it was a five-line usage box from the
command-line parser, or an internal error from the first ``open``).

As root every file is readable, so the real case runs the CLI as ``nobody`` through
``setpriv`` (skipped where that is not possible); the same paths are also checked in-process
with ``open`` failing as it does for EACCES.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import pytest
import typer
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.io import write_log
from quadlog.sim import load_scenario, simulate
from tests.paths import REPO

runner = CliRunner()

PY = [sys.executable, "-m", "quadlog.cli"]


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("unreadable")
    d.chmod(0o755)
    run = simulate(load_scenario("hover"), "baseline", seed=1, duration=2.0)
    out = {}
    for s in ("parquet", "mcap", "csv"):
        out[s] = d / f"h.{s}"
        write_log(run.log, out[s])
    out["toml"] = d / "d.toml"
    out["toml"].write_text("d = [0.3, 0.3, 0.0]\n")
    return out


def test_no_path_parameter_is_checked_by_the_parser() -> None:
    """The parser's readability check prints a usage box; the readers say it in one line."""
    group = typer.main.get_command(app)
    commands = getattr(group, "commands", {})
    assert "info" in commands and "sim" in commands
    paths, checked = 0, []
    for name, sub in commands.items():
        subs = getattr(sub, "commands", None) or {name: sub}
        for sname, cmd in subs.items():
            for p in cmd.params:
                desc = getattr(p, "type_descriptor", None)
                if desc is None or "Path" not in str(desc.annotation):
                    continue
                paths += 1
                if desc.parameter_info.readable:
                    checked.append(f"{sname} {p.name}")
    assert paths >= 15 and checked == []


@pytest.mark.parametrize(
    ("args", "what"),
    [
        (["info", "{parquet}"], "{parquet}: cannot read log: cannot read: Permission denied"),
        (["identify", "{mcap}"], "{mcap}: cannot read log: cannot read: Permission denied"),
        (["rmse", "{csv}"], "{csv}: cannot read log: cannot read: Permission denied"),
        (["sim", "{toml}", "-o", "{dir}/o.parquet"], "{toml}: cannot read: Permission denied"),
        (
            ["replay", "{parquet}", "--d", "0.3,0.3,0", "--gains", "{toml}"],
            "{parquet}: cannot read log: cannot read: Permission denied",
        ),
    ],
    ids=["info", "identify", "rmse", "sim-scenario", "replay"],
)
def test_an_unreadable_input_is_one_line_in_process(
    logs: dict[str, Path], monkeypatch: pytest.MonkeyPatch, args: list[str], what: str
) -> None:
    locked = {str(v) for v in logs.values()}
    names = {k: str(v) for k, v in logs.items()} | {"dir": str(logs["toml"].parent)}
    real_open = Path.open
    real_access = os.access

    def deny_open(self: Path, *a: Any, **k: Any) -> Any:
        if str(self) in locked:
            raise PermissionError(13, "Permission denied", str(self))
        return real_open(self, *a, **k)

    def deny_access(path: object, mode: int, *a: object, **k: object) -> bool:
        if str(path) in locked:
            return False
        return real_access(path, mode, *a, **k)  # type: ignore[arg-type]

    monkeypatch.setattr(Path, "open", deny_open)
    monkeypatch.setattr(os, "access", deny_access)
    res = runner.invoke(app, [a.format(**names) for a in args])
    lines = [x for x in res.stderr.splitlines() if x.strip()]
    assert res.exit_code == 2, res.output
    assert lines == [f"quadlog: error: {what.format(**names)}"], res.stderr


def _as_nobody(args: list[str], env: dict[str, str], cwd: Path) -> tuple[int, list[str]]:
    res = subprocess.run(
        ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", "--", *PY, *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=cwd,
        timeout=120,
        check=False,
    )
    return res.returncode, [x for x in res.stderr.splitlines() if x.strip()]


@pytest.mark.slow
@pytest.mark.skipif(
    not hasattr(os, "geteuid") or os.geteuid() != 0 or shutil.which("setpriv") is None,
    reason="needs root and setpriv to run the CLI as another user",
)
def test_an_unreadable_input_is_one_line_as_another_user(logs: dict[str, Path]) -> None:
    # pytest's own temporary directories cannot be entered by another user: one in /tmp
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        d.chmod(0o777)
        home = d / "home"
        home.mkdir()
        home.chmod(0o777)
        readable = d / "ok.mcap"
        readable.write_bytes(logs["mcap"].read_bytes())
        readable.chmod(0o644)
        locked = d / "locked.mcap"
        locked.write_bytes(logs["mcap"].read_bytes())
        locked.chmod(0o000)
        bag = d / "bag"
        bag.mkdir()
        bag.chmod(0o000)  # a directory that cannot be listed
        locked_home = d / "lockedhome"
        locked_home.mkdir()
        locked_home.chmod(0o000)
        env = os.environ | {
            "HOME": str(home),
            "QUADLOG_CACHE_DIR": str(home / "cache"),
            "PYTHONPATH": str(REPO),
        }
        for target in (locked, bag):
            code, lines = _as_nobody(["info", str(target)], env, d)
            assert code == 2, lines
            assert lines == [
                f"quadlog: error: {target}: cannot read log: cannot read: Permission denied"
            ]
        # a HOME the user cannot enter: no cache (numba's nor quadlog's), the same answers
        env = {k: v for k, v in env.items() if k not in ("QUADLOG_CACHE_DIR", "XDG_CACHE_HOME")}
        env["HOME"] = str(locked_home / "h")
        code, lines = _as_nobody(["identify", str(readable)], env, d)
        assert code == 2 and "no speed excitation" in lines[-1], lines
