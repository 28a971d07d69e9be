"""MAVLink telemetry logs (``.tlog``) written here with pymavlink's own MAVLink encoder: detected
by content, listed with their counts and rates, identified where the rates allow (D and the
wind of the simulated flight they carry) and refused in one line with the rates otherwise."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.core.rotations import quat_to_rot
from quadlog.io import open_log
from quadlog.io.detect import detect_format
from quadlog.io.errors import LogReadError
from quadlog.io.registry import scan_raw
from quadlog.model.flightlog import FlightLog
from quadlog.sim.scenario import load_scenario
from quadlog.sim.simulate import simulate

mav = pytest.importorskip("pymavlink.dialects.v20.ardupilotmega")

T0_US = 1_700_000_000_000_000  # a Unix time in microseconds


def _flight() -> FlightLog:
    return simulate(load_scenario("excitation-wind"), "drag_utilization", seed=0).log


def write_tlog(path: Path, log: FlightLog, rate_hz: float) -> dict[str, int]:
    """The flight as a vehicle (system 1) streams it at ``rate_hz``, with the ground
    station's own heartbeat (system 255) once a second; the counts written per type."""
    veh = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    gcs = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    step = max(1, round(1.0 / (rate_hz * float(np.median(np.diff(log.t))))))
    counts: dict[str, int] = {}
    r = quat_to_rot(log.q)
    with path.open("wb") as fh:

        def put(t: float, msg: object, link: object = veh) -> None:
            fh.write(struct.pack(">Q", T0_US + round(t * 1e6)) + msg.pack(link))  # type: ignore[attr-defined]
            if link is veh:
                name = type(msg).__name__
                counts[name] = counts.get(name, 0) + 1

        last_hb = -1.0
        for k in range(0, len(log), step):
            t = float(log.t[k])
            ms = round(t * 1000)
            if t - last_hb >= 1.0:
                put(t, mav.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3))
                put(t, mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3), gcs)
                last_hb = t
            p, v, q = log.p[k], log.v[k], log.q[k]
            put(t, mav.MAVLink_local_position_ned_message(ms, *p, *v))
            w = log.vec("omega")[k]
            put(t, mav.MAVLink_attitude_quaternion_message(ms, *q, *w, [0.0] * 4))
            a = log.vec("acc")[k]
            put(
                t,
                mav.MAVLink_highres_imu_message(
                    round(t * 1e6), *a, *w, 0, 0, 0, 1013.0, 0.0, 0.0, 20.0, 0x3F, 0
                ),
            )
    assert np.allclose(np.einsum("nij,nj->ni", r[:1], log.vec("acc")[:1])[0, 2], -9.8, atol=3)
    return counts


def test_detected_scanned_and_read(tmp_path: Path) -> None:
    log = _flight()
    path = tmp_path / "flight.tlog"
    counts = write_tlog(path, log, 50.0)
    assert detect_format(path) == "tlog"
    raw = scan_raw(path)
    got = {t.topic: t.count for t in raw.topics}
    want = {
        n.removeprefix("MAVLink_").removesuffix("_message").upper(): c for n, c in counts.items()
    }
    assert got == want  # the vehicle's messages only: the GCS heartbeats are not its
    assert raw.metadata["systems"] == {"1": counts["MAVLink_local_position_ned_message"] * 3}
    fl = open_log(path, cache=False)
    k = np.searchsorted(log.t, fl.t[10])
    np.testing.assert_allclose(fl["v_x"][10], log["v_x"][k], rtol=1e-6)  # float32 on the wire
    np.testing.assert_allclose(fl.q[10], log.q[k], atol=1e-6)
    bad = tmp_path / "x.tlog"
    bad.write_bytes(b"\x00" * 64)
    with pytest.raises(LogReadError, match="not a MAVLink telemetry log"):
        detect_format(bad)


def test_info_rates_and_identify_where_they_allow(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("QUADLOG_CACHE_DIR", str(tmp_path / "cache"))
    log = _flight()
    fast, slow = tmp_path / "fast.tlog", tmp_path / "slow.tlog"
    write_tlog(fast, log, 50.0)
    write_tlog(slow, log, 4.0)
    run = CliRunner()
    info = json.loads(run.invoke(app, ["info", str(slow), "--json"]).stdout)
    rates = {t["topic"]: t["rate_hz"] for t in info["topics"]}
    assert rates["LOCAL_POSITION_NED"] == pytest.approx(4.0, rel=0.05)
    assert rates["HEARTBEAT"] == pytest.approx(1.0, rel=0.1)
    assert info["identification"]["possible"] is False
    res = run.invoke(app, ["identify", str(slow), "--wind"])
    assert res.exit_code == 2
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "LOCAL_POSITION_NED 4.0 Hz" in lines[0] and "10 Hz" in lines[0]
    info = json.loads(run.invoke(app, ["info", str(fast), "--json"]).stdout)
    assert info["identification"]["possible"] is True and "acc_x" in info["columns"]
    res = run.invoke(app, ["identify", str(fast), "--wind", "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    truth_d = log.meta.true_d
    assert truth_d is not None
    for i in (0, 1):
        lo, hi = d["d_ci95"][i]
        assert lo - 0.02 < truth_d[i] < hi + 0.02, (i, d["d_ci95"][i], truth_d)
    assert abs(d["wind"][0] - 1.5) < 0.3 and abs(d["wind"][1] + 1.0) < 0.3
