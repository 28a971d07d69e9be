"""ROS messages for the decoder tests: the bundled type stores and a header of each dialect."""

from __future__ import annotations

from typing import Any

from rosbags.typesys import Stores, get_typestore


def store(kind: str) -> Any:
    """rosbags' ROS 1 Noetic store for ``"ros1"``, else ROS 2 Humble (CDR)."""
    return get_typestore(Stores.ROS1_NOETIC if kind == "ros1" else Stores.ROS2_HUMBLE)


def header(store: Any, i: int, frame: str) -> Any:
    """A ``std_msgs/Header`` for message ``i`` (ROS 1 headers carry ``seq``)."""
    t = store.types
    stamp = t["builtin_interfaces/msg/Time"](sec=1_700_000_000 + i, nanosec=(7919 * i) % 10**9)
    if store.fielddefs["std_msgs/msg/Header"][1][0][0] == "seq":
        return t["std_msgs/msg/Header"](seq=i, stamp=stamp, frame_id=frame)
    return t["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)
