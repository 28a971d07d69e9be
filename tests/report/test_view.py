"""`quadlog view --save`: the .rrd is read back with rerun's own tools and holds the expected
entities and timelines."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.io import write_parquet
from quadlog.sim import load_scenario, simulate
from tests.paths import SHARED_DATA

RERUN = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))


def _print(rrd: Path) -> str:
    res = subprocess.run(
        [RERUN, "rrd", "print", str(rrd)], capture_output=True, text=True, timeout=120, check=False
    )
    assert res.returncode == 0, res.stderr[-2000:]
    return res.stdout


def test_saved_recording_has_entities_and_timeline(tmp_path: Path) -> None:
    sc = load_scenario("test3")
    paths = []
    for m in ("du_do", "wso"):
        p = tmp_path / f"{m}.parquet"
        write_parquet(simulate(sc, m, seed=0, duration=4.0).log, p)
        paths.append(str(p))
    rrd = tmp_path / "flights.rrd"
    res = CliRunner().invoke(app, ["view", *paths, "--save", str(rrd)])
    assert res.exit_code == 0, res.output
    ver = subprocess.run(
        [RERUN, "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120, check=False
    )
    assert ver.returncode == 0, ver.stderr[-2000:]
    out = _print(rrd)
    for m in ("du_do", "wso"):
        for ent in ("actual", "desired", "vehicle", "wind", "drag"):
            assert f"world/{m}/{ent}" in out
        for c in "xyz":
            assert f"plots/error/{m}/{c}" in out
            assert f"plots/wind/{m}/true_{c}" in out
    assert "plots/wind/wso/x" in out and "plots/wind/du_do/x" not in out  # WSO only
    assert '"time"' in out or "time" in out
    assert not list(tmp_path.glob(".flights*"))  # no temporary file left


def test_view_refuses_a_non_rrd_target(tmp_path: Path) -> None:
    p = tmp_path / "h.parquet"
    write_parquet(simulate(load_scenario("hover"), "baseline", seed=0, duration=1.0).log, p)
    res = CliRunner().invoke(app, ["view", str(p), "--save", str(tmp_path / "x.mp4")])
    assert res.exit_code == 2 and "expected a .rrd file" in res.stderr


@pytest.mark.parametrize("_", [0])
def test_pipeline_writes_a_recording(_: int, tmp_path: Path) -> None:
    from quadlog.pipeline import run_pipeline

    pl = tmp_path / "p.toml"
    pl.write_text('[[tests]]\nscenario = "test3"\nmethods = ["wso"]\nseeds = [0]\n')
    run_pipeline(pl, tmp_path / "s")
    out = _print(tmp_path / "s" / "study.rrd")
    assert "world/test3_wso/vehicle" in out


def _bare_env() -> dict[str, str]:
    """The environment of a user who did not activate the venv: PATH without its bin/."""
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    venv_bin = str(Path(sys.executable).parent)
    env["PATH"] = os.pathsep.join(
        d for d in ("/usr/bin", "/bin") if d != venv_bin and not Path(d, "rerun").exists()
    )
    env.pop("VIRTUAL_ENV", None)
    return env


def test_viewer_is_found_beside_the_interpreter_without_the_venv_on_path(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from quadlog.report.view import find_viewer

    monkeypatch.setenv("PATH", _bare_env()["PATH"])
    assert shutil.which("rerun") is None  # the venv is not on this PATH
    assert find_viewer() == Path(sys.executable).parent / "rerun"


def test_view_spawns_the_venv_viewer_without_the_venv_on_path(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import rerun as rr

    p = tmp_path / "h.parquet"
    write_parquet(simulate(load_scenario("hover"), "baseline", seed=0, duration=1.0).log, p)
    monkeypatch.setenv("PATH", _bare_env()["PATH"])
    monkeypatch.setenv("DISPLAY", ":99")
    spawned: list[str | None] = []

    def fake_spawn(**kw: object) -> None:  # no real window on a test machine
        spawned.append(kw.get("executable_path"))  # type: ignore[arg-type]

    monkeypatch.setattr(rr, "spawn", fake_spawn)
    res = CliRunner().invoke(app, ["view", str(p)])
    assert res.exit_code == 0, res.output
    assert spawned == [str(Path(sys.executable).parent / "rerun")]


def test_view_without_a_display_says_so_in_one_line(tmp_path: Path) -> None:
    p = tmp_path / "h.parquet"
    write_parquet(simulate(load_scenario("hover"), "baseline", seed=0, duration=1.0).log, p)
    res = subprocess.run(
        [sys.executable, "-m", "quadlog", "view", str(p)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
        env=_bare_env(),
    )
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "no display" in lines[0] and "--save" in lines[0], res.stderr


@pytest.mark.data
def test_a_real_logs_recording_carries_its_wind_estimates_and_residuals(tmp_path: Path) -> None:
    ulg = SHARED_DATA / "ulog/auterion_quad_dragfusion.ulg"
    rrd = tmp_path / "real.rrd"
    res = CliRunner().invoke(app, ["view", str(ulg), "--save", str(rrd)])
    assert res.exit_code == 0, res.output
    out = _print(rrd)
    name = "auterion_quad_dragfusion"
    # the autopilot's wind and d_hat; no fitted wind and no drag-model residual (identify says
    # this log determines neither D nor the wind: d2 < 0, a z offset of -21 m/s^2) and no WSO
    # (no D, and no --drag given)
    for ent in ("plots/wind/{n}/autopilot_x", "world/{n}/autopilot_wind", "plots/d_hat/{n}/1"):
        assert ent.format(n=name) in out
    # the replica of its drag fusion, with the log's and with the recommended parameters
    for run in ("px4_drag", "px4_drag_recommended"):
        for c in "xy":
            assert f"plots/wind/{name}/{run}_{c}" in out
    for ent in ("plots/wind/{n}/fitted_x", "plots/residual/{n}/x", "plots/wind/{n}/x"):
        assert ent.format(n=name) not in out
    drag = tmp_path / "d.toml"
    drag.write_text("[drag]\nd = [0.3, 0.3, 0.0]\n")
    res = CliRunner().invoke(app, ["view", str(ulg), "--save", str(rrd), "--drag", str(drag)])
    assert res.exit_code == 0, res.output
    out = _print(rrd)
    assert f"plots/wind/{name}/x" in out and f"world/{name}/wso_wind" in out
