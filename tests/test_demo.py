"""End-to-end: `semarflow demo` on a shortened sample bag (the code path of `make demo`)."""

import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from semarflow_core import metrics
from semarflow_core.checkpoint import save_checkpoint
from semarflow_core.flow_viz import flow_to_color
from semarflow_core.model import ModelConfig, build_model
from semarflow_ros.demo_preview import (
    BOUNDARY_RGB,
    LEGEND_HEIGHT,
    boundary_overlay,
    flow_scale,
    labeled_tile,
)


def _flows(mcap: Path, topic: str) -> dict[int, np.ndarray]:
    """Header stamp (ns) -> H x W x 2 float32 of every 32FC2 message on `topic`."""
    out = {}
    with open(mcap, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, channel, _, msg in reader.iter_decoded_messages(topics=[topic]):
            assert channel.topic == topic and msg.encoding == "32FC2"
            stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            out[stamp] = np.frombuffer(bytes(msg.data), np.float32).reshape(
                msg.height, msg.width, 2)
    return out


def _expected_accuracy(mcap: Path) -> tuple[float, float]:
    """EPE / Fl of the output bag's flow against its ground truth, computed here."""
    pred, gt = _flows(mcap, "/semarflow/flow"), _flows(mcap, "/ground_truth/flow")
    assert len(pred) == 2 and set(pred) <= set(gt)
    evals = []
    for stamp, flow in pred.items():
        valid = np.isfinite(gt[stamp]).all(axis=-1)
        evals.append(metrics.evaluate_pair(flow, np.where(valid[..., None], gt[stamp], 0.0),
                                           valid))
    summary = metrics.aggregate(evals)
    return summary["EPE_all"], summary["Fl_all"]


def test_demo_writes_bag_previews_and_reports_accuracy(tmp_path):
    ckpt = tmp_path / "m.pt"
    cfg = ModelConfig.final()
    save_checkpoint(ckpt, cfg, build_model(cfg).state_dict(), {})
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "semarflow_ros.cli", "demo", "--out", str(out), "--frames", "3",
           "--checkpoint", str(ckpt), "--input-size", "128x384", "--device", "cpu",
           "--no-progress"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "rendering the sample bag" in proc.stdout
    assert "pairs processed: 2" in proc.stdout
    fps = re.search(r"throughput:\s+([0-9.]+) frame pairs/s on cpu \((\w+) (\w+)\)",
                    proc.stdout)
    assert fps and float(fps.group(1)) > 0, proc.stdout
    assert fps.group(2) in ("torch", "openvino") and fps.group(3) in ("fp32", "bf16")
    acc = re.search(r"accuracy:\s+EPE ([0-9.]+) px, Fl ([0-9.]+) % against the ground truth",
                    proc.stdout)
    assert acc, proc.stdout

    mcaps = list((out / "demo").glob("*.mcap"))
    assert len(mcaps) == 1
    with open(mcaps[0], "rb") as fh:
        summary = make_reader(fh).get_summary()
    counts = {summary.channels[cid].topic: n
              for cid, n in summary.statistics.channel_message_counts.items()}
    assert counts["/semarflow/flow"] == 2
    assert counts["/semarflow/flow_color"] == 2
    assert counts["/semarflow/motion_boundary"] == 2
    assert counts["/camera/image_raw"] == 3  # inputs copied
    assert counts["/ground_truth/flow"] >= 2
    # the printed accuracy is the output bag's flow scored against the bag's ground truth
    epe, fl = _expected_accuracy(mcaps[0])
    assert abs(float(acc.group(1)) - epe) <= 0.006 and abs(float(acc.group(2)) - fl) <= 0.006
    assert epe > 0.01  # a random-init model does not match the ground truth

    png = cv2.imread(str(out / "demo_preview.png"))
    assert png is not None and png.shape[1] == 5 * 416  # five half-size tiles per row
    assert png.shape[0] == 2 * 128 + LEGEND_HEIGHT  # two pairs, then the legend
    assert png.std() > 10  # not a blank image
    # flow is coloured on the drive's scale, printed and stated in the legend
    flows = _flows(mcaps[0], "/semarflow/flow")
    scale = flow_scale(list(flows.values()))
    line = re.search(r"flow colour: full colour at ([0-9.]+) px \(95th percentile", proc.stdout)
    assert line and abs(float(line.group(1)) - scale) < 0.06, proc.stdout
    first = flows[min(flows)]
    want = labeled_tile(flow_to_color(first, max_flow=scale), "flow")
    tile = png[:128, 2 * 416:3 * 416, ::-1]
    np.testing.assert_array_equal(tile[24:], want[24:])  # below the tile's label
    gif = (out / "demo_preview.gif").read_bytes()
    assert gif[:6] in (b"GIF89a", b"GIF87a")

    refused = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert refused.returncode == 2 and "--force" in refused.stderr  # earlier outputs kept
    again = subprocess.run([*cmd, "--force"], capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert "rendering the sample bag" not in again.stdout  # the sample bag is reused
    assert np.array_equal(cv2.imread(str(out / "demo_preview.png")), png)  # deterministic


def test_flow_scale_is_robust_and_boundaries_stay_visible():
    rng = np.random.default_rng(0)
    flows = [rng.normal(0, 4, (40, 60, 2)).astype(np.float32) for _ in range(3)]
    base = flow_scale(flows)
    mags = np.concatenate([np.linalg.norm(f, axis=-1).ravel() for f in flows])
    assert abs(base - np.percentile(mags, 95)) < 1e-4
    flows[0][:2, :2] = 500.0  # a few very fast pixels (a car passing close)
    flows[1][5, 5] = np.nan  # and a non-finite one
    assert abs(flow_scale(flows) - base) < 0.05 * base
    assert flow_scale([np.zeros((4, 4, 2), np.float32)]) == 1.0
    img = np.full((40, 60, 3), 200, np.uint8)
    boundary = np.zeros((40, 60), bool)
    boundary[20, 10:50] = True  # one pixel thin
    small = labeled_tile(boundary_overlay(img, boundary), "")
    # still visible after the half-size resize: a row of nearly boundary-coloured pixels
    row = small[10, 8:22].astype(int)
    assert (np.abs(row - np.array(BOUNDARY_RGB)).max(axis=1) < 60).all(), row
