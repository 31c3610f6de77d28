"""`semarflow play`: a live subscriber (separate process, real DDS, isolated domain)
receives every message with the recorded timing scaled by --rate."""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from bags.errors import BagError
from bags.synthetic import T0_NS, translation_frames, write_translation_bag
from semarflow_ros.cli import main
from semarflow_ros.play import message_class, play_bag

SUBSCRIBER = textwrap.dedent(
    """
    import json, sys, time
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Image

    want, timeout = int(sys.argv[1]), float(sys.argv[2])
    rclpy.init()
    node = rclpy.create_node("play_test_listener")
    got = []
    def on_image(msg):
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        got.append((time.monotonic(), stamp, msg.encoding, bytes(msg.data[:16]).hex()))
    node.create_subscription(Image, "/camera/image_raw", on_image, qos_profile_sensor_data)
    sems = []
    node.create_subscription(Image, "/camera/semantic", lambda m: sems.append(1), 10)
    print("READY", flush=True)
    end = time.monotonic() + timeout
    while (len(got) < want or len(sems) < want) and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    print(json.dumps({"images": got, "semantic": len(sems)}), flush=True)
    node.destroy_node()
    rclpy.shutdown()
    """
)


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(random.randint(201, 230))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)
    return env


def test_play_timing_with_live_subscriber(tmp_path: Path) -> None:
    n, size = 8, (16, 24)
    bag = write_translation_bag(tmp_path / "bag", n=n, size=size, fps=10.0)
    script = tmp_path / "sub.py"
    script.write_text(SUBSCRIBER)
    env = _env()
    sub = subprocess.Popen([sys.executable, str(script), str(n), "20"], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert sub.stdout.readline().strip() == "READY"
        play = subprocess.run(
            [sys.executable, "-m", "semarflow_ros.cli", "play", str(bag), "--rate", "2",
             "--wait-for-subscribers", "10", "--delay", "0.5",
             "--topics", "/camera/image_raw", "/camera/semantic"],
            env=env, capture_output=True, text=True, timeout=40,
        )
        assert play.returncode == 0, play.stderr
        assert "published 16 messages" in play.stdout
        out, err = sub.communicate(timeout=30)
    finally:
        if sub.poll() is None:
            sub.kill()
    result = json.loads(out.strip().splitlines()[-1])
    images = result["images"]
    assert len(images) == n, err
    assert result["semantic"] == n
    assert [s for _, s, _, _ in images] == [T0_NS + i * 100_000_000 for i in range(n)]
    rgbs, _, _ = translation_frames(n, size, (2, 1))
    assert all(e == "rgb8" for _, _, e, _ in images)
    assert images[3][3] == rgbs[3].reshape(-1)[:16].tobytes().hex()
    times = np.array([t for t, _, _, _ in images])
    gaps = np.diff(times)
    # 10 Hz recorded, played at rate 2 -> 50 ms apart
    assert np.median(gaps) == pytest.approx(0.05, abs=0.015)
    assert times[-1] - times[0] == pytest.approx(0.35, abs=0.08)


def test_play_errors(tmp_path: Path, capsys) -> None:
    bag = write_translation_bag(tmp_path / "bag", n=2, size=(8, 8))
    with pytest.raises(BagError, match=r"topic\(s\) /nope not in bag"):
        play_bag(bag, topics=["/nope"])
    with pytest.raises(BagError, match="rate must be > 0"):
        play_bag(bag, rate=0)
    with pytest.raises(BagError, match="not installed"):
        message_class("nonexistent_msgs/msg/Thing")
    assert message_class("sensor_msgs/msg/Image").__name__ == "Image"
    assert main(["play", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert "no such bag" in err and err.count("\n") == 1


def test_play_bare_mcap_of_large_images_uses_the_shipped_profile(tmp_path: Path) -> None:
    """`semarflow play` of a bare .mcap (rosbags-written) with 832 x 256 frames to a
    best-effort subscriber that has the shipped Fast DDS profile; play is started without
    the variable and must apply the profile itself (docs/node.md, "Large images")."""
    import rosbag_fixtures as rf

    from semarflow_ros import dds_profile

    n = 10
    msgs = [("/camera/image_raw", rf.IMAGE, T0_NS + k * 100_000_000,
             rf.image(T0_NS + k * 100_000_000, np.full((256, 832, 3), k, np.uint8), "rgb8"))
            for k in range(n)]
    bag = rf.write_bag(tmp_path / "big", msgs, bare=True)
    script = tmp_path / "sub.py"
    script.write_text(SUBSCRIBER.replace("len(sems) < want", "False"))
    env = _env()
    env.pop(dds_profile.ENV_VAR, None)
    sub_env = dict(env, **{dds_profile.ENV_VAR: str(dds_profile.profile_path())})
    sub = subprocess.Popen([sys.executable, str(script), str(n), "40"], env=sub_env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert sub.stdout.readline().strip() == "READY"
        play = subprocess.run(
            [sys.executable, "-m", "semarflow_ros.cli", "play", str(bag),
             "--wait-for-subscribers", "20", "--delay", "1.0"],
            env=env, capture_output=True, text=True, timeout=90)
        assert play.returncode == 0, play.stderr
        out, err = sub.communicate(timeout=60)
    finally:
        if sub.poll() is None:
            sub.kill()
    images = json.loads(out.strip().splitlines()[-1])["images"]
    assert len({s for _, s, _, _ in images}) >= 0.9 * n, err
