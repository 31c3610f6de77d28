"""ROS 1 messages -> ROS 2 CDR, for copying the topics of a ROS 1 bag into a rosbag2 bag
(as rosbags.convert).

A ROS 1 message of a type that ROS 2 Jazzy also has (sensor_msgs/Image, CameraInfo, ...)
is rebuilt as the Jazzy type, fields matched by name (ROS 1-only fields such as
Header.seq are dropped), so the copy reads like a ROS 2 recording; other types keep their
ROS 1 definition, serialized as CDR.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

from bags.typesys import jazzy_typestore

ToCdr = Callable[[bytes], bytes]


def rebuild(src: Any, cls: Any, store: Any) -> Any:
    """Copy message `src` into the dataclass `cls` of `store`, field by field by name."""
    kwargs = {}
    for f in dataclasses.fields(cls):
        value = getattr(src, f.name)
        if dataclasses.is_dataclass(value):
            value = rebuild(value, store.types[value.__msgtype__], store)
        elif isinstance(value, list) and value and dataclasses.is_dataclass(value[0]):
            value = [rebuild(v, store.types[v.__msgtype__], store) for v in value]
        kwargs[f.name] = value
    return cls(**kwargs)


def ros1_to_ros2(src_store: Any, msgtype: str) -> tuple[str, str, ToCdr]:
    """(ROS 2 message definition, RIHS01 hash, raw ROS 1 bytes -> CDR bytes) for copying
    `msgtype` from a ROS 1 bag whose types are in `src_store`."""
    jazzy = jazzy_typestore()
    if msgtype in jazzy.types:
        msgdef, _ = jazzy.generate_msgdef(msgtype, ros_version=2)
        cls = jazzy.types[msgtype]

        def convert(raw: bytes) -> bytes:
            msg = rebuild(src_store.deserialize_ros1(raw, msgtype), cls, jazzy)
            return bytes(jazzy.serialize_cdr(msg, msgtype))

        return msgdef, jazzy.hash_rihs01(msgtype), convert
    msgdef, _ = src_store.generate_msgdef(msgtype, ros_version=2)

    def same_type(raw: bytes) -> bytes:
        return bytes(src_store.serialize_cdr(src_store.deserialize_ros1(raw, msgtype), msgtype))

    return msgdef, src_store.hash_rihs01(msgtype), same_type
