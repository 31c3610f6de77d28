"""Camera and consumer processes for the large-image DDS test (tests/test_dds_large_images.py).

    python tests/dds_peers.py camera  TOPIC FRAMES RATE_HZ READY_FILE [HxW]
    python tests/dds_peers.py consumer TOPIC RESULT_JSON DURATION_S READY_FILE

Both use best-effort, keep-last QoS (the sensor-data profile a camera driver and a
perception consumer use). The camera waits until it has a subscriber and READY_FILE
exists (written by the consumer once it sees a publisher of its topic), then publishes
FRAMES rgb8 frames of size HxW (default 256x832, 640 kB) at RATE_HZ with header stamps
1/RATE_HZ apart. The consumer records the header stamps it receives and writes them to
RESULT_JSON after DURATION_S seconds or when SIGTERM arrives.
"""

from __future__ import annotations

import array
import json
import os
import signal
import sys
import time

import numpy as np
import rclpy
from rclpy.qos import QoSPresetProfiles
from sensor_msgs.msg import Image


def camera(topic: str, frames: int, rate: float, ready: str, size: str = "256x832") -> None:
    h, w = (int(v) for v in size.split("x"))
    rclpy.init()
    node = rclpy.create_node("dds_test_camera")
    pub = node.create_publisher(Image, topic, QoSPresetProfiles.SENSOR_DATA.value)
    deadline = time.monotonic() + 120.0
    while time.monotonic() < deadline and not (pub.get_subscription_count() > 0
                                               and os.path.exists(ready)):
        time.sleep(0.05)
    time.sleep(2.0)  # let every reverse match settle (node -> consumer as well)
    rng = np.random.default_rng(0)
    base = rng.integers(0, 256, (h, w + 3 * frames, 3), dtype=np.uint8)
    t0 = 1_000_000_000_000
    for k in range(frames):
        rgb = np.ascontiguousarray(base[:, 3 * k:3 * k + w])
        msg = Image(height=h, width=w, encoding="rgb8", is_bigendian=0, step=3 * w)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(
            t0 + round(k * 1e9 / rate), 1_000_000_000)
        msg.header.frame_id = "camera"
        msg.data = array.array("B", rgb.tobytes())
        pub.publish(msg)
        print(f"sent {k}", flush=True)
        time.sleep(1.0 / rate)
    time.sleep(1.0)
    node.destroy_node()
    rclpy.shutdown()


def consumer(topic: str, result: str, duration: float, ready: str) -> None:
    rclpy.init()
    node = rclpy.create_node("dds_test_consumer")
    stamps: list[int] = []
    sizes: list[int] = []

    def on_msg(msg: Image) -> None:
        stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
        sizes.append(len(msg.data))

    node.create_subscription(Image, topic, on_msg, QoSPresetProfiles.SENSOR_DATA.value)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    deadline = time.monotonic() + duration
    announced = False
    while time.monotonic() < deadline and not stop:
        rclpy.spin_once(node, timeout_sec=0.05)
        if not announced and node.count_publishers(topic) > 0:
            with open(ready, "w") as fh:
                fh.write("ready\n")
            announced = True
    with open(result + ".tmp", "w") as fh:
        json.dump({"stamps": stamps, "sizes": sizes}, fh)
    os.replace(result + ".tmp", result)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    role, *rest = sys.argv[1:]
    if role == "camera":
        camera(rest[0], int(rest[1]), float(rest[2]), rest[3], *rest[4:5])
    elif role == "consumer":
        consumer(rest[0], rest[1], float(rest[2]), rest[3])
    else:
        sys.exit(f"unknown role {role!r}")
