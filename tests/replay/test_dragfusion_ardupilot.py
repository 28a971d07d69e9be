"""The ArduPilot drag-fusion replica (``ardupilot_drag``) on the DeLorean SITL logs: fed what EKF3
fuses (0.2 s means of the IMU, its logged bias, in air only), ``tune --autopilot ardupilot``
against the drag SITL's frame model applies, and the replica's wind against the simulator's."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from quadlog.identify.autopilot import tune
from quadlog.identify.sitl import sitl_frame_drag, sitl_implied_ekf3
from quadlog.io import open_log
from quadlog.io.containers.dataflash import instance_mask, read_dataflash
from quadlog.io.profiles.ardupilot import EKF3_DRAG_WINDOW_S
from quadlog.model.flightlog import FlightLog
from quadlog.replay.dragfusion import drag_fusion_replay
from tests.paths import SHARED_DATA

AP = SHARED_DATA / "ardupilot"
CALM = ("delorean_calm_01.BIN", "delorean_calm_92.BIN")
WINDY = "delorean_wind10_166.BIN"


def _path(name: str) -> Path:
    p = AP / name
    if not p.is_file():
        pytest.skip(f"ArduPilot test data not available ({p} is absent; see MANIFEST-ardupilot.md)")
    return p


_LOGS: dict[str, FlightLog] = {}


def _log(name: str) -> FlightLog:
    if name not in _LOGS:
        _LOGS[name] = open_log(_path(name), cache=False)
    return _LOGS[name]


@pytest.mark.data
def test_drag_samples_are_ekf3_window_means_of_the_imu() -> None:
    path = _path(WINDY)
    log = _log(WINDY)
    raw = read_dataflash(path, ["IMU"])
    s = raw.series["IMU"]
    m = instance_mask(s, 0, raw)
    ax = s.field("AccX")[m]
    t_imu = (s.stamp_ns[m] - int(log.meta.extra["ardupilot"]["start_time_ns"])) / 1e9
    k = log.meta.extra["ardupilot"]["drag_samples"]["window_imu_samples"]
    assert k == 5 and k * 0.04 > EKF3_DRAG_WINDOW_S > (k - 1) * 0.04  # 25 Hz IMU, 0.194 s
    n = (ax.shape[0] // k) * k
    # EKF3 accumulates delta velocities and their time: sum(a dt) / sum(dt) per window, dt the
    # logged sample's period
    dt = np.diff(t_imu, prepend=t_imu[0] - np.median(np.diff(t_imu)))[:n].reshape(-1, k)
    means = (ax[:n].reshape(-1, k) * dt).sum(axis=1) / dt.sum(axis=1)
    times = t_imu[:n].reshape(-1, k).mean(axis=1)
    inside = (times >= log.t[0]) & (times <= log.t[-1])
    assert int(log["drag_acc_n"].sum()) == int(inside.sum())  # every window, once
    # each time-base sample with one drag sample holds the mean of its window
    one = np.flatnonzero(log["drag_acc_n"] == 1)
    idx = np.searchsorted(0.5 * (log.t[1:] + log.t[:-1]), times[inside])
    got = dict(zip(idx.tolist(), means[inside].tolist(), strict=True))
    sample = one[:: max(1, one.size // 50)]
    np.testing.assert_allclose(log["drag_acc_x"][sample], [got[i] for i in sample], rtol=1e-12)


@pytest.mark.data
def test_bias_and_land_state_are_the_logs() -> None:
    path = _path(WINDY)
    log = _log(WINDY)
    raw = read_dataflash(path, ["XKF2", "EV"])
    x2 = raw.series["XKF2"]
    m = instance_mask(x2, 0, raw)
    t0 = int(log.meta.extra["ardupilot"]["start_time_ns"])
    bias = np.interp(log.t, (x2.stamp_ns[m] - t0) / 1e9, x2.field("AX")[m])
    np.testing.assert_allclose(log["acc_bias_x"], bias, atol=1e-12)
    ev = raw.series["EV"]
    ids = ev.fields["Id"].astype(int)
    t_up = (ev.stamp_ns[ids == 28][0] - t0) / 1e9  # NOT_LANDED
    t_down = (ev.stamp_ns[ids == 18][0] - t0) / 1e9  # LAND_COMPLETE
    air = log["landed"] == 0
    assert np.array_equal(air, (log.t >= t_up) & (log.t < t_down))
    run = drag_fusion_replay(log, "ardupilot_drag", {"EK3_DRAG_MCOEF": 0.25})
    defined = np.isfinite(run.columns["v_w_hat_ardupilot_drag_x"])
    # fused only in air, from the first in-air drag sample (at most one sample later)
    assert not defined[~air].any() and int(np.count_nonzero(air & ~defined)) <= 1
    assert "exactly 0" in run.estimate.inputs["start"]


def _calm_fit() -> dict[str, tuple[float, tuple[float, float] | None, str]]:
    logs = [_log(n) for n in CALM]
    res = tune(logs, "ardupilot", logs[0].meta.extra["parameters"], known_wind=[(0, 0), (0, 0)])
    return {r.name: (r.recommended or 0.0, r.ci95, r.action) for r in res.rows}


@pytest.mark.data
def test_tune_on_calm_sitl_logs_recovers_the_frame_models_drag() -> None:
    rows = _calm_fit()
    # the drag SITL applies at the calm flights' 50 m above the 584 m home, as EKF3 of 4.1
    # (rho = 1.225 sqrt(EAS2TAS), EAS2TAS from the log's baro density) would have to model it
    rho = float(np.median(_log(CALM[0])["air_density"]))
    drag = sitl_frame_drag(584.09 + 50.0)
    hover = sitl_implied_ekf3(drag, math.sqrt(1.225 / rho), "sqrt_eas2tas", 0.0)
    cruise = sitl_implied_ekf3(drag, math.sqrt(1.225 / rho), "sqrt_eas2tas", 30.0)
    _, m_ci, m_act = rows["EK3_DRAG_MCOEF"]
    _, b_ci, b_act = rows["EK3_DRAG_BCOEF_X"]
    assert m_act == "set" and b_act == "set" and m_ci is not None and b_ci is not None
    # the momentum term grows with the thrust (1/sqrt(cos tilt)): the interval meets that range
    assert m_ci[0] < cruise["EK3_DRAG_MCOEF"] and m_ci[1] > hover["EK3_DRAG_MCOEF"]
    assert b_ci[0] < hover["EK3_DRAG_BCOEF_X"] < b_ci[1]
    # the y axis is not excited (straight legs): no BCOEF_Y is recommended
    assert rows["EK3_DRAG_BCOEF_Y"][2] == "disable (0)"


@pytest.mark.data
def test_replica_with_the_recommended_values_follows_the_simulators_wind() -> None:
    rows = _calm_fit()
    log = _log(WINDY)
    params = {**log.meta.extra["parameters"], **{k: v[0] for k, v in rows.items()}}
    cruise = (log.t > 20.0) & (log.t < 58.0)  # the 10 m/s leg, climbing from 15 to 31 m
    truth = np.stack([log["wind_x"], log["wind_y"]], axis=1)[cruise]
    err = {}
    for nse in (0.2, 1.0):
        run = drag_fusion_replay(log, "ardupilot_drag", {**params, "EK3_WIND_P_NSE": nse})
        w = np.stack([run.columns[f"v_w_hat_ardupilot_drag_{c}"] for c in "xy"], axis=1)
        err[nse] = np.mean(w[cruise] - truth, axis=0)
    # the drag model is right: a fast wind state follows the simulator's within 0.3 m/s ...
    assert np.all(np.abs(err[1.0]) < 0.3), err
    # ... and the log's EK3_WIND_P_NSE 0.2 lags a wind that grows with height by about 1 m/s
    assert -1.2 < err[0.2][0] < -0.7 and abs(err[0.2][1]) < 0.3, err
