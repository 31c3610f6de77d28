"""flow_node on compressed transports over real DDS (image_transport's `.../compressed`).

One node subprocess with `image_transport:=compressed` and `semantic_transport:=compressed`
and a random-init semantic checkpoint; the camera is remapped (`-r image:=/cam/image_raw`),
so the node must subscribe `/cam/image_raw/compressed` as image_transport names it. The
published flow must equal FlowEstimator's on the decoded frames; a JPEG label map is
dropped with a warning that asks for PNG.
"""

from __future__ import annotations

import time

import numpy as np
from node_helpers import (
    Harness,
    flow_of,
    make_checkpoint,
    pick_domain_id,
    scene,
    start_node,
    stop,
)
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CompressedImage

from semarflow_core.compressed_image import encode_compressed, to_labels, to_rgb
from semarflow_core.estimator import FlowEstimator

CAMERA, SEMANTIC = "/cam/image_raw/compressed", "/zc/semantic/compressed"


def _compressed(fields: dict, stamp_ns: int) -> CompressedImage:
    msg = CompressedImage(format=fields["format"])
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    msg.header.frame_id = "camera"
    msg.data = fields["data"]
    return msg


def test_compressed_camera_and_png_semantics_give_the_estimators_flow(tmp_path):
    domain = pick_domain_id()
    ck = make_checkpoint(tmp_path / "final.pt", "final")
    node = start_node(domain, tmp_path / "node.log", [
        "-r", "__ns:=/zc", "-r", "image:=/cam/image_raw", "-p", f"checkpoint:={ck}",
        "-p", "device:=cpu", "-p", "input_height:=64", "-p", "input_width:=128",
        "-p", "engine:=torch", "-p", "precision:=fp32",
        "-p", "image_transport:=compressed", "-p", "semantic_transport:=compressed"])
    h = Harness(domain, ["/zc"])
    try:
        qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
        cam = h.node.create_publisher(CompressedImage, CAMERA, qos)
        sem = h.node.create_publisher(CompressedImage, SEMANTIC, qos)
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not (
                cam.get_subscription_count() and sem.get_subscription_count()
                and h.node.count_publishers("/zc/flow")):
            time.sleep(0.1)
        assert cam.get_subscription_count() and sem.get_subscription_count(), (
            (tmp_path / "node.log").read_text())
        time.sleep(0.5)
        t0 = 5_000_000_000
        frames = []
        for k in range(3):
            rgb, labels = scene(k)
            c, s = encode_compressed(rgb, "jpeg", 90), encode_compressed(labels, "png")
            frames.append((to_rgb(c_msg := _compressed(c, t0 + k * 100_000_000)),
                           to_labels(_compressed(s, 0))))
            sem.publish(_compressed(s, t0 + k * 100_000_000))
            cam.publish(c_msg)
            time.sleep(0.3)
        est = FlowEstimator(ck, "cpu", "fp32", (64, 128), engine="torch")
        for k in (1, 2):
            msg = h.output("/zc/flow", t0 + k * 100_000_000, timeout=30)
            assert msg is not None, (tmp_path / "node.log").read_text()
            want = est.estimate(frames[k - 1][0], frames[k][0], frames[k - 1][1],
                                frames[k][1]).forward
            np.testing.assert_allclose(flow_of(msg), want, atol=1e-3)

        lossy = encode_compressed(scene(3)[1], "jpeg")  # a JPEG label map: refused
        sem.publish(_compressed(lossy, t0 + 300_000_000))
        status = h.status("/zc/flow_node", after=time.monotonic(), timeout=15,
                          until=lambda r: r[2].get("bad_semantic") == "1")
        assert status is not None, (tmp_path / "node.log").read_text()
        assert status[2]["image_topic"] == CAMERA and status[2]["semantic_topic"] == SEMANTIC
        h.wait(lambda: "lossy" in (tmp_path / "node.log").read_text(), timeout=5)
        assert "PNG" in (tmp_path / "node.log").read_text()
    finally:
        h.close()
        stop(node)
