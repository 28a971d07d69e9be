"""The drag-fusion replicas run with the current and with the recommended parameters
(``quadlog.replay.dragfusion``): the recommended run is the one ``quadlog tune`` recommends,
and on a flight whose drag follows the model it finds the true wind where wrong current
parameters do not."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.identify.autopilot import tune
from quadlog.io import write_parquet
from quadlog.io.params import format_qgc_params
from quadlog.model.flightlog import FlightLog
from quadlog.replay import drag_fusion_replay, drag_fusion_replays, gains_from_vehicle, replay
from tests.identify.test_autopilot import WIND, _flight, _log

WRONG = {  # a vehicle tuned for another airframe: far too little drag
    "EKF2_MCOEF": 0.05,
    "EKF2_BCOEF_X": 150.0,
    "EKF2_BCOEF_Y": 150.0,
    "EKF2_DRAG_NOISE": 0.5,
    "EKF2_WIND_NSD": 0.05,
}


@pytest.fixture(autouse=True)
def _private_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("QUADLOG_CACHE_DIR", str(tmp_path / "cache"))


def _model_flight(seed: int, coefs: tuple[float, float, float] = (0.18, 40.0, 60.0)) -> FlightLog:
    return _log(_flight("px4", seed, n=6000, noise=0.3, coefs=coefs))  # bias (0.05, -0.03)


def test_recommended_run_finds_the_true_wind_where_the_current_parameters_do_not() -> None:
    log = _model_flight(31)
    run = drag_fusion_replays(log, "px4_drag", WRONG)
    rec = run.estimate.recommended
    assert rec is not None and rec.estimator == "ekf2"
    # the recommended run uses exactly what tune recommends for this log
    rows = tune([log], "px4", WRONG).to_dict()["parameters"]
    assert rec.recommendation == rows
    for r in rows:
        assert r["action"] == "set"
        assert rec.parameters[r["name"]] == r["recommended"]
        assert rec.estimate.parameters[r["name"]] == r["recommended"]
    assert rec.parameters["EKF2_WIND_NSD"] == WRONG["EKF2_WIND_NSD"]  # not tuned: kept
    half = slice(3000, None)
    err_cur, err_rec = [], []
    for c, true in zip("xy", WIND, strict=True):
        err_cur.append(abs(float(np.mean(run.columns[f"v_w_hat_px4_drag_{c}"][half])) - true))
        w = run.columns[f"v_w_hat_px4_drag_recommended_{c}"][half]
        err_rec.append(abs(float(np.mean(w)) - true))
    assert max(err_rec) < 0.2, err_rec
    assert max(err_cur) > 0.4, err_cur  # the wrong parameters miss it: the test can fail
    assert min(rec.estimate.fused_fraction) > 0.95


def test_ardupilot_recommended_run_finds_the_true_wind() -> None:
    wrong = {"EK3_DRAG_MCOEF": 0.05, "EK3_DRAG_BCOEF_X": 300.0, "EK3_DRAG_BCOEF_Y": 300.0}
    log = _log(_flight("ardupilot", 37, n=6000, noise=0.3))
    run = drag_fusion_replays(log, "ardupilot_drag", wrong)
    rec = run.estimate.recommended
    assert rec is not None and rec.estimator == "ekf3" and "EKF3" in rec.estimate.model
    rows = {r["name"]: r for r in rec.recommendation}
    assert rows["EK3_DRAG_BCOEF_X"]["action"] == "set"
    assert rec.parameters["EK3_DRAG_BCOEF_X"] == rows["EK3_DRAG_BCOEF_X"]["recommended"]
    for c, true in zip("xy", WIND, strict=True):
        w = run.columns[f"v_w_hat_ardupilot_drag_recommended_{c}"][3000:]
        assert abs(float(np.mean(w)) - true) < 0.2


def test_the_bias_state_learns_an_accelerometer_bias_the_wind_would_otherwise_absorb() -> None:
    """As the onboard filters, the replica estimates the accelerometer bias on body x and y;
    on a flight whose heading turns (3 pi) it separates from the wind."""
    f = _flight("px4", 11, n=6000, noise=0.3)
    f["acc"][:, :2] += np.array([0.20, -0.17])  # a bias of (0.25, -0.20) m/s^2 in all
    prm = {**WRONG, "EKF2_MCOEF": 0.18, "EKF2_BCOEF_X": 40.0, "EKF2_BCOEF_Y": 60.0}
    err = {}
    for on in (True, False):
        run = drag_fusion_replay(_log(f), "px4_drag", prm, bias_state=on)
        w = [float(np.mean(run.columns[f"v_w_hat_px4_drag_{c}"][3000:])) for c in "xy"]
        err[on] = np.abs(np.subtract(w, WIND))
        if on:
            b = run.estimate.accel_bias_last5s
            assert b is not None
            np.testing.assert_allclose(b, (0.25, -0.20), atol=0.05)
            assert "acc_bias_hat_px4_drag_x" in run.columns
            assert run.estimate.settings["bias_limit_m_s2"] == 0.4  # EKF2_ABL_LIM
        else:
            assert run.estimate.accel_bias_last5s is None
    assert max(err[True]) < 0.2, err
    assert max(err[False]) > 0.25, err  # without the state the wind takes the bias up


def test_keep_current_and_disable_are_what_the_recommended_run_uses() -> None:
    # no bluff-body drag: BCOEF_X/Y are "disable (0)", and the run uses 0 and says so
    log = _model_flight(32, coefs=(0.25, 0.0, 0.0))
    run = drag_fusion_replays(log, "px4_drag", WRONG)
    rec = run.estimate.recommended
    assert rec is not None
    acts = {r["name"]: r["action"] for r in rec.recommendation}
    assert acts["EKF2_BCOEF_X"] == acts["EKF2_BCOEF_Y"] == "disable (0)"
    assert rec.parameters["EKF2_BCOEF_X"] == rec.parameters["EKF2_BCOEF_Y"] == 0.0
    assert any(n.startswith("EKF2_BCOEF_X: disabled (0)") for n in rec.notes)
    assert rec.parameters["EKF2_MCOEF"] == pytest.approx(0.25, rel=0.03)
    w = run.columns["v_w_hat_px4_drag_recommended_x"][3000:]
    assert abs(float(np.mean(w)) - WIND[0]) < 0.2
    # no drag at all: every row "keep current", so the recommended run is the current one
    log = _model_flight(33, coefs=(0.0, 0.0, 0.0))
    run = drag_fusion_replays(log, "px4_drag", WRONG)
    rec = run.estimate.recommended
    assert rec is not None and all(r["action"] == "keep current" for r in rec.recommendation)
    assert all(rec.parameters[k] == v for k, v in WRONG.items())
    assert len(rec.notes) == 4 and all("kept at its current" in n for n in rec.notes)
    np.testing.assert_array_equal(
        run.columns["v_w_hat_px4_drag_x"], run.columns["v_w_hat_px4_drag_recommended_x"]
    )


def test_a_log_the_fit_refuses_has_no_recommended_run_and_says_why() -> None:
    f = _flight("px4", 34, n=3000)
    f["v"] *= 0.01  # hover: no speed excitation for the fit
    run = drag_fusion_replays(_log(f), "px4_drag", WRONG)
    assert run.estimate.recommended is None
    why = run.estimate.recommended_why
    assert why is not None and "no speed excitation" in why
    assert "v_w_hat_px4_drag_recommended_x" not in run.columns
    assert any("no recommended run" in w for w in run.warnings)


def test_replay_summary_holds_both_runs_beside_the_wso() -> None:
    log = _model_flight(35)
    res = replay(
        log,
        [0.3, 0.3, 0.0],
        gains_from_vehicle("5inch"),
        estimators=["wso", "px4_drag"],
        methods=[],
        drag_params=WRONG,
    )
    d = res.to_dict()["estimators"]["px4_drag"]
    assert set(d) >= {"recommended", "wso_wind", "air_density_kg_m3"}
    rec = d["recommended"]["estimate"]
    assert rec["wso_wind"]["window"] == "second half of the flight"
    # the comparison is the replica's mean minus the WSO's over the same samples
    np.testing.assert_allclose(
        np.subtract(rec["wso_wind"]["replica_mean"], rec["wso_wind"]["wso_mean"]),
        rec["wso_wind"]["mean_difference"],
        atol=1e-12,
    )
    t = res.t
    half = t >= t[0] + 0.5 * (t[-1] - t[0])
    wso_x = res.columns["v_w_hat_x"][half]
    assert rec["wso_wind"]["wso_mean"][0] == pytest.approx(float(np.mean(wso_x)))
    assert "v_w_hat_px4_drag_recommended_y" in res.columns


def test_cli_replay_json_has_the_recommended_run(tmp_path: Path) -> None:
    lg = tmp_path / "f.parquet"
    write_parquet(_model_flight(36), lg)
    prm = tmp_path / "v.params"
    prm.write_text(format_qgc_params(WRONG))
    args = ["replay", str(lg), "--estimators", "px4_drag", "--params", str(prm), "--json"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)["estimators"]["px4_drag"]
    assert d["parameters"]["EKF2_BCOEF_X"] == 150.0
    est = d["recommended"]["estimate"]
    np.testing.assert_allclose(est["v_w_hat_mean_last5s"], WIND, atol=0.3)
    bx = next(r for r in d["recommended"]["recommendation"] if r["name"] == "EKF2_BCOEF_X")
    assert est["parameters"]["EKF2_BCOEF_X"] == bx["recommended"]


@pytest.mark.data
def test_auterion_replica_is_limited_by_the_logged_accelerometer_not_its_model() -> None:
    """The v1.9 Auterion log (ECL drag fusion on): with the log's own accelerometer samples
    (one 4 ms integral each, 9.6 Hz) the replica misses the logged wind by metres per second;
    fed the drag samples the onboard filter fused (reconstructed from its logged innovations
    and wind states: ``meas = pred(w_onboard) - innov``), the same replica tracks it. The
    difference is in the data: the logged samples scatter 3.5-4.8 m/s^2 in the air, the
    onboard's means of at least 5 filter-rate IMU samples under 1 m/s^2."""
    from pyulog import ULog

    from quadlog.core.rotations import quat_to_rot
    from quadlog.io.ingest import open_log
    from quadlog.io.params import read_ulog_parameters
    from tests.paths import SHARED_DATA

    path = SHARED_DATA / "ulog" / "auterion_quad_dragfusion.ulg"
    if not path.is_file():
        pytest.skip(f"{SHARED_DATA} is absent (real third-party logs are not in the repository)")
    lg, prm = open_log(path), read_ulog_parameters(path)
    topics = {d.name: d.data for d in ULog(str(path)).data_list if d.multi_id == 0}
    es, inn, we = topics["estimator_status"], topics["ekf2_innovations"], topics["wind_estimate"]
    # the boot time of the log's t = 0: where the wind_estimate topic matches its column
    tw = we["timestamp"] / 1e6
    cand = np.arange(tw[0] - 10.0, tw[0] + 10.0, 0.005)
    miss = [
        np.mean((np.interp(lg.t + o, tw, we["windspeed_north"]) - lg["px4_wind_x"]) ** 2)
        for o in cand
    ]
    off = float(cand[int(np.argmin(miss))])
    assert min(miss) < 1e-6

    def at(t_us: np.ndarray, x: np.ndarray) -> np.ndarray:
        return np.asarray(np.interp(lg.t + off, t_us / 1e6, x))

    w_on = np.stack(
        [at(es["timestamp"], es["states[22]"]), at(es["timestamp"], es["states[23]"])], 1
    )
    rel = lg.v.copy()
    rel[:, :2] -= w_on
    ub = np.einsum("nji,nj->ni", quat_to_rot(lg.q), rel)
    assert "EKF2_MCOEF" not in prm  # the ECL's per-axis bluff-body model
    pred = -0.5 * 1.225 / prm["EKF2_BCOEF_X"] * ub[:, :2] * np.abs(ub[:, :2])
    innov = np.stack([at(inn["timestamp"], inn[f"drag_innov[{a}]"]) for a in (0, 1)], 1)
    onboard = pred - innov
    air = (lg.t > 8.0) & (lg.t < 42.0)
    logged_std = lg.vec("acc")[air, :2].std(axis=0)
    assert np.all(logged_std > 3.0) and np.all(onboard[air].std(axis=0) < 1.3)
    cols = lg.to_dict()
    cols["acc_x"], cols["acc_y"] = onboard[:, 0], onboard[:, 1]
    fed = FlightLog(cols, lg.meta, source=lg.source)
    rms = {}
    for what, flight in (("logged", lg), ("onboard", fed)):
        comp = drag_fusion_replay(flight, "px4_drag", prm).estimate.autopilot_wind
        assert comp is not None
        rms[what] = np.array(comp.rms_difference)
    assert rms["logged"][0] > 2.0, rms  # metres per second off on x with the logged samples
    assert np.all(rms["onboard"] < 0.8) and rms["onboard"][0] < 0.25 * rms["logged"][0], rms
