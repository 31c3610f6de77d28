"""Bags written with `rosbags` directly (not with our BagWriter), as other tools write them,
and outputs read back with the independent `mcap` library.

`write_bag(path, messages)` writes a rosbag2 MCAP directory; `bare=True` leaves only the
.mcap file (no metadata.yaml), as the mcap CLI and many recorders do.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from semarflow_core.compressed_image import encode_compressed

TS = get_typestore(Stores.ROS2_JAZZY)
IMAGE, COMPRESSED = "sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"


def header(stamp_ns: int, frame_id: str = "camera") -> Any:
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return TS.types["std_msgs/msg/Header"](
        stamp=TS.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=frame_id)


def image(stamp_ns: int, arr: np.ndarray, encoding: str, frame_id: str = "camera") -> Any:
    a = np.ascontiguousarray(arr)
    return TS.types[IMAGE](header=header(stamp_ns, frame_id), height=a.shape[0],
                           width=a.shape[1], encoding=encoding, is_bigendian=0,
                           step=a.strides[0], data=a.reshape(-1).view(np.uint8).copy())


def compressed(stamp_ns: int, arr: np.ndarray, codec: str, frame_id: str = "camera",
               quality: int = 95) -> Any:
    f = encode_compressed(arr, codec, quality)
    return TS.types[COMPRESSED](header=header(stamp_ns, frame_id), format=f["format"],
                                data=np.frombuffer(f["data"], np.uint8).copy())


def camera_info(stamp_ns: int, h: int, w: int, frame_id: str = "camera") -> Any:
    k = np.array([700.0, 0, w / 2, 0, 700.0, h / 2, 0, 0, 1])
    p = np.array([700.0, 0, w / 2, 0, 0, 700.0, h / 2, 0, 0, 0, 1, 0])
    roi = TS.types["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0,
                                                       width=0, do_rectify=False)
    return TS.types[CAMERA_INFO](header=header(stamp_ns, frame_id), height=h, width=w,
                                 distortion_model="plumb_bob", d=np.zeros(5), k=k,
                                 r=np.eye(3).reshape(-1), p=p, binning_x=0, binning_y=0,
                                 roi=roi)


def write_bag(path: Path, messages: Iterable[tuple[str, str, int, Any]],
              bare: bool = False) -> Path:
    """Write (topic, msgtype, log_time_ns, msg) tuples; returns the bag (or .mcap) path."""
    with Writer(path, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        conns: dict[str, Any] = {}
        for topic, msgtype, log_ns, msg in messages:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=TS)
            w.write(conns[topic], int(log_ns), TS.serialize_cdr(msg, msgtype))
    if not bare:
        return path
    mcap = next(path.glob("*.mcap"))
    target = path.with_suffix(".mcap")
    shutil.move(str(mcap), target)
    shutil.rmtree(path)
    return target


def textured(k: int, h: int = 32, w: int = 48, shift: tuple[int, int] = (2, 1)) -> np.ndarray:
    """Frame k of a smooth random texture translating by `shift` (dx, dy) per frame."""
    import cv2

    rng = np.random.default_rng(5)
    big = cv2.resize(rng.integers(0, 256, (h // 4 + 8, w // 4 + 8, 3), dtype=np.uint8),
                     (w + 32, h + 32), interpolation=cv2.INTER_CUBIC)
    dx, dy = shift
    y0, x0 = 16 - dy * (k % 8), 16 - dx * (k % 8)
    return np.ascontiguousarray(big[y0:y0 + h, x0:x0 + w])


def labels(h: int = 32, w: int = 48) -> np.ndarray:
    lab = np.full((h, w), 2, np.uint8)  # building
    lab[h // 2:] = 0  # road
    lab[4:12, 8:20] = 13  # car
    return lab


def read_mcap(path: Path) -> dict[str, list[Any]]:
    """topic -> decoded messages (mcap + mcap_ros2), from a bag directory or .mcap file."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    files = [path] if path.is_file() else sorted(path.glob("*.mcap"))
    out: dict[str, list[Any]] = {}
    for f in files:
        with open(f, "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            for _, channel, _, msg in reader.iter_decoded_messages():
                out.setdefault(channel.topic, []).append(msg)
    return out


def stamp(msg: Any) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
