"""Topic maps: which topic feeds which FlightLog role, in which frames and units.

A map is either one of the built-in profiles, chosen by :func:`detect_profile` from the topics a
log holds (and it says which and why), or a user TOML file (``--map FILE``)::

    [topics]
    pose = "/blackbird/pose"        # PoseStamped, PoseWithCovarianceStamped, Odometry, ...
    velocity = "/blackbird/vel"     # optional; TwistStamped, Vector3Stamped or Odometry
    imu = "/blackbird/imu"          # optional; Imu
    thrust = "/blackbird/thrust"    # optional; WrenchStamped, Vector3Stamped, AttitudeTarget, ...
    setpoint = "/reference"         # optional; MultiDOFJointTrajectory or PoseStamped
    rotor_speeds = "/motors"        # optional; JointState (velocity) or mav_msgs Actuators
    wind = "/wind"                  # optional; Vector3Stamped, ground truth
    [frames]
    world = "enu"                   # enu | ned (default for every source)
    body = "frd"                    # flu | frd
    velocity = "world"              # world | body: the frame of the velocity source's vectors
    [frames.imu]                    # per-source override, any role
    body = "flu"
    [units]
    thrust = "mass_normalized"      # newton | mass_normalized | normalized (0..1)
    [vehicle]
    mass = 0.915                    # kg
    name = "bb-quad"                # optional: which vehicle flew (fleet rows, drift check)
    [align]                         # quadlog.io.align.AlignSettings
    stamps = "header"

A map for tables (a lab's CSV or Parquet export) has a ``[columns]`` table instead of (or
beside) ``[topics]``, naming the column of each quantity, with ``[frames]`` world and body
named by their axis letters (``nwu``, ``enu``, ``ned``; ``flu``, ``frd``), ``quaternion``
order and the ``angular_rate`` frame, ``[units]`` time and thrust, and the derivative windows
in ``[derive]``: :mod:`quadlog.io.profiles.columns`, and ``datasets/maps/lab-mocap-zup.toml``
for every key.
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path
from typing import Any

from quadlog.io.errors import LogReadError
from quadlog.io.profiles.columns import ColumnMap, parse_column_map
from quadlog.io.raw import RawLog, TopicInfo
from quadlog.model.flightlog import MASS_RANGE

__all__ = ["ROLES", "TopicMap", "detect_profile", "load_map"]

ROLES = ("pose", "velocity", "imu", "thrust", "setpoint", "rotor_speeds", "wind")

POSE_TYPES = (
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "nav_msgs/msg/Odometry",
    "geometry_msgs/msg/TransformStamped",
)
VELOCITY_TYPES = (
    "geometry_msgs/msg/TwistStamped",
    "geometry_msgs/msg/Vector3Stamped",
    "nav_msgs/msg/Odometry",
    "geometry_msgs/msg/TwistWithCovarianceStamped",
)
THRUST_TYPES = (
    "geometry_msgs/msg/WrenchStamped",
    "geometry_msgs/msg/Vector3Stamped",
    "mavros_msgs/msg/AttitudeTarget",
    "std_msgs/msg/Float64",
    "std_msgs/msg/Float32",
)
SETPOINT_TYPES = ("trajectory_msgs/msg/MultiDOFJointTrajectory", "geometry_msgs/msg/PoseStamped")


@dataclasses.dataclass
class TopicMap:
    """Roles to topics, with frames, units and vehicle facts. ``profile`` names the source."""

    topics: dict[str, str]
    world: str = "enu"
    body: str = "flu"
    velocity_frame: str | None = None  # None: body for Odometry, world otherwise
    per_source: dict[str, dict[str, str]] = dataclasses.field(default_factory=dict)
    thrust_units: str = "newton"
    mass: float | None = None
    align: dict[str, Any] = dataclasses.field(default_factory=dict)
    profile: str = "user"
    vehicle_name: str | None = None  # [vehicle] name: which vehicle flew (fleet rows, drift)
    reason: str = ""
    columns: ColumnMap | None = None  # [columns]: a table's columns (lab CSV/Parquet exports)

    def frames_of(self, role: str) -> tuple[str, str]:
        o = self.per_source.get(role, {})
        return o.get("world", self.world), o.get("body", self.body)

    def to_dict(self) -> dict[str, object]:
        return dataclasses.asdict(self)


def _choice(src: str, key: str, value: object, allowed: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in allowed:
        raise LogReadError(src, f"'{key}' must be one of {', '.join(allowed)}, got {value!r}")
    return value


def _short(value: object) -> str:
    """``repr(value)``, cut to a readable length (a value can be a huge string)."""
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def load_map(path: str | Path) -> TopicMap:
    """Read a user topic map (TOML); errors name the file and the key."""
    p = Path(path)
    src = str(p)
    try:
        with p.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise LogReadError(src, "topic map does not exist") from None
    except OSError as err:
        raise LogReadError(src, f"cannot read topic map: {err.strerror}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:  # TOML is UTF-8
        raise LogReadError(src, f"topic map is not valid TOML: {err}") from None
    unknown = set(data) - {"topics", "frames", "units", "vehicle", "align", "columns", "derive"}
    if unknown:
        raise LogReadError(src, f"unknown table(s) {', '.join(sorted(unknown))} in topic map")
    has_columns = "columns" in data
    known = {
        "frames": {"world", "body", "velocity", *ROLES}
        | ({"angular_rate", "quaternion"} if has_columns else set()),
        "units": {"thrust"} | ({"time", "time_origin"} if has_columns else set()),
        "vehicle": {"mass", "name"},
    }
    for table, keys in known.items():
        value = data.get(table, {})
        if not isinstance(value, dict):
            raise LogReadError(src, f"[{table}] must be a table, got {_short(value)}")
        if extra := sorted(set(value) - keys):
            raise LogReadError(src, f"[{table}] {', '.join(extra)}: unknown key")
    cmap = parse_column_map(src, data) if has_columns else None
    topics = data.get("topics", {})
    if not isinstance(topics, dict) or ("pose" not in topics and (cmap is None or topics)):
        raise LogReadError(
            src,
            'topic map needs [topics] pose = "/your/pose/topic" (or, for a table, [columns])',
        )
    bad = set(topics) - set(ROLES)
    if bad:
        raise LogReadError(
            src, f"unknown role(s) {', '.join(sorted(bad))}; roles: {', '.join(ROLES)}"
        )
    for role, name in topics.items():
        if not isinstance(name, str) or not name:
            raise LogReadError(src, f"topics.{role} must be a topic name, got {name!r}")
    frames = data.get("frames", {})
    if cmap is not None and not topics:  # a table's map: its frames were checked as axis triples
        world, body = "enu", "flu"
    else:
        world = _choice(src, "frames.world", frames.get("world", "enu"), ("enu", "ned"))
        body = _choice(src, "frames.body", frames.get("body", "flu"), ("flu", "frd"))
    vframe = frames.get("velocity")
    if vframe is not None:
        vframe = _choice(src, "frames.velocity", vframe, ("world", "body"))
    per: dict[str, dict[str, str]] = {}
    for role in ROLES:
        sub = frames.get(role)
        if isinstance(sub, dict):
            per[role] = {}
            if "world" in sub:
                per[role]["world"] = _choice(
                    src, f"frames.{role}.world", sub["world"], ("enu", "ned")
                )
            if "body" in sub:
                per[role]["body"] = _choice(src, f"frames.{role}.body", sub["body"], ("flu", "frd"))
            if extra := sorted(set(sub) - {"world", "body"}):
                raise LogReadError(src, f"[frames.{role}] {', '.join(extra)}: unknown key")
        elif sub is not None and role != "velocity":  # frames.velocity: the velocity's frame
            raise LogReadError(src, f"frames.{role} must be a table, got {_short(sub)}")
    units = data.get("units", {})
    thrust_units = (
        cmap.thrust_units
        if cmap is not None and not topics
        else _choice(
            src,
            "units.thrust",
            units.get("thrust", "newton"),
            ("newton", "mass_normalized", "normalized"),
        )
    )
    mass = data.get("vehicle", {}).get("mass")
    lo, hi = MASS_RANGE
    if mass is not None and (
        isinstance(mass, bool) or not isinstance(mass, int | float) or not lo <= mass <= hi
    ):
        raise LogReadError(
            src, f"vehicle.mass must be a number of kg from {lo:g} to {hi:g}, got {mass!r}"
        )
    name = data.get("vehicle", {}).get("name")
    if name is not None and (not isinstance(name, str) or not name.strip()):
        raise LogReadError(src, f"vehicle.name must be a non-empty string, got {name!r}")
    align = data.get("align", {})
    if not isinstance(align, dict):
        raise LogReadError(src, "[align] must be a table")
    from quadlog.errors import InvalidValueError
    from quadlog.io.align import AlignSettings

    try:
        AlignSettings.from_table(align)
    except InvalidValueError as err:
        raise LogReadError(src, str(err)) from None
    return TopicMap(
        topics=dict(topics),
        world=world,
        body=body,
        velocity_frame=vframe,
        per_source=per,
        thrust_units=thrust_units,
        mass=float(mass) if mass is not None else None,
        align=dict(align),
        profile=f"map:{p.name}",
        reason=f"topic map {p}",
        vehicle_name=name.strip() if name is not None else None,
        columns=cmap,
    )


def _by_type(raw: RawLog, types: tuple[str, ...], prefer: tuple[str, ...] = ()) -> TopicInfo | None:
    cands = [t for t in raw.topics if t.msgtype in types and t.count > 0]
    if not cands:
        return None

    def score(t: TopicInfo) -> tuple[int, int, int]:
        named = any(k in t.topic.lower() for k in prefer)
        return (int(named), -types.index(t.msgtype), t.count)

    return max(cands, key=score)


# profiles known by their topic names: the pose topic that identifies them, the other roles'
# topics (used when present) and the map's options
_NAMED_PROFILES: tuple[tuple[str, dict[str, str], dict[str, Any]], ...] = (
    (
        "/quadlog/pose",
        {
            "velocity": "/quadlog/velocity",
            "imu": "/quadlog/imu",
            "thrust": "/quadlog/thrust",
            "setpoint": "/quadlog/setpoint",
            "rotor_speeds": "/quadlog/rotor_speeds",
            "wind": "/quadlog/wind_truth",
        },
        {"profile": "quadlog-sim", "reason": "topics /quadlog/* written by quadlog's simulator"},
    ),
    (
        "/mavros/local_position/pose",
        {
            "velocity": "/mavros/local_position/velocity_local",
            "imu": "/mavros/imu/data",
            "thrust": "/mavros/setpoint_raw/target_attitude",
            "setpoint": "/mavros/setpoint_position/local",
        },
        {
            "thrust_units": "normalized",
            "profile": "mavros",
            "reason": "MAVROS topics (/mavros/local_position/pose); ENU/FLU per REP-103, "
            "thrust of AttitudeTarget normalised",
        },
    ),
)


#: What the readers' warnings say when part of a file could not be read: a refusal for a
#: missing topic names it, since the topic may be in the part that was lost.
_DAMAGE = ("truncated", "corrupt", "beyond", "too large")


def _no_pose(raw: RawLog) -> str:
    """One line: no pose topic; what the log has (with the encodings quadlog cannot decode,
    and which it can). When part of the file could not be read (a truncation, a corrupt
    chunk) that is the cause named first: the pose topic may be in the part that was lost."""
    from quadlog.io.raw import SUPPORTED_ENCODINGS

    decodable = (*SUPPORTED_ENCODINGS, "ulog")
    parts = []
    for t in raw.topics:
        enc = "" if t.encoding in decodable else f", message encoding {t.encoding!r}"
        parts.append(f"{t.topic} ({t.msgtype or 'no schema'}{enc})")
    have = ", ".join(parts) or "no topics"
    text = f"no pose topic (PoseStamped, Odometry, ...) found; the log has: {have}"
    if any(t.encoding not in decodable for t in raw.topics):
        text += f"; quadlog decodes the message encodings {', '.join(SUPPORTED_ENCODINGS)}"
    damage = [w for w in raw.warnings if any(k in w for k in _DAMAGE)]
    if damage:
        return "; ".join(damage) + f"; in what was read, {text}"
    return text


def detect_profile(raw: RawLog) -> TopicMap:
    """Choose a built-in profile from the topics present; ``reason`` says which and why.

    Raises :class:`LogReadError` naming what is there when no pose source can be found.
    """
    names = {t.topic for t in raw.topics}
    for pose_topic, roles, options in _NAMED_PROFILES:
        if pose_topic in names:
            topics = {"pose": pose_topic} | {r: t for r, t in roles.items() if t in names}
            return TopicMap(topics, "enu", "flu", "world", **options)
    pose = _by_type(
        raw, POSE_TYPES, ("pose", "odom", "mocap", "vicon", "optitrack", "ground_truth")
    )
    if pose is None:
        raise LogReadError(raw.path, _no_pose(raw))
    topics = {"pose": pose.topic}
    vel = _by_type(
        raw,
        ("geometry_msgs/msg/TwistStamped", "geometry_msgs/msg/TwistWithCovarianceStamped"),
        ("vel", "twist"),
    )
    if vel is not None:
        topics["velocity"] = vel.topic
    elif pose.msgtype == "nav_msgs/msg/Odometry":
        topics["velocity"] = pose.topic
    imu = _by_type(raw, ("sensor_msgs/msg/Imu",), ("imu",))
    if imu is not None:
        topics["imu"] = imu.topic
    thrust = next(
        (
            t
            for t in raw.topics
            if t.msgtype in THRUST_TYPES and "thrust" in t.topic.lower() and t.count > 0
        ),
        None,
    )
    if thrust is not None:
        topics["thrust"] = thrust.topic
    sp = _by_type(
        raw, ("trajectory_msgs/msg/MultiDOFJointTrajectory",), ("traj", "command", "setpoint")
    )
    if sp is not None:
        topics["setpoint"] = sp.topic
    rot = _by_type(
        raw, ("sensor_msgs/msg/JointState", "mav_msgs/msg/Actuators"), ("motor", "rotor")
    )
    if rot is not None:
        topics["rotor_speeds"] = rot.topic
    chosen = ", ".join(f"{k}={v}" for k, v in topics.items())
    return TopicMap(
        topics,
        "enu",
        "flu",
        None,
        profile="ros-mocap",
        reason=f"generic ROS set-up chosen by message type ({chosen}); frames assumed "
        "ENU/FLU (REP-103): pass --map to declare others",
    )
