"""PX4 ULog ingest: the raw reader, the PX4 profile (FlightLog columns) and bad input.

The real logs live in ``../shared/data/ulog`` (see its MANIFEST-ulog.md); tests that need them
are skipped when that folder is absent. The synthetic tests (slerp, the profile on a hand-built
RawLog, bad input) always run.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pyulog import ULog

from quadlog.core.rotations import quat_to_rot
from quadlog.core.signal import slerp  # the slerp the ULog reader uses
from quadlog.io.containers.ulog import read_ulog, scan_ulog
from quadlog.io.errors import LogReadError
from quadlog.io.profiles.px4 import PX4_PROFILE_TOPICS, ulog_to_flightlog_columns
from quadlog.io.raw import RawLog, Series, TopicInfo
from quadlog.model.flightlog import FlightLog, LogMeta
from tests.paths import SHARED_DATA

DATA = SHARED_DATA
ULOG_DIR = DATA / "ulog"
LOG61 = "fsyrh_octo_log61.ulg"
LOG123 = "fsyrh_octo_log123.ulg"
DRAG = "auterion_quad_dragfusion.ulg"
NOGPS = "auterion_quad_nogps.ulg"
ALL_LOGS = (LOG61, LOG123, DRAG, NOGPS)

G = 9.80665


def _path(name: str) -> Path:
    p = ULOG_DIR / name
    if not p.is_file():
        pytest.skip(f"real ULog test data not available ({p} is absent; see MANIFEST-ulog.md)")
    return p


_CACHE: dict[str, tuple[RawLog, dict[str, np.ndarray], dict[str, Any]]] = {}


def _profile(name: str) -> tuple[RawLog, dict[str, np.ndarray], dict[str, Any]]:
    if name not in _CACHE:
        raw = read_ulog(_path(name), PX4_PROFILE_TOPICS)
        cols, info = ulog_to_flightlog_columns(raw)
        _CACHE[name] = (raw, cols, info)
    return _CACHE[name]


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def _axis_angle(axis: list[float], angle: float) -> np.ndarray:
    n = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * n])


# -- slerp ------------------------------------------------------------------------------------
def test_slerp_midpoint_is_the_half_angle_rotation() -> None:
    q0 = _axis_angle([0.3, -1.0, 0.4], 0.7)  # an arbitrary start attitude
    q1 = _qmul(q0, _axis_angle([1.0, 2.0, -0.5], 1.2))
    expected = _qmul(q0, _axis_angle([1.0, 2.0, -0.5], 0.6))
    out = slerp(np.array([10.0, 12.0]), np.stack([q0, q1]), np.array([11.0]))
    np.testing.assert_allclose(out[0], expected * np.sign(expected[0]), atol=1e-12)
    # q and -q are one rotation: flipping the sign of an endpoint takes the same short arc
    flipped = slerp(np.array([10.0, 12.0]), np.stack([q0, -q1]), np.array([11.0]))
    np.testing.assert_allclose(flipped, out, atol=1e-12)
    # a quarter of the way: a quarter of the angle
    quarter = slerp(np.array([0.0, 4.0]), np.stack([q0, q1]), np.array([1.0]))
    expected_q = _qmul(q0, _axis_angle([1.0, 2.0, -0.5], 0.3))
    np.testing.assert_allclose(quarter[0], expected_q * np.sign(expected_q[0]), atol=1e-12)


def test_slerp_endpoints_hold_and_tiny_angles() -> None:
    q0 = _axis_angle([0.0, 0.0, 1.0], 3.0)  # near a half turn: w small
    q1 = _axis_angle([0.0, 0.0, 1.0], 3.0 + 1e-10)
    ts = np.array([0.0, 1.0])
    out = slerp(ts, np.stack([q0, q1]), np.array([-5.0, 0.0, 0.5, 1.0, 9.0]))
    assert np.all(np.isfinite(out))
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-15)
    assert np.all(out[:, 0] >= 0.0)
    np.testing.assert_allclose(out[0], q0, atol=1e-12)  # before the span: held
    np.testing.assert_allclose(out[-1], q1, atol=1e-12)  # after the span: held
    # crossing w = 0 (yaw 170 deg -> -170 deg) takes the 20 deg arc, not the 340 deg one
    a, b = _axis_angle([0, 0, 1], np.radians(170)), _axis_angle([0, 0, 1], np.radians(-170))
    mid = slerp(ts, np.stack([a, b]), np.array([0.5]))[0]
    np.testing.assert_allclose(np.abs(mid), [0.0, 0.0, 0.0, 1.0], atol=1e-12)  # yaw 180 deg


# -- the profile on a hand-built RawLog (no data files needed) --------------------------------
def _series(topic: str, t_s: np.ndarray, **fields: np.ndarray) -> Series:
    stamp = np.round(np.asarray(t_s) * 1e9).astype(np.int64) + 5_000_000_000
    return Series(
        topic=topic,
        msgtype=f"px4/{topic}",
        stamp_ns=stamp,
        log_time_ns=stamp.copy(),
        fields=dict(fields),
        stamp_source="ulog_timestamp",
    )


def _synthetic_raw() -> RawLog:
    t_lp = np.arange(0.0, 10.0, 0.1)  # 10 Hz local position, 0 .. 9.9 s
    n = t_lp.size
    t_att = np.arange(0.5, 9.51, 0.05)  # attitude starts later and ends earlier
    yaw = 0.2 * t_att
    ones = np.ones(n, dtype=np.int8)
    lp = _series(
        "vehicle_local_position",
        t_lp,
        x=t_lp**2,
        y=-t_lp,
        z=np.full(n, -3.0),
        vx=2 * t_lp,
        vy=-ones.astype(np.float64),
        vz=np.zeros(n),
        xy_valid=ones,
        z_valid=ones,
        v_xy_valid=(t_lp < 7.0).astype(np.int8),  # GPS lost at 7 s
        v_z_valid=ones,
    )
    att = _series(
        "vehicle_attitude",
        t_att,
        **{
            "q[0]": np.cos(yaw / 2),
            "q[1]": np.zeros_like(yaw),
            "q[2]": np.zeros_like(yaw),
            "q[3]": np.sin(yaw / 2),
        },
    )
    t_gyro = np.arange(0.0, 10.0, 0.004)  # 250 Hz: window-averaged onto the 10 Hz base
    gyro = _series(
        "vehicle_angular_velocity",
        t_gyro,
        **{"xyz[0]": 3.0 * t_gyro, "xyz[1]": np.zeros_like(t_gyro), "xyz[2]": np.ones_like(t_gyro)},
    )
    t_sp = np.arange(0.0, 10.0, 0.5)
    sp = _series(
        "trajectory_setpoint",
        t_sp,
        **{f"position[{i}]": np.full(t_sp.size, np.nan) for i in range(3)},  # not controlled
        **{f"velocity[{i}]": t_sp + i for i in range(3)},
        **{f"acceleration[{i}]": np.zeros(t_sp.size) for i in range(3)},
        yaw=t_sp,
    )
    series = {s.topic: s for s in (lp, att, gyro, sp)}
    topics = [TopicInfo(s.topic, s.msgtype, len(s), "ulog") for s in series.values()]
    return RawLog(path="synthetic.ulg", format="ulog", topics=topics, series=series)


def test_profile_on_synthetic_rawlog() -> None:
    raw = _synthetic_raw()
    cols, info = ulog_to_flightlog_columns(raw)
    log = FlightLog(cols, LogMeta(start_time_ns=info["start_time_ns"]), source="synthetic")
    t = log.t
    # time base: the local position samples inside the attitude span 0.5 .. 9.5 s
    assert t[0] == 0.0 and len(t) == 91
    abs_t = t + 0.5
    assert info["start_time_ns"] == 5_500_000_000
    assert info["time_base"]["cropped_start_s"] == pytest.approx(0.5)
    np.testing.assert_allclose(log["p_x"], abs_t**2, rtol=1e-12)  # exact, not interpolated
    np.testing.assert_allclose(log["v_x"], 2 * abs_t, rtol=1e-12)
    # attitude: slerp of a constant-rate yaw is exact
    np.testing.assert_allclose(log["q_w"], np.cos(0.1 * abs_t), atol=1e-12)
    np.testing.assert_allclose(log["q_z"], np.sin(0.1 * abs_t), atol=1e-12)
    # 250 Hz gyro averaged over +-0.05 s: the mean of a linear signal is its centre value
    np.testing.assert_allclose(log["omega_x"], 3.0 * abs_t, atol=0.01)
    assert "window mean" in info["interpolation"]["omega"]
    # setpoints: velocity held from the previous sample; NaN positions leave p_d out
    np.testing.assert_allclose(log["v_d_x"], np.floor(abs_t / 0.5 + 1e-9) * 0.5)
    assert "p_d_x" not in log and "p_d" in info["dropped"]
    assert "yaw_d" in log and "a_d_z" in log
    # validity: GPS lost at 7 s, 26 of 91 samples
    assert np.array_equal(log["valid_v_xy"], (abs_t < 7.0 - 1e-9).astype(float))
    assert info["validity"]["frac_invalid_v_xy"] == pytest.approx(26 / 91)
    warn = " ".join(info["warnings"])
    assert "horizontal velocity invalid for 29%" in warn and "exclude" in warn
    assert "dead_reckoning" in info["dropped"]  # the field is absent here
    json.dumps(info, allow_nan=False)


def test_profile_old_split_setpoint_fields_and_missing_topics() -> None:
    raw = _synthetic_raw()
    sp = raw.series["trajectory_setpoint"]
    t_sp = np.arange(0.0, 10.0, 0.5)
    raw.series["trajectory_setpoint"] = _series(
        "trajectory_setpoint",
        t_sp,
        x=t_sp,
        y=2 * t_sp,
        z=-t_sp,
        vx=t_sp,
        vy=t_sp,
        vz=t_sp,
        acc_x=t_sp,
        acc_y=t_sp,
        acc_z=t_sp,
        yaw=sp.fields["yaw"],
    )
    cols, _info = ulog_to_flightlog_columns(raw)
    held = np.floor((cols["t"] + 0.5) / 0.5 + 1e-9) * 0.5
    np.testing.assert_allclose(cols["p_d_y"], 2 * held)
    np.testing.assert_allclose(cols["a_d_z"], held)
    del raw.series["vehicle_attitude"]
    with pytest.raises(LogReadError, match="vehicle_attitude") as err:
        ulog_to_flightlog_columns(raw)
    assert "synthetic.ulg" in str(err.value)


# -- the real logs ----------------------------------------------------------------------------
@pytest.mark.data
@pytest.mark.parametrize("name", ALL_LOGS)
def test_scan_counts_equal_pyulog(name: str) -> None:
    path = _path(name)
    raw = scan_ulog(path)
    ref = ULog(str(path))
    key = {id(d): d.name if d.multi_id == 0 else f"{d.name}_{d.multi_id}" for d in ref.data_list}
    expected = {key[id(d)]: len(d.data["timestamp"]) for d in ref.data_list}
    assert {t.topic: t.count for t in raw.topics} == expected
    assert {t.topic: t.msgtype for t in raw.topics} == {
        key[id(d)]: f"px4/{d.name}" for d in ref.data_list
    }
    assert {t.encoding for t in raw.topics} == {"ulog"}
    assert raw.series == {} and raw.format == "ulog"
    assert raw.start_ns == ref.start_timestamp * 1000
    assert raw.metadata["parameters"] == ref.initial_parameters
    assert raw.metadata["vehicle"]["SYS_HITL"] == 0 and not raw.metadata["is_simulation"]
    assert raw.metadata["ver_hw"] == ref.msg_info_dict["ver_hw"]
    assert not raw.metadata["truncated"] and not raw.metadata["file_corruption"]
    json.dumps(raw.metadata, allow_nan=False)


@pytest.mark.data
def test_read_series_as_stored() -> None:
    path = _path(LOG61)
    raw = read_ulog(path, ["vehicle_local_position", "actuator_outputs", "no_such_topic"])
    assert set(raw.series) == {"vehicle_local_position", "actuator_outputs", "actuator_outputs_1"}
    assert len(raw.topics) == 107  # every topic is still listed with its count
    assert any("no_such_topic" in w for w in raw.warnings)
    ref = ULog(str(path), ["vehicle_local_position"]).get_dataset("vehicle_local_position").data
    lp = raw.series["vehicle_local_position"]
    assert lp.stamp_ns.dtype == np.int64 and lp.stamp_source == "ulog_timestamp"
    assert np.array_equal(lp.stamp_ns, ref["timestamp"].astype(np.int64) * 1000)
    assert lp.msgtype == "px4/vehicle_local_position"
    assert lp.fields["vx"].dtype == np.float32 and lp.fields["xy_valid"].dtype == np.int8
    assert np.array_equal(lp.fields["vx"], ref["vx"])
    assert not any("_padding" in f for f in lp.fields)
    one = read_ulog(path, ["actuator_outputs_1"])
    assert set(one.series) == {"actuator_outputs_1"}


@pytest.mark.data
@pytest.mark.parametrize("name", ALL_LOGS)
def test_profile_builds_a_valid_flightlog(name: str) -> None:
    raw, cols, info = _profile(name)
    log = FlightLog(cols, LogMeta(start_time_ns=info["start_time_ns"]), source=name)
    assert all(c.dtype == np.float64 and c.ndim == 1 for c in cols.values())
    assert log.t[0] == 0.0
    np.testing.assert_allclose(np.linalg.norm(log.q, axis=1), 1.0, atol=1e-12)
    assert np.all(log["q_w"] >= 0.0)
    for flag in ("valid_xy", "valid_z", "valid_v_xy", "valid_v_z"):
        assert set(np.unique(log[flag])) <= {0.0, 1.0}
    assert info["columns"]["p_x"] == "vehicle_local_position.x"
    assert info["time_base"]["topic"] == "vehicle_local_position"
    assert 0.0 < np.max(log["thrust_normalized"]) <= 1.0
    json.dumps(info, allow_nan=False)
    # Frames and acc semantics. R(q) acc + g (world kinematic acceleration) must average to
    # about zero over a flight that starts and ends at rest (a wrong quaternion convention or
    # treating acc as gravity-free would leave ~g on some axis).
    gravity = np.array([0.0, 0.0, G])
    acc_world = np.einsum("nij,nj->ni", quat_to_rot(log.q), log.vec("acc")) + gravity
    assert np.all(np.abs(acc_world.mean(axis=0)) < 0.6)
    # q rotates body to world: its yaw is the EKF heading (the conjugate would give -yaw) ...
    w, x, y, z = log.q.T
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    lp = raw.series["vehicle_local_position"]
    heading = lp.field("heading" if "heading" in lp.fields else "yaw")
    at = np.searchsorted(lp.stamp_ns, info["start_time_ns"] + np.round(log.t * 1e9).astype(int))
    assert np.percentile(np.abs(np.angle(np.exp(1j * (yaw - heading[at])))), 99) < 0.05
    # ... and omega is the body rate: it matches 2 vec(q_k^* q_k+1) / dt
    conj = log.q[:-1] * np.array([1.0, -1.0, -1.0, -1.0])
    dq = np.stack([_qmul(a, b) for a, b in zip(conj, log.q[1:], strict=True)])
    rate = 2 * dq[:, 1:] * np.sign(dq[:, :1]) / np.diff(log.t)[:, None]
    omega = 0.5 * (log.vec("omega")[1:] + log.vec("omega")[:-1])
    corr = [np.corrcoef(rate[:, k], omega[:, k])[0, 1] for k in range(3)]
    assert corr[0] > 0.8 and corr[1] > 0.8 and corr[2] > 0.3, corr


@pytest.mark.data
def test_log61_facts() -> None:
    raw, cols, info = _profile(LOG61)
    assert raw.duration_s == pytest.approx(78.9, abs=0.1)
    assert raw.metadata["px4_version"] == "v1.14.0"
    assert raw.metadata["vehicle"]["MAV_TYPE"] == 14  # octorotor
    assert cols["t"][-1] == pytest.approx(78.9, abs=0.5)
    assert np.max(np.hypot(cols["v_x"], cols["v_y"])) == pytest.approx(8.1, abs=0.05)
    assert info["rates"]["vehicle_local_position"]["rate_hz"] == pytest.approx(10.0, abs=0.1)
    assert info["rates"]["vehicle_attitude"]["rate_hz"] == pytest.approx(20.0, abs=0.1)
    assert info["columns"]["acc_z"] == "vehicle_acceleration.xyz[2]"
    assert info["columns"]["omega_x"] == "vehicle_angular_velocity.xyz[0]"
    assert info["columns"]["thrust_normalized"] == "vehicle_thrust_setpoint.xyz[2]"
    # vehicle_acceleration is the specific force: about -g along body z in hover
    assert np.median(cols["acc_z"]) == pytest.approx(-G, abs=0.3)
    assert np.all(cols["valid_v_xy"] == 1.0) and np.all(cols["dead_reckoning"] == 0.0)
    assert not any("velocity invalid" in w for w in info["warnings"])
    # ALTCTL/STAB flight: trajectory_setpoint has NaN positions and starts at 18.7 s
    assert "p_d_x" not in cols and "p_d" in info["dropped"]
    # the velocity differentiated from the EKF agrees with the rotated accelerometer (x axis)
    acc_world = np.einsum(
        "nij,nj->ni",
        quat_to_rot(np.stack([cols[f"q_{c}"] for c in "wxyz"], axis=1)),
        np.stack([cols[f"acc_{c}"] for c in "xyz"], axis=1),
    )
    dvx = np.gradient(cols["v_x"], cols["t"])
    assert np.corrcoef(acc_world[:, 0], dvx)[0, 1] > 0.85


@pytest.mark.data
def test_log123_facts() -> None:
    raw, cols, _info = _profile(LOG123)
    assert raw.duration_s == pytest.approx(55.7, abs=0.1)
    assert np.max(np.hypot(cols["v_x"], cols["v_y"])) == pytest.approx(6.04, abs=0.05)


@pytest.mark.data
def test_nogps_log_is_flagged() -> None:
    raw, cols, info = _profile(NOGPS)
    assert raw.duration_s == pytest.approx(92.5, abs=0.1)
    assert raw.metadata["px4_version"] == "v1.16.1 (RC)"
    assert np.mean(cols["valid_v_xy"] == 0.0) > 0.99
    assert np.mean(cols["dead_reckoning"] == 1.0) > 0.99
    assert info["validity"]["frac_invalid_v_xy"] > 0.99
    assert info["validity"]["gps"]["frac_3d_fix"] == 0.0
    warn = [w for w in info["warnings"] if "horizontal velocity invalid" in w]
    assert len(warn) == 1
    assert "100%" in warn[0] and "dead reckoning" in warn[0] and "no GPS" in warn[0]
    assert "cannot be identified" in warn[0]
    # the spurious dead-reckoned speed is still in the columns, but flagged
    assert np.max(np.hypot(cols["v_x"], cols["v_y"])) > 15.0


@pytest.mark.data
def test_dragfusion_log_wind_rotors_setpoints() -> None:
    raw, cols, info = _profile(DRAG)
    assert raw.metadata["px4_version"] == "v1.9.0 (beta)"
    assert raw.metadata["parameters"]["EKF2_AID_MASK"] == 33
    assert raw.duration_s == pytest.approx(44.0, abs=0.1)
    assert np.mean(cols["px4_wind_x"]) == pytest.approx(-0.51, abs=0.3)
    assert np.mean(cols["px4_wind_y"]) == pytest.approx(-1.72, abs=0.3)
    assert info["columns"]["px4_wind_x"] == "wind_estimate.windspeed_north"
    assert np.all(cols["px4_wind_var_x"] > 0.0)
    # PX4 1.9: no vehicle_thrust_setpoint / vehicle_angular_velocity / dead_reckoning
    assert info["columns"]["thrust_normalized"] == "actuator_controls_0.control[3]"
    assert info["columns"]["omega_x"] == "vehicle_attitude.rollspeed"
    assert "dead_reckoning" not in cols and "dead_reckoning" in info["dropped"]
    # rotor speeds: esc_rpm converted to rad/s, within the recorded range
    rpm = raw.series["esc_status"].field("esc[0].esc_rpm")
    assert [f"rotor_speed_{i}" in cols for i in range(1, 6)] == [True] * 4 + [False]
    assert np.max(cols["rotor_speed_1"]) <= rpm.max() * 2 * np.pi / 60 + 1e-9
    assert np.max(cols["rotor_speed_1"]) > 100.0  # rad/s, not rpm (2750 rpm is 288 rad/s)
    # AUTO mission: old split setpoint fields, held from the previous sample
    sp = raw.series["trajectory_setpoint"]
    stamps = info["start_time_ns"] + np.round(cols["t"] * 1e9).astype(np.int64)
    prev = np.searchsorted(sp.stamp_ns, stamps, side="right") - 1
    np.testing.assert_array_equal(cols["p_d_x"], sp.field("x")[prev])
    assert "yaw_d" in cols and "v_d_z" in cols and "a_d_x" in cols


@pytest.mark.data
def test_open_log_records_the_px4_profile_choices() -> None:
    """One door: a ULog opens through open_log (the PX4 profile), saying what it chose."""
    from quadlog.io import open_log

    log = open_log(_path(DRAG), cache=False)
    assert log.meta.extra["profile"] == "px4-ulog"
    assert log.meta.extra["ulog"]["columns"]["q_w"] == "vehicle_attitude.q[0]"
    assert json.loads(log.meta.to_json())["start_time_ns"] == log.meta.start_time_ns
    # the profile's candidate topics this log lacks are no warning; a topic asked for by name is
    asked = read_ulog(_path(DRAG), PX4_PROFILE_TOPICS).warnings
    assert any(w.startswith("requested topics not in the log: ") for w in asked)
    assert not any("requested topics" in w for w in log.meta.extra["reader_warnings"])


# -- bad input --------------------------------------------------------------------------------
def test_empty_and_foreign_files(tmp_path: Path) -> None:
    empty = tmp_path / "empty.ulg"
    empty.write_bytes(b"")
    with pytest.raises(LogReadError, match=r"empty\.ulg.*empty"):
        scan_ulog(empty)
    noise = tmp_path / "noise.ulg"
    noise.write_bytes(np.random.default_rng(1).integers(0, 256, 4000, dtype=np.uint8).tobytes())
    with pytest.raises(LogReadError, match=r"noise\.ulg.*not a ULog") as err:
        read_ulog(noise)
    assert "\n" not in str(err.value)
    with pytest.raises(LogReadError, match="does not exist"):
        read_ulog(tmp_path / "missing.ulg")
    short = tmp_path / "short.ulg"
    short.write_bytes(b"ULog\x01\x12\x35\x01\x00")
    with pytest.raises(LogReadError, match=r"short\.ulg.*header"):
        read_ulog(short)


def test_valid_header_then_garbage(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    bad = tmp_path / "garbage.ulg"
    bad.write_bytes(b"ULog\x01\x12\x35\x01" + bytes(8) + rng.bytes(20000))
    with pytest.raises(LogReadError, match=r"garbage\.ulg"):
        read_ulog(bad)
    only_header = tmp_path / "header.ulg"
    only_header.write_bytes(b"ULog\x01\x12\x35\x01" + bytes(8))
    with pytest.raises(LogReadError, match=r"header\.ulg.*truncated"):
        scan_ulog(only_header)


@pytest.mark.data
def test_truncated_log_reads_its_prefix_with_a_warning(tmp_path: Path) -> None:
    """Decision: a cut ULog is read up to the cut (pyulog keeps the complete messages and says
    nothing; the reader detects the cut from the message framing) and flagged; a cut before
    the first data message is a LogReadError."""
    data = _path(LOG61).read_bytes()
    cut = tmp_path / "cut30.ulg"
    cut.write_bytes(data[: int(len(data) * 0.3)])
    raw = read_ulog(cut, PX4_PROFILE_TOPICS)
    assert raw.metadata["truncated"] is True
    assert any("truncated" in w for w in raw.warnings)
    full = {t.topic: t.count for t in scan_ulog(_path(LOG61)).topics}
    counts = {t.topic: t.count for t in raw.topics}
    assert all(counts[k] <= full[k] for k in counts)
    assert 0 < counts["vehicle_local_position"] < 0.5 * full["vehicle_local_position"]
    assert 10.0 < raw.duration_s < 0.5 * 78.9
    cols, info = ulog_to_flightlog_columns(raw)
    FlightLog(cols, source=str(cut))
    assert any("truncated" in w for w in info["warnings"])
    # the complete file is not flagged
    assert not scan_ulog(_path(LOG61)).metadata["truncated"]
    early = tmp_path / "cut1.ulg"
    early.write_bytes(data[: int(len(data) * 0.01)])
    with pytest.raises(LogReadError, match=r"cut1\.ulg.*truncated"):
        read_ulog(early)


@pytest.mark.data
def test_reading_leaves_the_file_untouched() -> None:
    path = _path(DRAG)
    before = (hashlib.sha256(path.read_bytes()).hexdigest(), os.stat(path).st_mtime_ns)
    scan_ulog(path)
    raw = read_ulog(path)
    ulog_to_flightlog_columns(raw)
    after = (hashlib.sha256(path.read_bytes()).hexdigest(), os.stat(path).st_mtime_ns)
    assert after == before
    assert before[0] == "471f4af4b57a94adbeb7006f1994cbc4742f0510a5ae8bc562b41c125282e860"
