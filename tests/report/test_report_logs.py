"""`quadlog report` on recorded flights: the sections each log's data allow, the missing ones
named with their reason, the residuals an exact identity of identify's fit, bad input exit 2,
and every loadable real log in ../shared/data rendered in headless Chromium."""

from __future__ import annotations

import dataclasses
import json
import re
from html import unescape
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.identify import identify
from quadlog.io import write_parquet
from quadlog.model.flightlog import FlightLog
from quadlog.sim import load_scenario, simulate
from quadlog.workflows.analyse import model_residuals, selection_timeline
from quadlog.workflows.requests import IdentifyRequest
from tests.paths import REPO, SHARED_DATA
from tests.report.browser import CHROMIUM, render

runner = CliRunner()
HEADINGS = ("Data", "Drag identification", "Wind", "Observers", "Autopilot tuning", "Tracking")


def _recorded(lg: FlightLog, path: Path, drop: tuple[str, ...] = ()) -> Path:
    """A simulated flight as a recorded one: no method id, no true D, some columns dropped."""
    cols = {k: v for k, v in lg.to_dict().items() if not k.startswith(drop) or k == "t"}
    meta = dataclasses.replace(lg.meta, method=None, true_d=None, extra={})
    write_parquet(FlightLog(cols, meta, source=str(path)), path)
    return path


@pytest.fixture(scope="module")
def flight() -> FlightLog:
    return simulate(load_scenario("test1"), "baseline", seed=0, duration=14.0).log


def test_residuals_are_the_fits_own_on_the_used_samples(flight: FlightLog) -> None:
    lg = FlightLog(flight.to_dict(), dataclasses.replace(flight.meta, method=None), source="sim")
    res = identify([lg], IdentifyRequest(wind=True).options())
    _, r, names = model_residuals(lg, res.to_dict())
    used = selection_timeline(lg, IdentifyRequest(wind=True).options())["used for the fit"]
    assert names == ["x", "y"]
    for k, a in enumerate((0, 1)):
        j = res.fit.axes.index(a)
        np.testing.assert_allclose(r[used, k], res.fit.residuals[:, j], rtol=0, atol=1e-9)


