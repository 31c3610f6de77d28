"""flow_node's command line, parameter file and parameter checks: no ROS graph needed."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import yaml

from semarflow_ros import node_params

REPO = Path(__file__).resolve().parents[1]


def test_help_exits_zero_without_starting_a_node():
    code = ("import sys, runpy; sys.argv = ['flow_node', '--help'];"
            "import semarflow_ros.flow_node as m; rc = m.main();"
            "assert 'torch' not in sys.modules, 'help loaded the model';"
            "sys.exit(rc)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("usage: flow_node")
    for spec in node_params.PARAMS:
        assert spec.name in proc.stdout
    cli = subprocess.run([sys.executable, "-m", "semarflow_ros.cli", "node", "--help"],
                         capture_output=True, text=True, timeout=60, cwd=REPO)
    assert cli.returncode == 0 and "--ros-args" in cli.stdout
    stray = subprocess.run([sys.executable, "-m", "semarflow_ros.flow_node", "--bogus"],
                           capture_output=True, text=True, timeout=60, cwd=REPO)
    assert stray.returncode == 2 and "unrecognized arguments" in stray.stderr


def test_yaml_holds_exactly_the_declared_defaults_and_launch_file_compiles():
    import py_compile

    data = yaml.safe_load((REPO / "config" / "flow_node.yaml").read_text())
    params = data["/**"]["ros__parameters"]
    assert params == node_params.DEFAULTS
    py_compile.compile(str(REPO / "launch" / "flow_node.launch.py"), doraise=True)


def test_parameter_checks():
    assert node_params.check_all(node_params.DEFAULTS) == []
    for device in ("auto", "cpu", "cuda", "cuda:1"):
        assert node_params.check("device", device) is None, device
    bad = {"input_width": 100, "device": "tpu", "precision": "int8", "queue_size": 0,
           "boundary_relative": float("nan"), "publish_color": 1, "boundary_classes": ["x"],
           "max_frame_gap": 0.0, "semantic_format": "ade", "engine": "tensorrt",
           "refine": "bilateral"}
    for name, value in bad.items():
        assert node_params.check(name, value), name
