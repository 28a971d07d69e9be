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


def _with(log: FlightLog, **cols: np.ndarray) -> FlightLog:
    return FlightLog({**log.to_dict(), **cols}, log.meta, source=log.source)


def test_the_logged_bias_is_subtracted_and_no_bias_is_learned_from_drag() -> None:
    """As the firmware (its drag fusion puts gain on the wind states only), the replica takes
    the EKF's logged accelerometer bias and subtracts it: with the bias logged the true wind
    comes out; without it the same run's wind takes the bias up (the test can fail)."""
    f = _flight("px4", 11, n=6000, noise=0.3)
    f["acc"][:, :2] += np.array([0.20, -0.17])  # a bias of (0.25, -0.20) m/s^2 in all
    prm = {**WRONG, "EKF2_MCOEF": 0.18, "EKF2_BCOEF_X": 40.0, "EKF2_BCOEF_Y": 60.0}
    n = len(f["t"])
    err = {}
    for logged in (True, False):
        log = _log(f)
        if logged:
            log = _with(
                log,
                acc_bias_x=np.full(n, 0.25),
                acc_bias_y=np.full(n, -0.20),
                acc_bias_z=np.zeros(n),
            )
        run = drag_fusion_replay(log, "px4_drag", prm)
        w = [float(np.mean(run.columns[f"v_w_hat_px4_drag_{c}"][3000:])) for c in "xy"]
        err[logged] = np.abs(np.subtract(w, WIND))
        assert run.estimate.accel_bias_last5s is None  # no bias state
        assert not any(k.startswith("acc_bias_hat") for k in run.columns)
        if logged:
            assert run.estimate.accel_bias_used_last5s == pytest.approx([0.25, -0.20])
            assert "logged accelerometer bias" in run.estimate.inputs["bias"]
    assert max(err[True]) < 0.2, err
    assert max(err[False]) > 0.25, err


def test_firmware_samples_are_fused_with_their_count_and_only_in_air() -> None:
    """Drag samples given as means of n firmware samples (drag_acc_*, drag_acc_n): a time-base
    sample with n = 0 is not fused, the replica is NaN on the ground (landed) and where the
    velocity is invalid, and it starts from the logged wind state at the first in-air
    sample."""
    f = _flight("px4", 12, n=6000, noise=0.3)
    n = len(f["t"])
    landed = np.zeros(n)
    landed[:500] = 1.0  # on the ground for the first 10 s
    valid = np.ones(n)
    valid[4000:4200] = 0.0
    count = np.full(n, 2.0)
    count[1::7] = 0.0  # no drag sample there
    log = _with(
        _log(f),
        drag_acc_x=f["acc"][:, 0],
        drag_acc_y=f["acc"][:, 1],
        drag_acc_n=count,
        landed=landed,
        valid_v_xy=valid,
        px4_wind_x=np.full(n, 0.7),
        px4_wind_y=np.full(n, -0.5),
        px4_wind_var_x=np.full(n, 0.04),
        px4_wind_var_y=np.full(n, 0.04),
    )
    prm = {**WRONG, "EKF2_MCOEF": 0.18, "EKF2_BCOEF_X": 40.0, "EKF2_BCOEF_Y": 60.0}
    run = drag_fusion_replay(log, "px4_drag", prm)
    wx = run.columns["v_w_hat_px4_drag_x"]
    assert np.all(np.isnan(wx[:500])) and np.all(np.isnan(wx[4000:4200]))
    assert np.all(np.isfinite(wx[500:4000])) and np.all(np.isfinite(wx[4200:]))
    assert wx[500] == 0.7 and run.columns["v_w_hat_px4_drag_y"][500] == -0.5  # logged start
    assert run.columns["wind_var_px4_drag_x"][500] == 0.04
    innov = run.columns["drag_innov_px4_drag_x"]
    none = (count == 0) & (np.arange(n) >= 500)
    assert np.all(np.isnan(innov[none])) and np.all(
        np.isfinite(innov[~none & (landed == 0) & (valid != 0)])
    )
    assert "drag_acc_x/y" in run.estimate.inputs["drag_samples"]
    w = [float(np.nanmean(run.columns[f"v_w_hat_px4_drag_{c}"][3000:])) for c in "xy"]
    np.testing.assert_allclose(w, WIND, atol=0.2)
    comp = run.estimate.autopilot_wind
    assert comp is not None and comp.window == "second half of the in-air flight"
    # the mean of n samples is fused with r / n: the wind variance falls faster with n = 4
    quad = drag_fusion_replay(_with(log, drag_acc_n=2.0 * count), "px4_drag", prm)
    assert quad.columns["wind_var_px4_drag_x"][-1] < run.columns["wind_var_px4_drag_x"][-1]


def test_no_replica_where_the_velocity_is_never_valid() -> None:
    f = _flight("px4", 13, n=3000)
    n = len(f["t"])
    run = drag_fusion_replays(_with(_log(f), valid_v_xy=np.zeros(n)), "px4_drag", WRONG)
    assert np.all(np.isnan(run.columns["v_w_hat_px4_drag_x"]))
    e = run.estimate
    assert e.v_w_hat_mean_last5s == [None, None] and e.autopilot_wind is None
    assert e.refused is not None and "velocity is invalid on every sample" in e.refused
    assert e.recommended is None and e.recommended_why is not None


