"""The ArduPilot profile on the real SITL logs of ``../shared/data/ardupilot``: the columns against
the log's own records and the simulator's truth, the EKF core and IMU chosen, the autopilot wind
marked "not estimated", the vehicle refusals, and the SITL wind model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from quadlog.core.rotations import quat_to_rot
from quadlog.io import open_log
from quadlog.io.containers.dataflash import read_dataflash
from quadlog.io.profiles.ardupilot import sitl_wind_ned
from quadlog.model.flightlog import implausible
from tests.paths import SHARED_DATA

AP = SHARED_DATA / "ardupilot"


def _path(name: str) -> Path:
    p = AP / name
    if not p.is_file():
        pytest.skip(f"ArduPilot test data not available ({p} is absent; see MANIFEST-ardupilot.md)")
    return p


@pytest.mark.data
@pytest.mark.parametrize(
    ("name", "ekf", "kf1"),
    [("delorean_wind10_166.BIN", 3, "XKF1"), ("copter34_ekf2_gusbus.BIN", 2, "NKF1")],
)
def test_position_and_velocity_are_the_primary_cores_records(name: str, ekf: int, kf1: str) -> None:
    path = _path(name)
    log = open_log(path, cache=False)
    info = log.meta.extra["ardupilot"]
    assert info["ekf"]["ekf"] == ekf and info["ekf"]["core"] == 0  # XKF4/NKF4.PI is 0 throughout
    raw = read_dataflash(path, [kf1])
    s = raw.series[kf1]
    m = np.asarray(s.fields["C"]) == 0 if "C" in s.fields else np.ones(len(s), bool)
    t_us = s.fields["TimeUS"][m].astype(np.int64)
    t0 = int(info["start_time_ns"]) // 1000
    k = np.searchsorted(t_us, t0 + np.round(log.t * 1e6).astype(np.int64))
    assert np.array_equal(log["p_x"], s.field("PN")[m][k])  # exact: the time base is XKF1
    assert np.array_equal(log["v_z"], s.field("VD")[m][k])


@pytest.mark.data
def test_attitude_and_position_follow_the_simulators_truth() -> None:
    log = open_log(_path("copter46_hover_ostap.BIN"), cache=False)
    # XKQ read as body-to-NED, scalar first: SITL's own attitude (SIM.Q) within a degree (the
    # EKF's yaw converges on the ground from 2.6 degrees, in flight it is within 0.3)
    r = quat_to_rot(log.q)
    rt = quat_to_rot(log.vec("q_true", ("w", "x", "y", "z")))
    rel = np.einsum("nji,njk->nik", r, rt)
    angle = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    up = (np.percentile(log["p_z"], 95) - log["p_z"]) > 1.0
    assert np.median(angle[up]) < 1.0 and angle.max() < 3.0
    # EKF position against SIM2 (moved onto the EKF origin): within 1 m
    err = np.linalg.norm(log.p - log.vec("p_true"), axis=1)
    assert np.percentile(err, 95) < 1.0
    # the specific force rotated into NED reads -g on z (FRD accelerometer, NED attitude)
    f = np.einsum("nij,nj->ni", r, log.vec("acc"))
    assert abs(np.mean(f[:, 2]) + 9.80665) < 0.3


@pytest.mark.data
def test_autopilot_wind_not_estimated_is_not_a_column() -> None:
    log = open_log(_path("delorean_wind10_166.BIN"), cache=False)
    aw = log.meta.extra["ardupilot"]["autopilot_wind"]
    assert aw["status"] == "not estimated by the autopilot"
    assert "px4_wind_x" not in log and "px4_wind_y" not in log
    raw = read_dataflash(_path("delorean_wind10_166.BIN"), ["XKF2"])
    assert not np.any(raw.series["XKF2"].field("VWN"))  # the EKF's wind is exactly 0 there


@pytest.mark.data
def test_sitl_wind_column_and_parameters() -> None:
    log = open_log(_path("delorean_wind10_166.BIN"), cache=False)
    sim = log.meta.extra["ardupilot"]["sim_wind"]
    assert sim["SIM_WIND_SPD"] == 10.0 and sim["SIM_WIND_DIR"] == 180.0
    assert log.meta.true_wind == sim
    # from the south: the air moves north; square law below 60 m
    assert np.all(log["wind_x"] >= 0) and np.all(np.abs(log["wind_y"]) < 1e-12)
    assert np.max(log["wind_x"]) <= 10.0 * np.sqrt(sim["height_flown_m"]["max"] / 60.0) + 1e-9


def test_sitl_wind_model() -> None:
    p = {"SIM_WIND_SPD": 10.0, "SIM_WIND_DIR": 180.0, "SIM_WIND_T": 0, "SIM_WIND_T_ALT": 60.0}
    res = sitl_wind_ned(p, np.array([-3.0, 15.0, 60.0, 90.0]))
    assert res is not None
    w, _ = res
    assert np.allclose(w[:, 0], [0.0, 5.0, 10.0, 10.0]) and np.allclose(w[:, 1:], 0.0)
    east = sitl_wind_ned({**p, "SIM_WIND_DIR": 270.0, "SIM_WIND_T": 1}, np.array([1.0]))
    assert east is not None and np.allclose(east[0], [[0.0, 10.0, 0.0]])  # from the west
    assert sitl_wind_ned({}, np.array([1.0])) is None


@pytest.mark.data
def test_rover_and_grounded_logs_are_profiled_but_refused_by_the_fits() -> None:
    rover = open_log(_path("rover40_aadi.BIN"), cache=False)
    why = implausible(rover)
    assert why is not None and "rover" in why and "ArduRover V4.0.0" in why and "\n" not in why
    grounded = open_log(_path("copter47_ground_adgfuzz.BIN"), cache=False)
    why = implausible(grounded)
    assert why is not None and "never leaves the ground" in why
    flown = open_log(_path("copter46_hover_ostap.BIN"), cache=False)
    assert implausible(flown) is None and 6.0 < flown.meta.extra["airborne_s"] < 9.0


@pytest.mark.data
def test_thrust_and_air_density() -> None:
    log = open_log(_path("delorean_calm_01.BIN"), cache=False)
    info = log.meta.extra["ardupilot"]
    hover = info["motor_model"]["MOT_THST_HOVER"]
    up = (np.percentile(log["p_z"], 95) - log["p_z"]) > 5.0
    # in flight the collective thrust demand sits around the hover value
    assert abs(np.median(log["thrust_normalized"][up]) - hover) < 0.1
    # the motors' thrust fractions (RCOU through the motor model) average the collective
    mc = np.mean([log[f"motor_command_{i}"] for i in range(1, 5)], axis=0)
    assert abs(np.median(mc[up] - log["thrust_normalized"][up])) < 0.05
    assert 1.0 < info["air_density"]["mean"] < 1.3
