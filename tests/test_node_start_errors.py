"""Bad command lines of `flow_node`, `semarflow node` and `flow_lifecycle_node` end in one
line `PROG: error: ...` and exit 2, never a ValueError/RCLError traceback (docs/node.md)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from node_helpers import pick_domain_id, ros_env

REPO = Path(__file__).resolve().parents[1]
CASES = {  # name -> (ROS arguments, text the error line must contain)
    "empty boundary_classes": (["-p", "boundary_classes:=[]"], "boundary_classes"),
    "missing params file": (["--params-file", "/nonexistent.yaml"], "/nonexistent.yaml"),
    "malformed params file": (["--params-file", "{bad}"], "params file"),
    "trailing -p": (["-p"], "trailing -p"),
    "trailing --params-file": (["--params-file"], "trailing --params-file"),
    "bad remap": (["-r", "image:=/bad topic name!"], "remap rule"),
    "unknown ROS option": (["--no-such-ros-option"], "--no-such-ros-option"),
    "wrong type": (["-p", "input_height:=tall"], "input_height"),
    "bad semantic_source": (["-p", "semantic_source:=segmenter"], "semantic_source"),
}
PROGRAMS = {
    "flow_node": ["-m", "semarflow_ros.flow_node"],
    "semarflow node": ["-m", "semarflow_ros.cli", "node"],
    "flow_lifecycle_node": ["-m", "semarflow_ros.flow_lifecycle_node"],
    "semarflow node --lifecycle": ["-m", "semarflow_ros.cli", "node", "--lifecycle"],
}
# every case through flow_node; the other entry points share its start-up code, so a few
# of each kind (the lifecycle node checks values such as semantic_source at configure)
RUNS = [("flow_node", c) for c in CASES] + [
    ("semarflow node", c) for c in ("empty boundary_classes", "trailing -p", "bad remap")] + [
    ("flow_lifecycle_node", c) for c in ("empty boundary_classes", "malformed params file",
                                         "trailing -p", "wrong type")] + [
    ("semarflow node --lifecycle", c) for c in ("empty boundary_classes", "bad remap")]


@pytest.mark.parametrize(("program", "case"), RUNS)
def test_bad_start_is_one_line_and_exit_2(tmp_path, program, case):
    args, text = CASES[case]
    (tmp_path / "bad.yaml").write_text("flow_node:\n  ros__parameters: [a\n  : ]]\n")
    args = [a.replace("{bad}", str(tmp_path / "bad.yaml")) for a in args]
    proc = subprocess.run(
        [sys.executable, *PROGRAMS[program], "--ros-args", "-p", "device:=cpu", *args],
        capture_output=True, text=True, timeout=120, cwd=REPO,
        env=ros_env(pick_domain_id()))
    prog = "flow_lifecycle_node" if "lifecycle" in program else "flow_node"
    assert proc.returncode == 2, f"rc {proc.returncode}\n{proc.stdout}{proc.stderr}"
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"{prog}: error:") and text in lines[0], proc.stderr
