"""End-to-end: `semarflow demo` on a shortened sample bag (the code path of `make demo`)."""

import subprocess
import sys

import cv2
import numpy as np
from mcap.reader import make_reader

from semarflow_core.checkpoint import save_checkpoint
from semarflow_core.model import ModelConfig, build_model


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
    assert "EPE" in proc.stdout and "Fl" in proc.stdout and "pairs/s" in proc.stdout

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

    png = cv2.imread(str(out / "demo_preview.png"))
    assert png is not None and png.shape[1] == 5 * 416  # five half-size tiles per row
    assert png.std() > 10  # not a blank image
    gif = (out / "demo_preview.gif").read_bytes()
    assert gif[:6] in (b"GIF89a", b"GIF87a")

    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert "rendering the sample bag" not in again.stdout  # the sample bag is reused
    assert np.array_equal(cv2.imread(str(out / "demo_preview.png")), png)  # deterministic
