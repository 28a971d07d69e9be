"""`quadlog view --save`: the .rrd is read back with rerun's own tools and holds the expected
entities and timelines."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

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
    # the autopilot's wind and d_hat; no fitted wind (identify's defaults: no --wind), the
    # drag-model residual of exactly the axes quadlog identify determines on this log, and no
    # WSO (identify leaves d2 undetermined here, and no --drag is given)
    import quadlog

    ident = quadlog.identify([ulg]).to_dict()
    for ent in ("plots/wind/{n}/autopilot_x", "world/{n}/autopilot_wind", "plots/d_hat/{n}/1"):
        assert ent.format(n=name) in out
    for k, c in enumerate("xy"):
        assert (f"plots/residual/{name}/{c}" in out) == (ident["d"][k] is not None), c
    # the replica of its drag fusion, with the log's and with the recommended parameters
    from quadlog.io import open_log
    from quadlog.workflows.analyse import analyse_log

    an = analyse_log(open_log(ulg))
    assert an.tuning is not None
    recommended = f"v_w_hat_{'px4_drag'}_recommended_x" in an.tuning.columns
    for c in "xy":
        assert f"plots/wind/{name}/px4_drag_{c}" in out
        assert (f"plots/wind/{name}/px4_drag_recommended_{c}" in out) == recommended
    for ent in ("plots/wind/{n}/fitted_x", "plots/wind/{n}/x"):
        assert ent.format(n=name) not in out
    drag = tmp_path / "d.toml"
    drag.write_text("[drag]\nd = [0.3, 0.3, 0.0]\n")
    res = CliRunner().invoke(app, ["view", str(ulg), "--save", str(rrd), "--drag", str(drag)])
    assert res.exit_code == 0, res.output
    out = _print(rrd)
    assert f"plots/wind/{name}/x" in out and f"world/{name}/wso_wind" in out


# --- the viewer on a (virtual) display ----------------------------------------------------------

GL_ERROR = (
    "app creation error: The GPU/graphics driver is lacking some abilities: Adapter does not "
    "support drawing to texture format R32Float"
)  # rerun 0.47's viewer on Mesa's llvmpipe through OpenGL (measured on Xvfb, Mesa 22.3.6)


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


@pytest.fixture
def xvfb_display() -> Iterator[str]:
    """A virtual X display (Xvfb picks a free number and says it on a pipe); skips with the
    reason when there is none."""
    exe = shutil.which("Xvfb")
    if exe is None:
        pytest.skip("no Xvfb on this machine (Debian package xvfb): no X server to start")
    if not list(Path("/usr/share/vulkan/icd.d").glob("lvp_icd*.json")):
        pytest.skip(
            "no software Vulkan adapter (Debian package mesa-vulkan-drivers, lavapipe): "
            f"through OpenGL on llvmpipe the rerun viewer exits with {GL_ERROR!r}"
        )
    r, w = os.pipe()
    proc = subprocess.Popen(
        [exe, "-displayfd", str(w), "-screen", "0", "1280x800x24", "-nolisten", "tcp"],
        pass_fds=(w,),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    os.close(w)
    with os.fdopen(r) as f:
        num = f.readline().strip()
    if not num.isdigit():
        proc.kill()
        err = proc.communicate(timeout=60)[1].decode(errors="replace").strip()
        pytest.skip(f"Xvfb did not start: {err.splitlines()[-1] if err else 'no display number'}")
    try:
        yield f":{num}"
    finally:
        proc.terminate()
        proc.wait(timeout=60)


@pytest.mark.slow
def test_view_opens_the_viewer_on_a_virtual_display(
    xvfb_display: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capfd: pytest.CaptureFixture[str],
) -> None:
    """``quadlog view`` without ``--save``, through quadlog's own path (the viewer found beside
    the interpreter with the venv not on PATH, spawned by ``record_flights``) on an Xvfb
    display: the viewer comes up (its renderer initialises on a wgpu adapter, it stays alive
    and its gRPC port accepts connections) and the recording is streamed to it. The one
    change: the viewer listens on a free port, not rerun's 9876, which another session's
    viewer may hold."""
    import socket

    import rerun as rr
    import rerun.sinks as rr_sinks

    p = tmp_path / "h.parquet"
    write_parquet(simulate(load_scenario("hover"), "baseline", seed=0, duration=1.0).log, p)
    monkeypatch.setenv("PATH", _bare_env()["PATH"])
    monkeypatch.setenv("DISPLAY", xvfb_display)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    port = _free_port()
    pids: list[int] = []
    real_spawn, real_viewer = rr.spawn, rr_sinks._spawn_viewer  # type: ignore[attr-defined]

    def spawn_on_port(**kw: Any) -> None:
        real_spawn(**{**kw, "port": port})

    def viewer(**kw: Any) -> int | None:
        pid = real_viewer(**kw)
        if pid is not None:
            pids.append(pid)
        return pid

    monkeypatch.setattr(rr, "spawn", spawn_on_port)
    monkeypatch.setattr(rr_sinks, "_spawn_viewer", viewer)
    try:
        res = CliRunner().invoke(app, ["view", str(p)])
        assert res.exit_code == 0, res.output
        assert len(pids) == 1
        pid = pids[0]
        # the renderer comes up on an adapter (a line on stderr), or the viewer exits (GL on
        # llvmpipe: within a second of that line); bounds that end a hang, however slow the
        # machine, not durations relied on
        err = ""
        deadline = time.monotonic() + 240
        while "wgpu adapter backend" not in err and _alive(pid) and time.monotonic() < deadline:
            err += capfd.readouterr().err
            time.sleep(0.05)
        assert _alive(pid), f"the viewer exited: {err[-2000:]}"
        adapter = next(x for x in err.splitlines() if "wgpu adapter backend" in x)
        assert "device_type" in adapter  # the renderer is up, on this adapter
        # its gRPC server accepts connections, and the viewer is still alive after the
        # connection (an adapter that cannot draw would have ended it after the line above)
        connected = False
        while not connected and _alive(pid) and time.monotonic() < deadline:
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=10):
                    connected = True
            except OSError:
                time.sleep(0.1)
        assert connected, "the viewer's gRPC port never accepted a connection"
        time.sleep(1.0)  # the GL failure's exit comes within a second of the adapter line
        err += capfd.readouterr().err
        assert _alive(pid), f"the viewer exited: {err[-2000:]}"
        assert " ERROR " not in err and "Exiting because of error" not in err, err[-2000:]
    finally:
        for pid in pids:
            if _alive(pid):
                os.kill(pid, 15)
