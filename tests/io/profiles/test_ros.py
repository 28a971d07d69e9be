"""Alignment and profiles: RawLog series (as ROS readers give them) into a FlightLog."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from numpy.typing import ArrayLike, NDArray

from quadlog.conventions import B_FLU_FRD, ned_to_enu, quat_ned_frd_to_enu_flu
from quadlog.core.rotations import quat_to_rot, rot_to_quat
from quadlog.io.align import AlignSettings, clean_stamps, derive_velocity, slerp
from quadlog.io.errors import LogReadError
from quadlog.io.profiles import TopicMap, detect_profile, load_map
from quadlog.io.profiles.ros import build_flightlog
from quadlog.io.raw import RawLog, Series, TopicInfo
from quadlog.model.flightlog import FlightLog
from quadlog.sim import load_scenario, simulate

T0 = 1_700_000_000_000_000_000


@pytest.fixture(scope="module")
def simlog() -> FlightLog:
    return simulate(load_scenario("test3"), "wso", seed=2, duration=3.0).log


def _series(
    topic: str,
    msgtype: str,
    t_ns: NDArray[np.int64],
    fields: dict[str, ArrayLike],
    frame_id: str = "map",
) -> Series:
    own = {k: np.array(v, dtype=np.float64) for k, v in fields.items()}  # own copies
    return Series(topic, msgtype, t_ns.copy(), t_ns.copy(), own, frame_id, "header")


def _xyz(prefix: str, a: NDArray[np.float64]) -> dict[str, ArrayLike]:
    return {f"{prefix}.{c}": a[:, i] for i, c in enumerate("xyz")}


def _wxyz(prefix: str, q: NDArray[np.float64]) -> dict[str, ArrayLike]:
    return {f"{prefix}.{c}": q[:, i] for i, c in enumerate("wxyz")}


def ros_rawlog(
    lg: FlightLog, body: str = "flu", pose_type: str = "geometry_msgs/msg/PoseStamped"
) -> RawLog:
    """The simulated NED/FRD log as ENU-world ROS topics, body frame ``body``."""
    t_ns = T0 + np.round(lg.t * 1e9).astype(np.int64)
    q_ros = quat_ned_frd_to_enu_flu(lg.q)
    if body == "frd":  # a z-up world with a z-down body (the Blackbird convention)
        r = quat_to_rot(q_ros) @ B_FLU_FRD
        q_ros = rot_to_quat(r)
    up = 1.0 if body == "flu" else -1.0

    def conv_b(a: NDArray[np.float64]) -> NDArray[np.float64]:  # body vectors FRD -> ``body``
        return a * np.array([1.0, -1.0, -1.0]) if body == "flu" else a

    pos = ned_to_enu(lg.p)
    if pose_type == "geometry_msgs/msg/PoseStamped":
        pose = _series(
            "/mocap/pose",
            pose_type,
            t_ns,
            {**_xyz("pose.position", pos), **_wxyz("pose.orientation", q_ros)},
        )
    else:
        vb = np.einsum("nji,nj->ni", quat_to_rot(q_ros), ned_to_enu(lg.v))  # twist in child frame
        pose = _series(
            "/mocap/pose",
            pose_type,
            t_ns,
            {
                **_xyz("pose.pose.position", pos),
                **_wxyz("pose.pose.orientation", q_ros),
                **_xyz("twist.twist.linear", vb),
            },
        )
    series = {
        "/mocap/pose": pose,
        "/mocap/vel": _series(
            "/mocap/vel",
            "geometry_msgs/msg/TwistStamped",
            t_ns,
            _xyz("twist.linear", ned_to_enu(lg.v)),
        ),
        "/imu": _series(
            "/imu",
            "sensor_msgs/msg/Imu",
            t_ns,
            {
                **_xyz("angular_velocity", conv_b(lg.vec("omega"))),
                **_xyz("linear_acceleration", conv_b(lg.vec("acc"))),
                **_wxyz("orientation", q_ros),
            },
            "base_link",
        ),
        "/thrust": _series(
            "/thrust",
            "geometry_msgs/msg/WrenchStamped",
            t_ns,
            {
                "wrench.force.x": 0 * lg["thrust"],
                "wrench.force.y": 0 * lg["thrust"],
                "wrench.force.z": up * lg["thrust"],
            },
            "base_link",
        ),
        "/wind": _series(
            "/wind",
            "geometry_msgs/msg/Vector3Stamped",
            t_ns,
            _xyz("vector", ned_to_enu(lg.vec("wind"))),
        ),
    }
    topics = [TopicInfo(s.topic, s.msgtype, len(s), "cdr") for s in series.values()]
    return RawLog("mem.mcap", "mcap", topics, series, start_ns=int(t_ns[0]), end_ns=int(t_ns[-1]))


MAP = {
    "pose": "/mocap/pose",
    "velocity": "/mocap/vel",
    "imu": "/imu",
    "thrust": "/thrust",
    "wind": "/wind",
}


@pytest.mark.parametrize("body", ["flu", "frd"])
def test_ros_frames_give_back_the_ned_log(simlog: FlightLog, body: str) -> None:
    raw = ros_rawlog(simlog, body)
    lg = build_flightlog(raw, TopicMap(dict(MAP), world="enu", body=body, velocity_frame="world"))
    assert len(lg) == len(simlog)
    np.testing.assert_allclose(lg.t, simlog.t, atol=1e-9)
    for c in ("p", "v", "omega", "acc", "wind"):
        np.testing.assert_allclose(lg.vec(c), simlog.vec(c), atol=1e-9, err_msg=c)
    qs = simlog.q * np.sign(simlog.q[:, :1])
    np.testing.assert_allclose(lg.q, qs, atol=1e-9)
    np.testing.assert_allclose(lg["thrust"], simlog["thrust"], atol=1e-9)
    assert lg.meta.start_time_ns == T0


def test_odometry_twist_in_body_frame_is_rotated_to_world(simlog: FlightLog) -> None:
    raw = ros_rawlog(simlog, "flu", pose_type="nav_msgs/msg/Odometry")
    m = {"pose": "/mocap/pose", "velocity": "/mocap/pose"}
    lg = build_flightlog(raw, TopicMap(m, world="enu", body="flu"))
    assert lg.meta.extra["alignment"]["sources"]["velocity"]["frame"] == "body"
    np.testing.assert_allclose(lg.v, simlog.v, atol=1e-9)


def test_stamps_sorted_and_duplicates_dropped_and_said() -> None:
    c = clean_stamps(np.array([30, 10, 20, 20, 50]), 0)
    assert c.n_out_of_order == 1 and c.n_duplicates == 1
    np.testing.assert_array_equal(c.index, [1, 2, 0, 4])


def test_duplicate_and_out_of_order_pose_stamps_reported(simlog: FlightLog) -> None:
    raw = ros_rawlog(simlog)
    s = raw.series["/mocap/pose"]
    s.stamp_ns[10], s.stamp_ns[11] = s.stamp_ns[11], s.stamp_ns[10]
    s.stamp_ns[20] = s.stamp_ns[19]
    lg = build_flightlog(raw, TopicMap(dict(MAP), velocity_frame="world"))
    warn = " ".join(lg.meta.extra["alignment"]["warnings"])
    assert "out-of-order" in warn and "repeated stamp" in warn
    assert len(lg) == len(simlog) - 1


def test_gap_in_a_source_drops_samples_instead_of_interpolating(simlog: FlightLog) -> None:
    raw = ros_rawlog(simlog)
    imu = raw.series["/imu"]
    keep = np.r_[0:100, 150 : len(imu)]  # a 0.5 s hole at 100 Hz
    raw.series["/imu"] = Series(
        imu.topic,
        imu.msgtype,
        imu.stamp_ns[keep],
        imu.log_time_ns[keep],
        {k: v[keep] for k, v in imu.fields.items()},
        imu.frame_id,
    )
    lg = build_flightlog(raw, TopicMap(dict(MAP), velocity_frame="world"))
    assert len(lg) == len(simlog) - 50  # the 50 pose samples strictly inside the hole
    assert np.max(np.diff(lg.t)) == pytest.approx(0.51, abs=1e-9)


def test_velocity_derived_when_absent_and_marked(simlog: FlightLog) -> None:
    raw = ros_rawlog(simlog)
    m = {"pose": "/mocap/pose"}
    lg = build_flightlog(raw, TopicMap(m))
    assert lg.meta.derived == ["v_x", "v_y", "v_z"]
    err = np.abs(lg.v - simlog.v)[20:-20]
    assert np.median(err) < 0.05  # the complementary-filter velocity vs the derivative of position


def test_thrust_units_checked_by_hover_balance(simlog: FlightLog) -> None:
    raw = ros_rawlog(simlog)
    s = raw.series["/thrust"]
    s.fields["wrench.force.z"] = s.fields["wrench.force.z"] / (4.0 * 0.65 * 9.80665)  # normalised
    with pytest.raises(LogReadError, match="looks normalised"):
        build_flightlog(raw, TopicMap(dict(MAP), velocity_frame="world", mass=0.65))
    s.fields["wrench.force.z"] = s.fields["wrench.force.z"] * 4.0 * 9.80665  # mass-normalised
    with pytest.raises(LogReadError, match="looks mass-normalised"):
        build_flightlog(raw, TopicMap(dict(MAP), velocity_frame="world", mass=0.65))
    lg = build_flightlog(
        raw, TopicMap(dict(MAP), velocity_frame="world", mass=0.65, thrust_units="mass_normalized")
    )
    np.testing.assert_allclose(lg["thrust"], simlog["thrust"], rtol=1e-12)


def test_missing_topic_names_it_and_lists_what_is_there(simlog: FlightLog) -> None:
    raw = ros_rawlog(simlog)
    with pytest.raises(LogReadError, match=r"'/nope' \(imu\) not in the log; topics: /mocap/pose"):
        build_flightlog(raw, TopicMap({"pose": "/mocap/pose", "imu": "/nope"}))


def test_non_unit_quaternion_refused(simlog: FlightLog) -> None:
    raw = ros_rawlog(simlog)
    raw.series["/mocap/pose"].fields["pose.orientation.w"][7] *= 3.0
    with pytest.raises(LogReadError, match="message 7 is not unit length"):
        build_flightlog(raw, TopicMap(dict(MAP)))


def test_profile_detection_says_why(simlog: FlightLog) -> None:
    raw = ros_rawlog(simlog)
    tm = detect_profile(raw)
    assert tm.profile == "ros-mocap" and tm.topics["pose"] == "/mocap/pose"
    assert tm.topics["imu"] == "/imu" and tm.topics["thrust"] == "/thrust"
    assert "REP-103" in tm.reason
    empty = RawLog("x.bag", "ros1bag", [TopicInfo("/chatter", "std_msgs/msg/String", 3, "ros1")])
    with pytest.raises(LogReadError, match=r"no pose topic .* /chatter \(std_msgs/msg/String\)"):
        detect_profile(empty)


def test_user_map_parsed_and_errors_name_the_key(tmp_path: Path) -> None:
    p = tmp_path / "m.toml"
    p.write_text(
        '[topics]\npose = "/bb/pose"\nthrust = "/bb/thrust"\n[frames]\nworld = "enu"\n'
        'body = "frd"\n[frames.imu]\nbody = "flu"\n[units]\nthrust = "mass_normalized"\n'
        "[vehicle]\nmass = 0.915\n"
    )
    tm = load_map(p)
    assert tm.frames_of("pose") == ("enu", "frd") and tm.frames_of("imu") == ("enu", "flu")
    assert tm.mass == 0.915 and tm.thrust_units == "mass_normalized"
    p.write_text('[topics]\npose = "/p"\n[frames]\nworld = "nwu"\n')
    with pytest.raises(LogReadError, match=r"'frames\.world' must be one of enu, ned"):
        load_map(p)
    p.write_text('[topics]\npose = "/p"\nlidar = "/l"\n')
    with pytest.raises(LogReadError, match="unknown role"):
        load_map(p)


def test_slerp_midpoint_is_the_half_rotation() -> None:
    q = np.array([[1.0, 0, 0, 0], [math.cos(0.6), 0, math.sin(0.6), 0]])
    mid = slerp(np.array([0.0, 1.0]), q, np.array([0.5]))
    np.testing.assert_allclose(mid[0], [math.cos(0.3), 0, math.sin(0.3), 0], atol=1e-15)
    # q and -q are the same attitude: the short arc is taken
    q2 = q.copy()
    q2[1] *= -1
    np.testing.assert_allclose(slerp(np.array([0.0, 1.0]), q2, np.array([0.5])), mid, atol=1e-15)


def test_derive_velocity_exact_on_a_line() -> None:
    t = np.arange(0, 2, 0.01)
    p = np.stack([3 * t, -t, 0 * t], axis=1)
    np.testing.assert_allclose(
        derive_velocity(t, p, 0.05), np.tile([3.0, -1.0, 0.0], (200, 1)), atol=1e-9
    )


def test_align_settings_rate_resamples(simlog: FlightLog) -> None:
    raw = ros_rawlog(simlog)
    lg = build_flightlog(raw, TopicMap(dict(MAP), velocity_frame="world"), AlignSettings(rate=50.0))
    assert len(lg) == pytest.approx(len(simlog) / 2, abs=1)
    np.testing.assert_allclose(np.diff(lg.t), 0.02, atol=1e-9)
    assert lg.meta.extra["alignment"]["settings"]["rate"] == 50.0


def test_nan_messages_dropped_and_said_or_refused_when_most_are_bad(simlog: FlightLog) -> None:
    raw = ros_rawlog(simlog)
    raw.series["/imu"].fields["angular_velocity.y"][[5, 6]] = np.nan
    raw.series["/imu"].fields["orientation.w"][:] = np.nan  # a field the imu role does not read
    lg = build_flightlog(raw, TopicMap(dict(MAP), velocity_frame="world"))
    warn = " ".join(lg.meta.extra["alignment"]["warnings"])
    assert "2 message(s) with NaN/inf values dropped (first: message 5)" in warn
    assert np.all(np.isfinite(lg["omega_y"]))
    np.testing.assert_allclose(lg["omega_y"][:5], simlog["omega_y"][:5], atol=1e-12)
    raw.series["/mocap/pose"].fields["pose.position.x"][::2] = np.nan
    raw.series["/mocap/pose"].fields["pose.position.x"][1] = np.nan
    with pytest.raises(LogReadError, match="messages hold NaN/inf values"):
        build_flightlog(raw, TopicMap(dict(MAP), velocity_frame="world"))


def test_mavros_profile_detected_and_thrust_normalised(simlog: FlightLog) -> None:
    raw = ros_rawlog(simlog)
    ren = {
        "/mocap/pose": "/mavros/local_position/pose",
        "/mocap/vel": "/mavros/local_position/velocity_local",
        "/imu": "/mavros/imu/data",
    }
    series = {}
    for old, s in raw.series.items():
        if old in ren:
            s.topic = ren[old]
            series[s.topic] = s
    t_ns = series["/mavros/local_position/pose"].stamp_ns
    series["/mavros/setpoint_raw/target_attitude"] = _series(
        "/mavros/setpoint_raw/target_attitude",
        "mavros_msgs/msg/AttitudeTarget",
        t_ns,
        {"thrust": simlog["thrust"] / (4 * 0.65 * 9.80665)},
    )
    topics = [TopicInfo(s.topic, s.msgtype, len(s), "cdr") for s in series.values()]
    raw2 = RawLog("mavros.bag", "ros1bag", topics, series)
    tm = detect_profile(raw2)
    assert tm.profile == "mavros" and tm.thrust_units == "normalized"
    lg = build_flightlog(raw2, tm)
    np.testing.assert_allclose(lg.p, simlog.p, atol=1e-9)
    np.testing.assert_allclose(
        lg["thrust_normalized"] * 4 * 0.65 * 9.80665, simlog["thrust"], rtol=1e-12
    )


def test_a_topic_maps_vehicle_name_is_read(tmp_path: Path) -> None:
    """``[vehicle] name`` (documented for fleet rows and the drift check) was refused as an
    unknown key; it reads now, stripped, and an empty one is refused."""
    p = tmp_path / "m.toml"
    p.write_text('[topics]\npose = "/p"\n[vehicle]\nmass = 1.0\nname = " bb-quad "\n')
    assert load_map(p).vehicle_name == "bb-quad"
    p.write_text('[topics]\npose = "/p"\n[vehicle]\nname = ""\n')
    with pytest.raises(LogReadError, match=r"vehicle\.name must be a non-empty string"):
        load_map(p)
