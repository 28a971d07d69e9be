"""Golden files: small logs in each container, opened through the one read path, must give the
FlightLog checked in beside this file (``golden/*.parquet``), column for column.

The inputs are written here, deterministically, with the real libraries (rosbags' rosbag2 and
ROS 1 writers, mcap's writer with CDR from rosbags' serialiser); their values use only +, -, *,
/ and sqrt, which IEEE 754 rounds exactly the same on every machine. A change in a reader, a
profile or the aligner that alters a number shows up here as a failure naming the column and
the largest difference. When a change is meant, regenerate and review the diff::

    QUADLOG_REGENERATE_GOLDEN=1 .venv/bin/python -m pytest tests/io/test_golden_logs.py
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from quadlog.io import open_log, read_parquet, write_parquet
from quadlog.io.profiles import load_map

GOLDEN = Path(__file__).resolve().parent / "golden"
N = 240  # 100 Hz pose, 2.4 s
MAP = """
[topics]
pose = "/mocap/pose"
velocity = "/mocap/twist"
imu = "/imu"
thrust = "/thrust"
setpoint = "/reference"
rotor_speeds = "/motors"
[frames]
world = "enu"
body = "flu"
velocity = "world"
[units]
thrust = "newton"
[vehicle]
mass = 0.75
"""


def _signals() -> dict[str, Any]:
    """Rational-polynomial signals of a vehicle moving and turning, per topic and rate."""
    k = np.arange(N, dtype=np.float64)
    t = k / 100.0
    pos = np.stack([0.5 * t + 0.25 * t * t, 1.0 - 0.125 * t * t, 1.5 + 0.0625 * t], axis=1)
    vel = np.stack([0.5 + 0.5 * t, -0.25 * t, np.full_like(t, 0.0625)], axis=1)
    # a quaternion turning about z and rolling a little: (1, a, b, c) / norm, rational a, b, c
    raw = np.stack([np.ones_like(t), 0.01 * t, -0.02 * t, 0.3 * t], axis=1)
    quat = raw / np.sqrt(np.sum(raw * raw, axis=1, keepdims=True))
    # IMU at 200 Hz, thrust at 50 Hz, setpoints at 50 Hz, rotor speeds at 100 Hz (one late)
    ki = np.arange(2 * N, dtype=np.float64)
    ti = ki / 200.0
    gyro = np.stack([0.01 + 0 * ti, -0.02 + 0 * ti, 0.3 / (1.0 + 0.09 * ti * ti)], axis=1)
    acc = np.stack([0.5 + 0.125 * ti, -0.25 + 0 * ti, 9.75 + 0.0625 * ti], axis=1)
    kt = np.arange(N // 2, dtype=np.float64)
    tt = kt / 50.0
    thrust = 7.5 + 0.25 * tt
    return {
        "t": t,
        "pos": pos,
        "vel": vel,
        "quat": quat,
        "ti": ti,
        "gyro": gyro,
        "acc": acc,
        "tt": tt,
        "thrust": thrust,
        "rotors": np.stack([1000.0 + 10.0 * t + 5.0 * j for j in range(4)], axis=1),
    }


T0 = 1_700_000_000_000_000_000


def _ns(ts: float) -> int:
    return T0 + round(ts * 1e9)


def _messages(store: Any) -> list[tuple[str, str, int, Any]]:
    """(topic, type, log time ns, message) for every message, in time order."""
    T = store.types
    s = _signals()
    Time = T["builtin_interfaces/msg/Time"]
    Header = T["std_msgs/msg/Header"]
    V3 = T["geometry_msgs/msg/Vector3"]
    Q = T["geometry_msgs/msg/Quaternion"]

    def hdr(ts: float, frame: str = "map") -> Any:
        ns = _ns(ts)
        extra = {"seq": 0} if "seq" in Header.__dataclass_fields__ else {}  # ROS 1
        return Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame, **extra)

    def v3(a: Any) -> Any:
        return V3(x=float(a[0]), y=float(a[1]), z=float(a[2]))

    out: list[tuple[str, str, int, Any]] = []
    cov9 = np.zeros(9, dtype=np.float64)
    for i, ts in enumerate(s["t"]):
        q = s["quat"][i]
        pose = T["geometry_msgs/msg/PoseStamped"](
            header=hdr(ts),
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](
                    x=float(s["pos"][i, 0]), y=float(s["pos"][i, 1]), z=float(s["pos"][i, 2])
                ),
                orientation=Q(x=float(q[1]), y=float(q[2]), z=float(q[3]), w=float(q[0])),
            ),
        )
        out.append(("/mocap/pose", "geometry_msgs/msg/PoseStamped", _ns(ts), pose))
        tw = T["geometry_msgs/msg/TwistStamped"](
            header=hdr(ts),
            twist=T["geometry_msgs/msg/Twist"](linear=v3(s["vel"][i]), angular=v3([0, 0, 0])),
        )
        out.append(("/mocap/twist", "geometry_msgs/msg/TwistStamped", _ns(ts) + 1000, tw))
        lag = 0.0125 if i == 17 else 0.0  # one rotor message stamped late
        js = T["sensor_msgs/msg/JointState"](
            header=hdr(ts + lag, "base_link"),
            name=["m1", "motor_2", "m3", "rotor4"],  # names of different lengths
            position=np.zeros(0, dtype=np.float64),
            velocity=np.asarray(s["rotors"][i], dtype=np.float64),
            effort=np.zeros(0, dtype=np.float64),
        )
        out.append(("/motors", "sensor_msgs/msg/JointState", _ns(ts) + 2000, js))
    for i, ts in enumerate(s["ti"]):
        imu = T["sensor_msgs/msg/Imu"](
            header=hdr(ts, "base_link"),
            orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0),
            orientation_covariance=cov9,
            angular_velocity=v3(s["gyro"][i]),
            angular_velocity_covariance=cov9,
            linear_acceleration=v3(s["acc"][i]),
            linear_acceleration_covariance=cov9,
        )
        out.append(("/imu", "sensor_msgs/msg/Imu", _ns(ts) + 3000, imu))
    for i, ts in enumerate(s["tt"]):
        w = T["geometry_msgs/msg/WrenchStamped"](
            header=hdr(ts, "base_link"),
            wrench=T["geometry_msgs/msg/Wrench"](
                force=v3([0, 0, s["thrust"][i]]), torque=v3([0, 0, 0])
            ),
        )
        out.append(("/thrust", "geometry_msgs/msg/WrenchStamped", _ns(ts) + 4000, w))
        p = s["pos"][2 * i] + np.array([0.0625, -0.0625, 0.0])
        pt = T["trajectory_msgs/msg/MultiDOFJointTrajectoryPoint"](
            transforms=[
                T["geometry_msgs/msg/Transform"](
                    translation=v3(p), rotation=Q(x=0.0, y=0.0, z=0.6, w=0.8)
                )
            ],
            velocities=[
                T["geometry_msgs/msg/Twist"](linear=v3(s["vel"][2 * i]), angular=v3([0, 0, 0]))
            ],
            accelerations=[
                T["geometry_msgs/msg/Twist"](linear=v3([0.5, -0.25, 0.0]), angular=v3([0, 0, 0]))
            ],
            time_from_start=T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0),
        )
        traj = T["trajectory_msgs/msg/MultiDOFJointTrajectory"](
            header=hdr(ts), joint_names=["base"], points=[pt]
        )
        out.append(
            ("/reference", "trajectory_msgs/msg/MultiDOFJointTrajectory", _ns(ts) + 5000, traj)
        )
    out.sort(key=lambda m: m[2])
    return out


def _write_rosbags(path: Path, ros1: bool) -> Path:
    """The flight through rosbags' own writers: a ROS 1 bag, or a rosbag2 bag with MCAP storage."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
    msgs = _messages(store)
    writer = Writer1(path) if ros1 else Writer(path, version=8, storage_plugin=StoragePlugin.MCAP)
    with writer as w:
        conns = {}
        for topic, typ, _, _ in msgs:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=store)
        for topic, typ, ns, msg in msgs:
            w.write(conns[topic], ns, serialize(msg, typ))
    return path


