"""`flow_lifecycle_node` driven through the real lifecycle_msgs services over DDS.

The node runs as a subprocess; this process (the harness) calls
`/managed/flow_node/change_state` and `get_state` as a lifecycle manager would:
a configure that fails (unloadable checkpoint) goes through ErrorProcessing back to
unconfigured; after the checkpoint is set, configure -> activate -> deactivate ->
activate -> deactivate -> cleanup, with topics and flow only while active.
"""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from node_helpers import (
    REPO,
    Harness,
    flow_of,
    make_checkpoint,
    make_msg,
    pick_domain_id,
    ros_env,
    scene,
    stop,
)
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter

from semarflow_core.estimator import FlowEstimator
from semarflow_core.image_msg import mono8_to_fields, rgb_to_fields

NS, NODE = "/managed", "/managed/flow_node"
NET = ["-p", "device:=cpu", "-p", "input_height:=64", "-p", "input_width:=128",
       "-p", "engine:=torch", "-p", "precision:=fp32"]


def call(h: Harness, srv_type, name: str, request, timeout: float = 120.0):
    client = h.node.create_client(srv_type, name)
    try:
        assert client.wait_for_service(timeout_sec=60), f"no service {name}"
        future = client.call_async(request)
        deadline = time.monotonic() + timeout
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.02)
        assert future.done(), f"{name}: no answer in {timeout} s"
        return future.result()
    finally:
        h.node.destroy_client(client)


def transition(h: Harness, tid: int) -> bool:
    req = ChangeState.Request()
    req.transition.id = tid
    return call(h, ChangeState, f"{NODE}/change_state", req).success


def state(h: Harness) -> str:
    return call(h, GetState, f"{NODE}/get_state", GetState.Request()).current_state.label


def set_param(h: Harness, name: str, value) -> tuple[bool, str]:
    req = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    res = call(h, SetParameters, f"{NODE}/set_parameters", req).results[0]
    return res.successful, res.reason


class Frames:
    """Consecutive scene frames with increasing stamps, published by the harness."""

    def __init__(self, h: Harness) -> None:
        self.h, self.k, self.t = h, 0, 30_000_000_000
        self.sent: dict[int, tuple] = {}

    def send(self) -> int:
        self.t += 100_000_000
        rgb, lab = scene(self.k % 3)
        self.k += 1
        self.h.publish(f"{NS}/semantic", make_msg(mono8_to_fields(lab), self.t))
        self.h.publish(f"{NS}/image", make_msg(rgb_to_fields(rgb), self.t))
        self.sent[self.t] = (rgb, lab)
        return self.t


def flows_while_active(h: Harness, frames: Frames, est, log) -> None:
    """Topics exist and consecutive frames give the estimator's flow."""
    assert h.wait_connected([f"{NS}/image", f"{NS}/semantic"], f"{NS}/flow", timeout=30), (
        log.read_text())
    stamps = [frames.send() for _ in range(2)]
    msg = h.output(f"{NS}/flow", stamps[1], timeout=60)
    assert msg is not None, log.read_text()
    (a, la), (b, lb) = frames.sent[stamps[0]], frames.sent[stamps[1]]
    np.testing.assert_allclose(flow_of(msg), est.estimate(a, b, la, lb).forward, atol=1e-4,
                               rtol=1e-4)


def no_flow_while_inactive(h: Harness, frames: Frames) -> None:
    """No subscription of the inputs, no flow publisher, no flow for sent frames."""
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and (h.pub(f"{NS}/image").get_subscription_count()
                                           or h.node.count_publishers(f"{NS}/flow")):
        time.sleep(0.1)
    assert h.pub(f"{NS}/image").get_subscription_count() == 0
    assert h.node.count_publishers(f"{NS}/flow") == 0
    before = len(h.stamps(f"{NS}/flow"))
    for _ in range(3):
        frames.send()
        time.sleep(0.1)
    time.sleep(1.0)
    assert len(h.stamps(f"{NS}/flow")) == before


def test_lifecycle_transitions_with_flow_only_while_active(tmp_path):
    domain = pick_domain_id()
    ck = make_checkpoint(tmp_path / "final.pt", "final")
    log = tmp_path / "node.log"
    with open(log, "w") as fh:
        proc = subprocess.Popen(
            [sys.executable, "-m", "semarflow_ros.flow_lifecycle_node", "--ros-args",
             "-r", f"__ns:={NS}", "-p", "checkpoint:=/nonexistent/model.pt", *NET],
            stdout=fh, stderr=subprocess.STDOUT, cwd=REPO, env=ros_env(domain))
    h = Harness(domain, [NS])
    try:
        assert state(h) == "unconfigured"
        assert h.node.count_publishers(f"{NS}/flow") == 0
        # a configure that fails: ErrorProcessing, then back to unconfigured, with the reason
        assert transition(h, Transition.TRANSITION_CONFIGURE) is False
        assert state(h) == "unconfigured"
        text = log.read_text()
        assert "configure failed: cannot load the model" in text and "error processing" in text
        # start-time parameters may be set while unconfigured (and are validated)
        assert set_param(h, "input_height", 100)[0] is False
        assert set_param(h, "checkpoint", str(ck)) == (True, "")
        assert transition(h, Transition.TRANSITION_CONFIGURE) is True
        assert state(h) == "inactive"
        assert h.node.count_publishers(f"{NS}/flow") == 0  # no topics before activate
        ok, reason = set_param(h, "checkpoint", "/other.pt")  # loaded: refused now
        assert not ok and "configure" in reason

        frames = Frames(h)
        est = FlowEstimator(ck, "cpu", "fp32", (64, 128), engine="torch", threads=1)
        no_flow_while_inactive(h, frames)
        assert transition(h, Transition.TRANSITION_ACTIVATE) is True
        assert state(h) == "active"
        flows_while_active(h, frames, est, log)
        st = h.status(NODE, after=time.monotonic(), timeout=10)
        assert st is not None and st[2]["uses_semantics"] == "true"

        assert transition(h, Transition.TRANSITION_DEACTIVATE) is True
        assert state(h) == "inactive"
        no_flow_while_inactive(h, frames)
        assert transition(h, Transition.TRANSITION_ACTIVATE) is True  # the model was kept
        flows_while_active(h, frames, est, log)
        assert log.read_text().count(": configured:") == 1  # loaded once

        assert transition(h, Transition.TRANSITION_DEACTIVATE) is True
        assert transition(h, Transition.TRANSITION_CLEANUP) is True
        assert state(h) == "unconfigured"
        assert "model released" in log.read_text()
        assert set_param(h, "input_height", 128)[0] is True  # settable again
        assert proc.poll() is None
    finally:
        h.close()
        stop(proc)
    assert proc.returncode == 0, log.read_text()
    assert "Traceback" not in log.read_text()
