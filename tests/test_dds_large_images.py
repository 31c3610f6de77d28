"""Large images between three processes over real DDS, with the shipped Fast DDS profile.

A camera process publishes 832 x 256 rgb8 frames (640 kB) best effort, `semarflow node`
runs with its default (sensor-data) QoS, and a best-effort consumer subscribes to
`flow` (1.7 MB 32FC2). Stock Fast DDS delivers 0-3 of 11 flows here (docs/node.md); the
shipped profile must deliver at least 90 %. The node keeps its default QoS; only its
engine is pinned to torch (no ONNX/OpenVINO export on a cold cache), so inference never
makes it drop pairs at 3 Hz. The node is started WITHOUT the environment
variable, so the test also checks that `semarflow node` applies the profile itself; the
camera and the consumer get the one `export` line the docs tell users to add.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from node_helpers import make_checkpoint, pick_domain_id, ros_env, start_node, stop

from semarflow_ros import dds_profile

REPO = Path(__file__).resolve().parents[1]
FRAMES, RATE_HZ = 12, 3.0  # 11 flows; 3 Hz leaves the loaded 2-core box time per pair


def test_shipped_profile_delivers_large_best_effort_frames_end_to_end(tmp_path):
    profile = dds_profile.profile_path()
    assert profile is not None and profile.name == "fastdds_large_images.xml"
    domain = pick_domain_id()
    peer_env = dict(ros_env(domain), FASTRTPS_DEFAULT_PROFILES_FILE=str(profile))
    node_env = ros_env(domain)
    node_env.pop(dds_profile.ENV_VAR, None)
    ck = make_checkpoint(tmp_path / "baseline.pt", "baseline")
    ready, result = tmp_path / "ready", tmp_path / "result.json"
    ns = f"/dds_test_{domain}_{os.getpid()}"  # apart from other DDS tests on this host
    env_backup = os.environ.pop(dds_profile.ENV_VAR, None)  # start_node copies os.environ
    try:
        node = start_node(domain, tmp_path / "node.log", [
            "-r", f"__ns:={ns}", "-p", f"checkpoint:={ck}", "-p", "device:=cpu",
            "-p", "input_height:=64", "-p", "input_width:=128", "-p", "engine:=torch"],
            via_cli=True)
    finally:
        if env_backup is not None:
            os.environ[dds_profile.ENV_VAR] = env_backup
    peers = REPO / "tests" / "dds_peers.py"
    consumer = subprocess.Popen(
        [sys.executable, str(peers), "consumer", f"{ns}/flow", str(result), "240", str(ready)],
        env=peer_env, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    try:
        camera = subprocess.run(
            [sys.executable, str(peers), "camera", f"{ns}/image", str(FRAMES), str(RATE_HZ),
             str(ready)], env=peer_env, cwd=REPO, capture_output=True, text=True, timeout=200)
        assert camera.returncode == 0, camera.stdout + camera.stderr
        assert camera.stdout.count("sent") == FRAMES
        consumer.terminate()
        consumer.wait(timeout=30)
        got = json.loads(result.read_text())
    finally:
        for p in (consumer, node):
            stop(p)
    log = (tmp_path / "node.log").read_text()
    flows = set(got["stamps"])
    assert len(flows) >= 0.9 * (FRAMES - 1), (
        f"{len(flows)} of {FRAMES - 1} flows arrived\n{log}")
    assert all(size == 832 * 256 * 8 for size in got["sizes"])  # full 32FC2 frames


def test_use_default_profile_respects_the_users_choice():
    env: dict[str, str] = {}
    path = dds_profile.use_default_profile(env)
    assert path is not None and env[dds_profile.ENV_VAR] == path
    assert Path(path).read_text().count("<segment_size>33554432</segment_size>") == 1
    mine = {dds_profile.ENV_VAR: "/etc/my_profile.xml"}
    assert dds_profile.use_default_profile(mine) == "/etc/my_profile.xml"
    assert mine[dds_profile.ENV_VAR] == "/etc/my_profile.xml"
    opt_out = {dds_profile.ENV_VAR: ""}  # empty = Fast DDS's own defaults
    assert dds_profile.use_default_profile(opt_out) is None
    assert dds_profile.ENV_VAR not in opt_out
    assert dds_profile.export_line() == f"export {dds_profile.ENV_VAR}={path}"


def test_setup_installs_the_profile_next_to_the_parameter_file(monkeypatch):
    import runpy

    import setuptools

    seen: dict = {}
    monkeypatch.setattr(setuptools, "setup", lambda **kw: seen.update(kw))
    monkeypatch.chdir(REPO)
    runpy.run_path(str(REPO / "setup.py"))
    files = dict(seen["data_files"])["share/semarflow_ros/config"]
    assert "config/fastdds_large_images.xml" in files and "config/flow_node.yaml" in files
    launch = (REPO / "launch" / "flow_node.launch.py").read_text()
    assert "fastdds_large_images.xml" in launch and "SetEnvironmentVariable" in launch
