"""`--semantic-topic none` of `replay` and `bag2dataset`: camera only, blank label maps.

A camera-only bag (no semantic topic, as a dashcam records) goes through a model with
semantic input: replay's flow equals FlowEstimator's on blank maps with ungated
boundaries, bag2dataset writes all-ignore (255) label maps; without `none` both refuse
the bag in one line (exit 2).
"""

from __future__ import annotations

import subprocess
import sys

import cv2
import numpy as np
import pytest
from node_helpers import make_checkpoint
from rosbag_fixtures import IMAGE, image, read_mcap, stamp, textured, write_bag

from bags.replay import ReplayOptions, replay_bag
from semarflow_core.blank_maps import BlankMapModel, blank_labels
from semarflow_core.boundaries import motion_boundaries
from semarflow_core.estimator import FlowEstimator

T0 = 1_000_000_000_000
H, W = 32, 48


@pytest.fixture(scope="module")
def camera_bag(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("camonly")
    msgs = [("/camera/image_raw", IMAGE, T0 + k * 100_000_000,
             image(T0 + k * 100_000_000, textured(k), "rgb8")) for k in range(4)]
    return write_bag(tmp / "dashcam", msgs), make_checkpoint(tmp / "final.pt", "final")


def test_blank_map_model_fills_only_missing_maps():
    est = FlowEstimator(None, "cpu", "fp32", (64, 64), engine="torch")
    a, b = textured(0), textured(1)
    lab = np.zeros((H, W), np.uint8)
    wrapped = BlankMapModel(est)
    assert wrapped.uses_semantics and wrapped.engine == "torch"  # attributes pass through
    blank = est.estimate(a, b, blank_labels(a.shape), blank_labels(b.shape)).forward
    np.testing.assert_array_equal(wrapped.estimate(a, b).forward, blank)
    np.testing.assert_array_equal(wrapped.estimate(a, b, lab, lab).forward,
                                  est.estimate(a, b, lab, lab).forward)
    assert not np.array_equal(blank, est.estimate(a, b, lab, lab).forward)


def test_replay_camera_only_bag_uses_blank_maps(camera_bag, tmp_path):
    bag, ck = camera_bag
    est = FlowEstimator(ck, "cpu", "fp32", (64, 64), engine="torch")
    summary = replay_bag(bag, tmp_path / "out", ReplayOptions(semantic_topic="none"),
                         estimator=est, progress=False)
    assert summary.pairs_processed == 3
    got = read_mcap(tmp_path / "out")
    for msg, boundary in zip(got["/semarflow/flow"], got["/semarflow/motion_boundary"]):
        k = (stamp(msg) - T0) // 100_000_000
        a, b = textured(k - 1), textured(k)
        flow = np.frombuffer(bytes(msg.data), np.float32).reshape(H, W, 2)
        want = est.estimate(a, b, blank_labels(a.shape), blank_labels(b.shape)).forward
        np.testing.assert_allclose(flow, want, atol=1e-5)
        mask = np.frombuffer(bytes(boundary.data), np.uint8).reshape(H, W) > 0
        np.testing.assert_array_equal(mask, motion_boundaries(flow, None))  # ungated


@pytest.mark.parametrize("command", ["replay", "bag2dataset"])
def test_cli_needs_none_for_a_bag_without_label_maps(camera_bag, tmp_path, command):
    bag, ck = camera_bag
    base = [sys.executable, "-m", "semarflow_ros.cli", command, str(bag),
            str(tmp_path / "out")]
    if command == "replay":
        base += ["--checkpoint", str(ck), "--device", "cpu", "--input-size", "64x64",
                 "--engine", "torch", "--no-progress"]
    refused = subprocess.run(base, capture_output=True, text=True, timeout=300)
    assert refused.returncode == 2, refused.stderr
    assert "semantic topic /camera/semantic not in bag" in refused.stderr
    assert not (tmp_path / "out").exists()
    ok = subprocess.run([*base, "--semantic-topic", "none"], capture_output=True, text=True,
                        timeout=300)
    assert ok.returncode == 0, ok.stderr
    if command == "bag2dataset":
        maps = sorted((tmp_path / "out").rglob("semantic/*.png"))
        assert len(maps) == 4
        for path in maps:
            lab = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
            assert lab.shape == (H, W) and (lab == 255).all()
    else:
        assert len(read_mcap(tmp_path / "out")["/semarflow/flow"]) == 3
