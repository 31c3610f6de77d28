"""Message types of bags: the ROS 2 Jazzy type store and header helpers (as rosbags.typesys).

Bags written here are typed with the Jazzy store, so they open in `ros2 bag play`,
Foxglove and the `mcap` tools.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

from bags.errors import BagError

IMAGE_TYPE = "sensor_msgs/msg/Image"
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"


@lru_cache(maxsize=1)
def jazzy_typestore() -> Any:
    """The ROS 2 Jazzy message type store (cached; rosbags builds it from source text)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def stamp_to_ns(stamp: Any) -> int:
    """builtin_interfaces/Time (rosbags or rclpy object) -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def header_stamp_ns(msg: Any) -> int:
    """The header stamp of a stamped message in nanoseconds."""
    return stamp_to_ns(msg.header.stamp)


def make_header(stamp_ns: int, frame_id: str, typestore: Any = None) -> Any:
    """A rosbags std_msgs/Header for `stamp_ns` and `frame_id`."""
    ts = typestore or jazzy_typestore()
    stamp_ns = int(stamp_ns)
    if stamp_ns < 0:
        raise BagError(f"negative header stamp {stamp_ns} ns")
    time = ts.types["builtin_interfaces/msg/Time"](
        sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000
    )
    return ts.types["std_msgs/msg/Header"](stamp=time, frame_id=str(frame_id))
