"""The perception-graph launch file, run by `semarflow_ros.launch_lite` (no ROS launch here).

camera (`semarflow play` of the image topic) -> segmentation (`semarflow play` of the label
maps) -> `flow_node` in a namespace with a parameter file: the graph must produce flow
from the demo's sample drive (half size), stamped like its camera frames and better than
zero flow against the drive's ground truth, and stop cleanly on SIGINT. The dry run
(`--print`) of both launch files shows the parameters, remappings and Fast DDS profile as
ROS users write them.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from node_helpers import REPO, Harness, flow_of, pick_domain_id, ros_env, stamp_of

from semarflow_ros import node_params
from semarflow_ros.commands.demo import DEMO_GENERATOR, DEMO_SEED
from semarflow_ros.synth_bag import write_synth_bag

GRAPH = REPO / "launch" / "perception_graph.launch.py"
LITE = [sys.executable, "-m", "semarflow_ros.launch_lite"]


def _gt_flows(bag: Path) -> dict[int, np.ndarray]:
    """Header stamp -> ground-truth flow of every frame of the drive."""
    out = {}
    (mcap,) = bag.glob("*.mcap")
    with open(mcap, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, _, _, msg in reader.iter_decoded_messages(topics=["/ground_truth/flow"]):
            out[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = np.frombuffer(
                bytes(msg.data), np.float32).reshape(msg.height, msg.width, 2)
    return out


def test_dry_run_shows_parameters_remappings_and_profile():
    out = subprocess.run([*LITE, str(GRAPH), "bag:=/data/drive", "namespace:=/cam0",
                          "--print"], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert out.returncode == 0, out.stderr
    lines = dict(line.split(": ", 1) for line in out.stdout.strip().splitlines())
    assert set(lines) == {"flow_node", "camera", "segmentation"}
    for cmd in lines.values():
        assert "FASTRTPS_DEFAULT_PROFILES_FILE=" in cmd and "fastdds_large_images.xml" in cmd
    flow = lines["flow_node"]
    assert "-r __ns:=/cam0" in flow and "-r __node:=flow_node" in flow
    assert "-r image:=/camera/image_raw" in flow and "-r semantic:=/camera/semantic" in flow
    assert re.search(r"--params-file \S+config/flow_node\.yaml", flow)
    assert "play /data/drive --topics /camera/image_raw" in lines["camera"]
    assert "play /data/drive --topics /camera/semantic" in lines["segmentation"]
    single = subprocess.run([*LITE, str(REPO / "launch" / "flow_node.launch.py"),
                             "image:=/cam/image_raw", "--print"], capture_output=True,
                            text=True, timeout=60, cwd=REPO)
    assert single.returncode == 0 and "-r image:=/cam/image_raw" in single.stdout
    missing = subprocess.run([*LITE, str(GRAPH), "--print"], capture_output=True, text=True,
                             timeout=60, cwd=REPO)
    assert missing.returncode == 2 and "'bag' is required" in missing.stderr


def test_graph_produces_flow_from_the_sample_drive(tmp_path):
    bag = tmp_path / "drive"
    # the demo's sample drive (`semarflow demo`), at half size to keep the test short
    write_synth_bag(bag, DEMO_SEED, 8, (128, 416), noise=True, force=False, progress=None,
                    generator=DEMO_GENERATOR)
    params = dict(node_params.DEFAULTS, device="cpu", engine="torch", precision="fp32",
                  input_height=128, input_width=384)
    params_file = tmp_path / "params.yaml"
    params_file.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}))
    domain = pick_domain_id()
    h = Harness(domain, ["/graph"])
    log = tmp_path / "graph.log"
    with open(log, "w") as fh:
        proc = subprocess.Popen([*LITE, str(GRAPH), f"bag:={bag}", "namespace:=/graph",
                                 f"params_file:={params_file}", "rate:=0.5"],
                                stdout=fh, stderr=subprocess.STDOUT, cwd=REPO,
                                env=ros_env(domain))
    try:
        got = h.wait(lambda: len(h.received["/graph/flow"]) >= 2, timeout=240)
        assert got, log.read_text()
        gt = _gt_flows(bag)
        for _, msg in list(h.received["/graph/flow"])[:2]:
            flow, want = flow_of(msg), gt[stamp_of(msg)]  # stamped like a camera frame
            valid = np.isfinite(want).all(axis=-1)
            epe = np.linalg.norm(flow - want, axis=-1)[valid].mean()
            zero = np.linalg.norm(want, axis=-1)[valid].mean()
            assert epe < 0.7 * zero, (epe, zero)
        st = h.status("/graph/flow_node", after=time.monotonic(), timeout=15)
        assert st is not None and st[2]["semantic_topic"] == "/camera/semantic"
        assert st[2]["dds_profile"].endswith("fastdds_large_images.xml")
    finally:
        h.close()
        proc.send_signal(signal.SIGINT)
        try:
            rc = proc.wait(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
    text = log.read_text()
    assert rc == 0, text
    pids = [int(p) for p in re.findall(r"started \w+ \(pid (\d+)\)", text)]
    assert len(pids) == 3, text
    for pid in pids:  # every process of the graph has ended
        assert not Path(f"/proc/{pid}").exists() or "zombie" in Path(
            f"/proc/{pid}/status").read_text().lower(), pid
    assert "[flow_node]" in text and "[camera]" in text and "Traceback" not in text
