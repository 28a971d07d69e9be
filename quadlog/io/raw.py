"""The raw side of ingest: per-topic series at their native rates, as the file holds them.

A :class:`RawLog` is what every reader returns: the file's topics with the counts the file
itself states (summary statistics, index, metadata), and decoded :class:`Series` for the topics
that were asked for. Nothing is resampled, converted between frames or unit-corrected here;
that is the alignment step (:mod:`quadlog.io.align`), which is explicit and parameterised.

Field names of decoded series are the message's own field paths, dotted, e.g. for
``geometry_msgs/msg/PoseStamped``: ``pose.position.x`` ... ``pose.orientation.w``; for
``nav_msgs/msg/Odometry``: ``pose.pose.position.x``, ``twist.twist.linear.x``; for
``sensor_msgs/msg/Imu``: ``angular_velocity.x``, ``linear_acceleration.x``,
``orientation.w``; array elements as ``name[i]`` (``points[0].transforms[0].translation.x``,
``velocity[2]``). PX4 ULog fields keep pyulog's names (``vx``, ``q[0]``, ``xy_valid``).
Message type names are normalised to the ROS 2 form ``pkg/msg/Type`` for both ROS versions;
ULog topics have the type ``px4/<topic name>``.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from quadlog.io.containers.tabular import RawTable

__all__ = [
    "MAX_EXPANSION_ENV",
    "SUPPORTED_ENCODINGS",
    "RawLog",
    "Series",
    "StampSource",
    "TopicInfo",
]

StampSource = Literal["header", "log_time", "ulog_timestamp"]


@dataclasses.dataclass
class Series:
    """One decoded topic: ``n`` samples of numeric fields with their time stamps.

    ``stamp_ns`` is the header stamp when the message has one (``stamp_source = "header"``),
    else the log (receive) time; ``log_time_ns`` is always the log time. Both are ``int64``
    nanoseconds, in file order (not sorted, not de-duplicated: alignment does that and says so).
    """

    topic: str
    msgtype: str
    stamp_ns: NDArray[np.int64]
    log_time_ns: NDArray[np.int64]
    fields: dict[str, NDArray[Any]]
    frame_id: str = ""
    stamp_source: StampSource = "header"

    def __len__(self) -> int:
        return int(self.stamp_ns.shape[0])

    def field(self, name: str) -> NDArray[np.float64]:
        """A field as float64; raises ``KeyError`` naming the topic and the fields present."""
        try:
            return np.asarray(self.fields[name], dtype=np.float64)
        except KeyError:
            have = ", ".join(sorted(self.fields)[:30])
            msg = f"topic {self.topic!r} ({self.msgtype}) has no field {name!r}; fields: {have}"
            raise KeyError(msg) from None


@dataclasses.dataclass(frozen=True)
class TopicInfo:
    """A topic as the file describes it. ``count`` is the file's own statistic."""

    topic: str
    msgtype: str
    count: int
    encoding: str  # "cdr", "ros1", "json", "ulog", ...
    connections: int = 1


@dataclasses.dataclass
class RawLog:
    """What a reader returns: topics, decoded series, metadata and warnings.

    Beside the series, what a container holds for a profile to interpret, so that profiles
    never open the file: ``metadata_records`` (an MCAP file's metadata records, name -> its
    string map; every one the file has), ``attachments`` (the data of the MCAP attachments
    asked for by name, each handed over only once its CRC is checked) and ``texts`` (the first
    ``std_msgs/String`` of each topic asked for, ROS 1 bags). A table (Parquet, CSV) lists its
    columns as topics, each with the file's row count, and, once read, holds its content in
    ``table``.
    """

    path: str
    format: str  # "mcap", "ros1bag", "rosbag2", "ulog", "dataflash", "tlog", "parquet", "csv"
    topics: list[TopicInfo]
    series: dict[str, Series] = dataclasses.field(default_factory=dict)
    metadata: dict[str, Any] = dataclasses.field(default_factory=dict)
    warnings: list[str] = dataclasses.field(default_factory=list)
    start_ns: int | None = None  # earliest log time, None when the file has no messages
    end_ns: int | None = None  # latest log time
    metadata_records: dict[str, dict[str, str]] = dataclasses.field(default_factory=dict)
    attachments: dict[str, bytes] = dataclasses.field(default_factory=dict)
    texts: dict[str, str] = dataclasses.field(default_factory=dict)
    table: RawTable | None = None

    @property
    def duration_s(self) -> float:
        """Seconds between the first and last message; 0 for an empty log (never negative)."""
        if self.start_ns is None or self.end_ns is None or self.end_ns < self.start_ns:
            return 0.0
        return (self.end_ns - self.start_ns) / 1e9

    def topic_info(self, topic: str) -> TopicInfo | None:
        return next((t for t in self.topics if t.topic == topic), None)

    def message_count(self) -> int:
        return sum(t.count for t in self.topics)


SUPPORTED_ENCODINGS = ("cdr", "ros1", "json")
"""The message encodings quadlog's ROS readers decode (every other is listed, not decoded)."""

MAX_EXPANSION_ENV = "QUADLOG_MAX_EXPANSION"
"""The environment variable that sets how many times its stored size a compressed chunk may
expand to (every container's decompression budget); the CLI's ``--max-expansion``."""