def _write_rosbag2(path: Path) -> Path:
    return _write_rosbags(path, ros1=False)


def _write_bag(path: Path) -> Path:
    return _write_rosbags(path, ros1=True)


def _write_mcap(path: Path) -> Path:
    from mcap.writer import CompressionType, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    msgs = _messages(store)
    with path.open("wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD, chunk_size=16 * 1024)
        w.start(profile="ros2", library="quadlog golden test")
        chans: dict[str, int] = {}
        for topic, typ, _, _ in msgs:
            if topic not in chans:
                text, _ = store.generate_msgdef(typ, ros_version=2)
                sid = w.register_schema(typ, "ros2msg", text.encode())
                chans[topic] = w.register_channel(topic, "cdr", sid)
        for seq, (topic, typ, ns, msg) in enumerate(msgs):
            data = bytes(store.serialize_cdr(msg, typ))
            w.add_message(chans[topic], log_time=ns, data=data, publish_time=ns, sequence=seq)
        w.finish()  # type: ignore[no-untyped-call]
    return path


CASES = {
    "ros2_mcap": ("flight.mcap", _write_mcap),
    "rosbag2_mcap": ("flight_rosbag2", _write_rosbag2),
    "ros1_bag": ("flight.bag", _write_bag),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_container_opens_to_its_golden_flightlog(
    case: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("QUADLOG_CACHE_DIR", str(tmp_path / "cache"))
    name, write = CASES[case]
    src = write(tmp_path / name)
    mp = tmp_path / "map.toml"
    mp.write_text(MAP)
    log = open_log(src, load_map(mp))
    golden = GOLDEN / f"{case}.parquet"
    if os.environ.get("QUADLOG_REGENERATE_GOLDEN"):
        GOLDEN.mkdir(exist_ok=True)
        keep = log.meta
        log.meta = dataclasses.replace(keep, extra={})  # no paths in the golden file
        write_parquet(log, golden)
        log.meta = keep
    want = read_parquet(golden)
    assert log.columns == want.columns
    for c in want.columns:
        got, exp = log[c], want[c]
        assert got.shape == exp.shape, c
        # bitwise but for the last bits: a reader change shows, a rounding of 1e-16 does not
        worst = float(np.max(np.abs(got - exp) / np.maximum(1.0, np.abs(exp))))
        assert worst <= 1e-13, f"{case}: column {c} differs from golden by {worst:.3g}"
    for key in ("mass", "derived", "start_time_ns"):
        assert log.meta[key] == want.meta[key], key


def test_the_three_containers_agree() -> None:
    logs = {c: read_parquet(GOLDEN / f"{c}.parquet") for c in CASES}
    base = logs["ros2_mcap"]
    for c, lg in logs.items():
        assert lg.columns == base.columns, c
        for col in base.columns:
            np.testing.assert_allclose(lg[col], base[col], rtol=0, atol=1e-12, err_msg=f"{c} {col}")