@pytest.fixture(scope="module")
def full_report(flight: FlightLog, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """``quadlog report`` of the recorded flight with a drag file: (the log, the report)."""
    d = tmp_path_factory.mktemp("full")
    p = _recorded(flight, d / "rec.parquet")
    drag = d / "d.toml"
    drag.write_text("[drag]\nd = [0.32, 0.31, 0.0]\n")
    out = d / "r.html"
    res = runner.invoke(app, ["report", str(p), "-o", str(out), "--drag", str(drag)])
    assert res.exit_code == 0, res.output
    return p, out


def test_a_recorded_flight_gets_every_section(full_report: tuple[Path, Path]) -> None:
    html = full_report[1].read_text()
    for h in HEADINGS:
        assert f"<h3>{h}</h3>" in html
    assert "Not possible:" not in html
    assert "D from --drag" in html and "WSO mean of the last 5 s" in html
    assert "1 log(s)" in html


def test_missing_signals_are_named_not_refused(flight: FlightLog, tmp_path: Path) -> None:
    p = _recorded(flight, tmp_path / "bare.parquet", drop=("p_d", "v_d", "a_d", "yaw_d", "acc"))
    out = tmp_path / "r.html"
    res = runner.invoke(app, ["report", str(p), "-o", str(out)])
    assert res.exit_code == 0, res.output
    html = out.read_text()
    assert "no accelerometer columns" in html  # identification: why not
    assert "no setpoints (p_d_x, p_d_y, p_d_z) in this log" in html  # tracking: why not
    assert "<h3>Observers</h3>" in html and "adaptive d_hat: needs setpoints" in html


def _section(html: str, heading: str) -> str:
    start = html.index(f"<h3>{heading}</h3>")
    end = html.find("<h3>", start + 1)
    return html[start : end if end > 0 else len(html)]


def _cells(section: str) -> list[list[str]]:
    rows = re.findall(r"<tr>(.*?)</tr>", section, flags=re.S)
    return [
        [unescape(c.strip()) for c in re.findall(r"<t[dh][^>]*>(.*?)</t[dh]>", r, flags=re.S)]
        for r in rows
    ]


def test_the_tuning_section_table_is_tunes_json(full_report: tuple[Path, Path]) -> None:
    """The section's current -> recommended table holds exactly what ``quadlog tune --json``
    gives for the log, and its figure the four winds (logged, replica with the current and
    with the recommended parameters, WSO)."""
    from quadlog.report.sections.tuning import tuning_table_rows

    p, out = full_report
    sec = _section(out.read_text(), "Autopilot tuning")
    res = runner.invoke(app, ["tune", str(p), "--json"])
    assert res.exit_code == 0, res.output
    tuned = json.loads(res.stdout)
    cells = _cells(sec)
    assert cells[0][:4] == ["parameter", "unit", "current", "recommended"]
    assert cells[1:] == tuning_table_rows(tuned["parameters"])
    # the simulated vehicle's linear drag (0.32, 0.31 1/s) is EKF2's momentum term
    mcoef = next(r for r in tuned["parameters"] if r["name"] == "EKF2_MCOEF")
    assert mcoef["action"] == "set" and 0.29 < mcoef["recommended"] < 0.34
    assert "PX4 EKF2&#39;s defaults" in sec
    assert "replica, recommended parameters against the WSO" in sec
    assert sec.count("<svg") == 1  # one figure: the four winds over time


@pytest.mark.data
def test_the_auterion_report_tunes_the_ecl_model_its_firmware_runs(tmp_path: Path) -> None:
    ulg = SHARED_DATA / "ulog/auterion_quad_dragfusion.ulg"
    if not ulg.is_file():
        pytest.skip(f"{SHARED_DATA} is absent (real third-party logs are not in the repository)")
    out = tmp_path / "a.html"
    res = runner.invoke(app, ["report", str(ulg), "-o", str(out)])
    assert res.exit_code == 0, res.output
    sec = _section(out.read_text(), "Autopilot tuning")
    # the fit takes the EKF's own drag samples (rebuilt from its 4.6 Hz innovations): too few
    # in this 39 s flight for a fit, so tune refuses in one line, and the replica fed them is
    # refused with its reason (issue 23); the section still shows it against the logged wind
    res = runner.invoke(app, ["tune", str(ulg), "--json"])
    assert res.exit_code == 2 and "usable samples" in res.stderr, res.stderr
    assert "PX4 ECL EKF" in sec and "against the logged autopilot wind" in sec
    assert "cannot be trusted" in sec


@pytest.mark.parametrize(
    ("content", "why"),
    [(None, "does not exist"), ("[drag]\nd = [0.3, 0.3]\n", "must be 3 finite numbers")],
)
def test_bad_drag_file_exits_2_in_one_line(
    flight: FlightLog, tmp_path: Path, content: str | None, why: str
) -> None:
    p = _recorded(flight, tmp_path / "rec.parquet")
    drag = tmp_path / "v.toml"
    if content is not None:
        drag.write_text(content)
    res = runner.invoke(
        app, ["report", str(p), "-o", str(tmp_path / "r.html"), "--drag", str(drag)]
    )
    assert res.exit_code == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and str(drag) in lines[0] and why in lines[0], res.stderr
    assert not (tmp_path / "r.html").exists()


def _render(html: Path, tmp: Path) -> None:
    """Headless Chromium: a non-blank page, every figure in the DOM, no console errors."""
    img, dom, errors = render(html, tmp, height=3000, timeout=300)
    assert not errors, errors
    assert float(np.std(img[..., :3])) > 0.02  # not blank
    text = html.read_text(encoding="utf-8")
    assert dom.count("<svg") == text.count("<svg") > 0
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", text)
    assert "@import" not in text and "url(http" not in text and "<script" not in text


def _loadable() -> tuple[list[Path], list[Path]]:
    """(logs read by detection, Blackbird splits read with their map)."""
    d = SHARED_DATA
    plain = [
        *sorted((d / "ulog").glob("*.ulg")),
        d / "bags/ros1_rotors/waypoint_example.bag",
        *sorted((d / "bags/mcap_variants").glob("*.mcap")),
        d / "bags/mcap_variants/waypoint_example_ros2_mcap_zstdmsg",
    ]
    return plain, sorted((d / "flights/blackbird/mcap").iterdir())


@pytest.mark.slow
@pytest.mark.data
@pytest.mark.skipif(CHROMIUM is None, reason="no chromium on this machine (.ci/run installs it)")
def test_every_loadable_real_log_has_a_report(tmp_path: Path) -> None:
    plain, blackbird = _loadable()
    bb_map = REPO / "datasets/maps/blackbird.toml"
    for name, logs, extra in (
        ("plain", plain, []),
        ("blackbird", blackbird, ["--map", str(bb_map)]),
    ):
        out = tmp_path / f"{name}.html"
        res = runner.invoke(app, ["report", *map(str, logs), *extra, "-o", str(out)])
        assert res.exit_code == 0, res.output
        html = out.read_text(encoding="utf-8")
        assert f"{len(logs)} log(s)" in html
        for lg in logs:
            assert f"Log: {lg}" in html
        assert html.count("<h3>Data</h3>") == len(logs)
        _render(out, tmp_path)
    # what each kind of log allows, and why not where not
    blocks = _blocks((tmp_path / "plain.html").read_text(encoding="utf-8"))
    aut = blocks["auterion_quad_dragfusion.ulg"]
    # setpoints, thrust, IMU, the autopilot's wind: every section but the cross-checks, which
    # need two wind estimates (the PX4 replica is refused here: fed 1 in 4 of the drag samples)
    assert aut.count("Not possible") == aut.count("Not possible: fewer than two wind estimates")
    assert aut.count("Not possible") <= 1
    assert "WSO against the autopilot" in aut or "WSO: no D" in aut
    assert "valid_xy = 0" in blocks["auterion_quad_nogps.ulg"]  # identification refused
    assert "no setpoints" in blocks["fsyrh_octo_log61.ulg"]
    for name, text in blocks.items():
        if "waypoint_example" in name:  # pose and velocity only
            assert "no accelerometer columns" in text or "only 77 usable samples" in text
            assert "no thrust channel" in text
    bb = _blocks((tmp_path / "blackbird.html").read_text(encoding="utf-8"))
    for text in bb.values():  # D determined: the WSO runs with it
        assert "D identified from this log" in text and "WSO mean of the last 5 s" in text


def _blocks(html: str) -> dict[str, str]:
    """Each log's part of a report, by file name."""
    parts = re.split(r'<h2 id="log-\d+">Log: ', html)[1:]
    return {Path(p.split("</h2>", 1)[0]).name: p for p in parts}


@pytest.mark.data
def test_a_log_with_no_flight_in_it_exits_2(tmp_path: Path) -> None:
    bag = SHARED_DATA / "bags/ros1_rosbagjs/example.bag"
    res = runner.invoke(app, ["report", str(bag), "-o", str(tmp_path / "r.html")])
    assert res.exit_code == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "no pose topic" in lines[0]