def test_the_air_density_is_the_logs_unless_given() -> None:
    f = _flight("px4", 14, n=3000)
    n = len(f["t"])
    log = _with(_log(f), air_density=np.full(n, 1.1))
    assert drag_fusion_replay(log, "px4_drag", WRONG).estimate.air_density_kg_m3 == 1.1
    given = drag_fusion_replay(log, "px4_drag", WRONG, air_density=1.0).estimate
    assert given.air_density_kg_m3 == 1.0 and "given" in given.inputs["air_density"]
    none = drag_fusion_replay(_log(f), "px4_drag", WRONG).estimate
    assert none.air_density_kg_m3 == 1.225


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
    assert rec["wso_wind"]["window"] == "second half of the in-air flight"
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


def _ulog(name: str) -> Path:
    from tests.paths import SHARED_DATA

    path = SHARED_DATA / "ulog" / name
    if not path.is_file():
        pytest.skip(f"{SHARED_DATA} is absent (real third-party logs are not in the repository)")
    return path


@pytest.mark.data
def test_auterion_replica_is_fed_the_ekfs_own_measurement_and_refused_with_the_reason() -> None:
    """The v1.9 Auterion log (ECL drag fusion on) holds single 4 ms integrals at 9 Hz, not the
    IMU means the EKF fuses: the profile rebuilds the EKF's own measurement from its logged
    innovations and states (pred - innov). At the logged wind the replica's innovations are
    then the logged ones (mean within 0.02 m/s^2 of theirs), and its scatter that of the EKF's
    samples (under 1.3 m/s^2, where the logged accelerometer scatters 3.9 / 5.7). The replica,
    fed 1 in 4 of those samples, comes within 0.3 m/s of the logged wind north but not east
    (the ECL's wind also moves with GPS velocity fusion): it is refused with that reason."""
    from quadlog.core.rotations import quat_to_rot
    from quadlog.identify.autopilot import px4_firmware_specific_force
    from quadlog.io.ingest import open_log
    from quadlog.io.params import read_ulog_parameters

    path = _ulog("auterion_quad_dragfusion.ulg")
    lg, prm = open_log(path), read_ulog_parameters(path)
    info = lg.meta.extra["ulog"]["drag_samples"]
    assert info["source"] == "rebuilt" and info["sensor_combined"]["coverage"] < 0.05
    n = lg["px4_drag_meas_n"] > 0
    assert int(lg["px4_drag_meas_n"].sum()) == info["rebuilt"]["n_samples"]
    meas = np.stack([lg["px4_drag_meas_x"], lg["px4_drag_meas_y"]], 1)[n]
    air = lg["landed"][n] == 0
    assert np.all(meas[air].std(axis=0) < 1.3)
    assert np.all(lg.vec("acc")[lg["landed"] == 0, :2].std(axis=0) > 3.5)
    rel = lg.v.copy()
    rel[:, 0] -= lg["px4_wind_x"]
    rel[:, 1] -= lg["px4_wind_y"]
    u = np.einsum("nji,nj->ni", quat_to_rot(lg.q), rel)
    innov = px4_firmware_specific_force(u, prm, lg["air_density"].mean())[n] - meas
    assert np.all(np.abs(innov.mean(axis=0)) < 0.06)
    assert np.sqrt(np.mean(innov**2, axis=0)) == pytest.approx([0.95, 1.21], abs=0.1)
    run = drag_fusion_replays(lg, "px4_drag", prm)
    e = run.estimate
    assert e.air_density_kg_m3 == pytest.approx(1.1645, abs=1e-3)  # vehicle_air_data.rho
    comp = e.autopilot_wind
    assert comp is not None
    diff = np.abs(comp.mean_difference)
    assert diff[0] < 0.3 and diff[1] > 0.5, diff
    assert e.trusted is False and e.v_w_hat_mean_last5s == [None, None]
    assert e.refused is not None and "1 in 4 of the drag samples" in e.refused
    assert any("cannot be trusted" in w for w in run.warnings)


@pytest.mark.data
def test_no_replica_on_the_dead_reckoned_velocity_of_the_no_gps_log() -> None:
    """The no-GPS log dead-reckons (valid_v_xy 0 throughout): no replica anywhere, where the
    replica used to climb to 12 m/s on the drifting velocity."""
    from quadlog.io.ingest import open_log
    from quadlog.io.params import read_ulog_parameters

    path = _ulog("auterion_quad_nogps.ulg")
    lg, prm = open_log(path), read_ulog_parameters(path)
    assert not np.any(lg["valid_v_xy"])
    assert lg.meta.extra["ulog"]["drag_samples"]["source"] == "sensor_combined"
    run = drag_fusion_replays(lg, "px4_drag", prm)
    for c in ("x", "y"):
        assert np.all(np.isnan(run.columns[f"v_w_hat_px4_drag_{c}"]))
    assert run.estimate.refused is not None
    assert "velocity is invalid on every sample" in run.estimate.refused
