"""Every command on the ArduPilot DataFlash logs of ``../shared/data/ardupilot``: ``info``'s
counts and rates against the file, the vehicle and EKF it names, the refusals of the Rover and
the never-airborne log in one line, the autopilot's wind (exactly 0 in every one of these logs:
EKF3 drag fusion off, no airspeed sensor) labelled "not estimated by the autopilot" and never
used as a reference, and ``tune``/``replay``/``report``/``view``/``batch`` on them."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner, Result

from quadlog.cli import app
from quadlog.io.containers.dataflash import instance_mask, read_dataflash
from tests.paths import SHARED_DATA

AP = SHARED_DATA / "ardupilot"
FIRMWARE = {
    "copter34_ekf2_gusbus.BIN": ("APM:Copter V3.4-dev", "multicopter", 2),
    "copter37_maikbasso.BIN": ("ArduCopter V3.7.0-dev", "multicopter", 2),
    "copter46_hover_ostap.BIN": ("ArduCopter V4.6.0-dev", "multicopter", 3),
    "copter47_ground_adgfuzz.BIN": ("ArduCopter V4.7.0-dev", "multicopter", 3),
    "delorean_calm_01.BIN": ("ArduCopter V4.1.0-dev", "multicopter", 3),
    "delorean_calm_92.BIN": ("ArduCopter V4.1.0-dev", "multicopter", 3),
    "delorean_wind10_166.BIN": ("ArduCopter V4.1.0-dev", "multicopter", 3),
    "rover40_aadi.BIN": ("ArduRover V4.0.0", "rover", 2),
}
WINDY = "delorean_wind10_166.BIN"


def _path(name: str) -> Path:
    p = AP / name
    if not p.is_file():
        pytest.skip(f"ArduPilot test data not available ({p} is absent; see MANIFEST-ardupilot.md)")
    return p


def _invoke(args: list[str], monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Result:
    monkeypatch.setenv("QUADLOG_CACHE_DIR", str(tmp_path / "cache"))
    return CliRunner().invoke(app, args)


@pytest.mark.data
@pytest.mark.parametrize("name", sorted(FIRMWARE))
def test_info_counts_rates_vehicle_and_ekf(
    name: str, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    path = _path(name)
    res = _invoke(["info", str(path), "--json"], monkeypatch, tmp_path)
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    raw = read_dataflash(path)
    counts = {t["topic"]: t["count"] for t in d["topics"]}
    assert counts == {k: len(s) for k, s in raw.series.items() if len(s)}
    dur = d["duration_s"]
    assert dur == pytest.approx(raw.duration_s)
    for t in d["topics"]:
        assert t["rate_hz"] == round(t["count"] / dur, 3)
    fw, kind, ekf = FIRMWARE[name]
    ap = d["ardupilot"]
    assert ap["firmware"].startswith(fw) and ap["vehicle_class"] == kind
    assert ap["ekf"]["ekf"] == ekf
    kf1 = "XKF1" if ekf == 3 else "NKF1"
    row = next(t for t in d["topics"] if t["topic"] == kf1)
    if ekf == 3:  # two cores in one type, told apart by C: the rate of each
        s = raw.series["XKF1"]
        n0 = int(instance_mask(s, 0, raw).sum())
        assert row["instances"] == 2 and n0 + int(instance_mask(s, 1, raw).sum()) == len(s)
        assert row["rate_hz_per_instance"] == round(len(s) / 2 / dur, 3)
    if name in ("rover40_aadi.BIN", "copter47_ground_adgfuzz.BIN"):
        assert ap["airborne_s"] == 0.0
    else:
        assert ap["airborne_s"] > 5.0
    # the autopilot's wind in these logs is exactly 0, and labelled so
    kf2 = read_dataflash(path, ["XKF2" if ekf == 3 else "NKF2"]).series
    s2 = next(iter(kf2.values()))
    assert np.count_nonzero(s2.field("VWN")) == 0 and np.count_nonzero(s2.field("VWE")) == 0
    assert ap["autopilot_wind"]["status"] == "not estimated by the autopilot"
    assert "px4_wind_x" not in d["columns"]
    # the console: firmware, EKF and rates
    txt = _invoke(["info", str(path)], monkeypatch, tmp_path)
    assert txt.exit_code == 0
    assert fw in txt.stdout and f"EKF{ekf}" in txt.stdout and "rate (Hz)" in txt.stdout
    assert "not estimated by the autopilot" in txt.stdout


@pytest.mark.data
@pytest.mark.parametrize(
    ("name", "why"),
    [("rover40_aadi.BIN", "rover"), ("copter47_ground_adgfuzz.BIN", "never leaves the ground")],
)
@pytest.mark.parametrize("command", ["identify", "tune", "replay"])
def test_rover_and_grounded_refused_in_one_line(
    name: str, why: str, command: str, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    path = _path(name)
    args = {
        "identify": ["identify", str(path), "--wind"],
        "tune": ["tune", str(path), "--autopilot", "ardupilot"],
        "replay": ["replay", str(path), "--d", "0.3,0.3,0"],
    }[command]
    res = _invoke(args, monkeypatch, tmp_path)
    assert res.exit_code == 2
    lines = [ln for ln in res.stderr.splitlines() if ln.strip() and not ln.startswith("warning")]
    assert len(lines) == 1 and name in lines[0] and why in lines[0], res.stderr
    assert "Traceback" not in res.output


@pytest.mark.data
def test_replay_and_tune_read_the_logs_parameters_and_never_its_zero_wind(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    path = _path(WINDY)
    parm = read_dataflash(path).metadata["parameters"]
    res = _invoke(
        ["replay", str(path), "--d", "0.3,0.3,0", "--estimators", "wso,ardupilot_drag", "--json"],
        monkeypatch,
        tmp_path,
    )
    assert res.exit_code == 0, res.output
    est = json.loads(res.stdout)["estimators"]["ardupilot_drag"]
    for k in ("EK3_DRAG_BCOEF_X", "EK3_DRAG_BCOEF_Y", "EK3_DRAG_MCOEF", "EK3_DRAG_M_NSE"):
        assert est["parameters"][k] == pytest.approx(parm[k])
    assert est.get("autopilot_wind") is None  # the logged zeros are no reference
    rec = est["recommended"]
    assert set(rec["parameters"]) <= set(est["parameters"]) | {
        r["name"] for r in rec["recommendation"]
    }  # the estimator's parameters, not the log's ~1300
    tune = _invoke(["tune", str(path), "--autopilot", "ardupilot", "--json"], monkeypatch, tmp_path)
    assert tune.exit_code == 0, tune.output
    rows = {r["name"]: r for r in json.loads(tune.stdout)["parameters"]}
    assert set(rows) == {"EK3_DRAG_MCOEF", "EK3_DRAG_BCOEF_X", "EK3_DRAG_BCOEF_Y", "EK3_DRAG_M_NSE"}
    assert all(rows[k]["current"] == pytest.approx(parm[k]) for k in rows)


@pytest.mark.data
@pytest.mark.parametrize("name", sorted(FIRMWARE))
def test_report_on_every_log(name: str, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    path = _path(name)
    out = tmp_path / "r.html"
    res = _invoke(["report", str(path), "-o", str(out)], monkeypatch, tmp_path)
    assert res.exit_code == 0, res.output
    html = out.read_text()
    assert name in html
    if FIRMWARE[name][1] == "multicopter" and "ground" not in name:
        # the replica tuned is ArduPilot's EKF3, and the logged wind is said to be no reference
        assert "ArduPilot EKF3" in html and "PX4 EKF2 (v1.13" not in html
        assert "not estimated by the autopilot" in html


@pytest.mark.data
def test_view_saves_the_flight(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    path = _path(WINDY)
    out = tmp_path / "v.rrd"
    res = _invoke(["view", str(path), "--save", str(out)], monkeypatch, tmp_path)
    assert res.exit_code == 0, res.output
    assert out.stat().st_size > 10_000 and out.read_bytes()[:3] == b"RRF"


@pytest.mark.data
def test_batch_rows_equal_identify(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    import pandas as pd

    names = ["copter34_ekf2_gusbus.BIN", "rover40_aadi.BIN"]
    paths = [str(_path(n)) for n in names]
    out = tmp_path / "fleet.parquet"
    res = _invoke(["batch", "identify", *paths, "--wind", "-o", str(out)], monkeypatch, tmp_path)
    assert res.exit_code == 0, res.output
    rows = pd.read_parquet(out).set_index("log")
    one = _invoke(["identify", paths[0], "--wind", "--json"], monkeypatch, tmp_path)
    d = json.loads(one.stdout)
    assert rows.loc[paths[0], "d1"] == pytest.approx(d["d"][0], rel=1e-12)
    assert rows.loc[paths[0], "d2"] == pytest.approx(d["d"][1], rel=1e-12)
    assert "rover" in str(rows.loc[paths[1], "error"])


@pytest.mark.data
def test_tune_known_wind_per_log(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    calm = [str(_path(n)) for n in ("delorean_calm_01.BIN", "delorean_calm_92.BIN")]
    args = ["tune", *calm, "--autopilot", "ardupilot", "--json"]
    held = _invoke([*args, "--known-wind", "0,0,0"], monkeypatch, tmp_path)
    assert held.exit_code == 0, held.output
    d = json.loads(held.stdout)
    assert d["model"]["wind"] is None  # both winds held, none fitted
    rows = {r["name"]: r for r in d["parameters"]}
    assert rows["EK3_DRAG_MCOEF"]["action"] == "set"
    mixed = _invoke([*args, "--known-wind", "0,0,0", "--known-wind", "fit"], monkeypatch, tmp_path)
    winds = json.loads(mixed.stdout)["model"]["wind"]
    assert winds[0] is None and winds[1] is not None  # the second log's wind is fitted
    bad = _invoke([*args, *["--known-wind", "0,0,0"] * 3], monkeypatch, tmp_path)
    assert bad.exit_code == 2
    lines = [ln for ln in bad.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "--known-wind" in lines[0] and "3 for 2 logs" in lines[0]


@pytest.mark.data
def test_wind_by_height_on_the_windy_log(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """Calibrated on the calm logs, the 10 m/s log's wind per height band: SITL's square law
    (SIM_WIND_SPD * sqrt(h / 60 m)) inside each band's interval at its median height."""
    calm = [str(_path(n)) for n in ("delorean_calm_01.BIN", "delorean_calm_92.BIN")]
    veh = tmp_path / "veh.toml"
    cal = _invoke(
        ["identify", *calm, "--known-wind", "0,0,0", "--axes", "xy", "--model", "quadratic",
         "-o", str(veh)],
        monkeypatch,
        tmp_path,
    )  # fmt: skip
    assert cal.exit_code == 0, cal.output
    res = _invoke(
        ["identify", str(_path(WINDY)), "--drag", str(veh), "--wind", "--json"],
        monkeypatch,
        tmp_path,
    )
    assert res.exit_code == 0, res.output
    prof = json.loads(res.stdout)["wind_by_height"]
    assert prof["changes_with_height"]
    for b in prof["bands"]:
        sitl = 10.0 * math.sqrt(max(b["h"], 0.0) / 60.0)
        lo, hi = b["ci95"][0]  # north: SIM_WIND_DIR 180, the wind blows towards the north
        assert lo < sitl < hi, (b, sitl)
        assert abs(b["wind"][1]) < 0.7
    pr = prof["profile"]
    assert pr["alpha_ci95"][0] < 0.5 < pr["alpha_ci95"][1]
