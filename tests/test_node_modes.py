"""Camera-only operation and the semantic fallback of `flow_node`, over real DDS.

Two node subprocesses with a random-init semantic (SemARFlow) checkpoint on one isolated
domain: `/camonly` with `semantic_source:=none` (subscribes `image` alone, blank label
maps, ungated boundaries) and `/bridge` with `semantic_fallback:=blank` (label maps from
`semantic`; when they stop for `semantic_timeout` while images arrive, flow goes on with
blank maps until they come back). The published flow must equal FlowEstimator's for the
same frames and maps, computed here.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from node_helpers import (
    Harness,
    flow_of,
    make_checkpoint,
    make_msg,
    pick_domain_id,
    scene,
    start_node,
    stop,
)

from semarflow_core.boundaries import motion_boundaries
from semarflow_core.estimator import FlowEstimator
from semarflow_core.image_msg import image_to_labels, mono8_to_fields, rgb_to_fields

NET = ["-p", "device:=cpu", "-p", "input_height:=64", "-p", "input_width:=128",
       "-p", "engine:=torch", "-p", "precision:=fp32"]


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("modes")
    domain = pick_domain_id()
    ck = make_checkpoint(tmp / "final.pt", "final")
    camonly = start_node(domain, tmp / "camonly.log", [
        "-r", "__ns:=/camonly", "-p", f"checkpoint:={ck}", *NET,
        "-p", "semantic_source:=none"])
    bridge = start_node(domain, tmp / "bridge.log", [
        "-r", "__ns:=/bridge", "-p", f"checkpoint:={ck}", *NET,
        "-p", "semantic_fallback:=blank", "-p", "semantic_timeout:=1.0"])
    h = Harness(domain, ["/camonly", "/bridge"])
    est = FlowEstimator(ck, "cpu", "fp32", (64, 128), engine="torch", threads=1)
    try:
        ok = h.wait_connected(["/camonly/image"], "/camonly/flow", timeout=90) and (
            h.wait_connected(["/bridge/image", "/bridge/semantic"], "/bridge/flow", 90))
        assert ok, (tmp / "camonly.log").read_text() + (tmp / "bridge.log").read_text()
        yield dict(h=h, est=est, tmp=tmp, procs=(camonly, bridge))
    finally:
        h.close()
        for p in (camonly, bridge):
            stop(p)


def blank(shape) -> np.ndarray:
    return np.full(shape[:2], 255, np.uint8)


def send(h: Harness, ns: str, k: int, stamp: int, labels: bool) -> tuple:
    rgb, lab = scene(k)
    if labels:
        h.publish(f"{ns}/semantic", make_msg(mono8_to_fields(lab), stamp))
    h.publish(f"{ns}/image", make_msg(rgb_to_fields(rgb), stamp))
    return rgb, lab


def test_camera_only_publishes_flow_from_images_alone(env):
    h, est = env["h"], env["est"]
    subs = dict(h.node.get_subscriber_names_and_types_by_node("flow_node", "/camonly"))
    assert "/camonly/image" in subs and "/camonly/semantic" not in subs
    t0 = 7_000_000_000
    frames = [send(h, "/camonly", 0, t0, labels=False)]
    for k in (1, 2):  # paced: a pair still waiting when the next is ready would be dropped
        frames.append(send(h, "/camonly", k, t0 + k * 100_000_000, labels=False))
        msg = h.output("/camonly/flow", t0 + k * 100_000_000, timeout=60)
        assert msg is not None, (env["tmp"] / "camonly.log").read_text()
        a, b = frames[k - 1][0], frames[k][0]
        want = est.estimate(a, b, blank(a.shape), blank(b.shape)).forward
        flow = flow_of(msg)
        np.testing.assert_allclose(flow, want, atol=1e-4, rtol=1e-4)
        mb = h.output("/camonly/motion_boundary", t0 + k * 100_000_000)
        np.testing.assert_array_equal(image_to_labels(mb) > 0, motion_boundaries(flow, None))
    st = h.status("/camonly/flow_node", after=time.monotonic(), timeout=10)
    assert st is not None and st[0] == 0, st
    assert st[2]["semantic_source"] == "none" and st[2]["uses_semantics"] == "true"
    assert st[2]["motion_boundary_gating"].startswith("ungated")
    assert "camera only" in st[1]
    log = (env["tmp"] / "camonly.log").read_text()
    assert log.count("semantic_source is none") == 1  # warned once, at start
    assert "+31 %" in log and "docs/results.md" in log  # with the measured cost


def test_stopped_semantic_stream_is_reported_and_bridged_with_blank_maps(env):
    h, est, log = env["h"], env["est"], env["tmp"] / "bridge.log"
    t = 20_000_000_000
    frames = {}
    # no map came since the node started, so its first image would be bridged: a map
    # alone first (the semantic stream is up before the camera frames)
    h.publish("/bridge/semantic", make_msg(mono8_to_fields(scene(0)[1]), t))
    assert h.status("/bridge/flow_node", timeout=30,
                    until=lambda r: int(r[2]["semantics_in"]) >= 1), log.read_text()
    for k in range(2):  # with maps: normal pairs
        t += 100_000_000
        frames[t] = send(h, "/bridge", k, t, labels=True)
    with_maps = t
    assert h.output("/bridge/flow", with_maps, timeout=60) is not None, log.read_text()
    prev = frames[with_maps - 100_000_000]
    want = est.estimate(prev[0], frames[with_maps][0], prev[1], frames[with_maps][1]).forward
    np.testing.assert_allclose(flow_of(h.output("/bridge/flow", with_maps)), want, atol=1e-4)

    # images alone (functional, not timed): until the node reports the stopped stream
    # and flow comes again, bridged with blank maps
    t_start, bridged = time.monotonic(), None
    while bridged is None and time.monotonic() - t_start < 60:
        t += 100_000_000
        frames[t] = send(h, "/bridge", len(frames) % 3, t, labels=False)
        time.sleep(0.1)
        got = [s for s in h.stamps("/bridge/flow") if s > with_maps]
        bridged = got[0] if len(got) >= 2 else None  # two: the pair of two blank frames
    assert bridged is not None, log.read_text()
    bridged = [s for s in h.stamps("/bridge/flow") if s > with_maps][1]
    a, b = frames[bridged - 100_000_000][0], frames[bridged][0]
    want = est.estimate(a, b, blank(a.shape), blank(b.shape)).forward
    flow = flow_of(h.output("/bridge/flow", bridged))
    np.testing.assert_allclose(flow, want, atol=1e-4, rtol=1e-4)
    mb = image_to_labels(h.output("/bridge/motion_boundary", bridged)) > 0
    np.testing.assert_array_equal(mb, motion_boundaries(flow, None))  # ungated
    st = h.status("/bridge/flow_node", after=time.monotonic(), timeout=10,
                  until=lambda r: "semantic stream stopped" in r[1])
    if st is None:  # the next image keeps the stream counted as stopped
        t += 100_000_000
        send(h, "/bridge", 0, t, labels=False)
        st = h.status("/bridge/flow_node", after=time.monotonic() - 1.0, timeout=10,
                      until=lambda r: "semantic stream stopped" in r[1])
    assert st is not None and st[0] == 1, st  # WARN
    assert "blank label maps" in st[1] and int(st[2]["blank_map_frames"]) >= 2
    assert st[2]["motion_boundary_gating"].startswith("ungated (blank")
    text = log.read_text()
    assert "going on with blank label maps" in text and "semantic stream stopped" in text

    # maps again: flow uses them (equal to the estimator with the true maps)
    back = []
    for k in range(3):
        t += 100_000_000
        frames[t] = send(h, "/bridge", k, t, labels=True)
        back.append(t)
        time.sleep(0.1)
    msg = h.output("/bridge/flow", back[-1], timeout=60)
    assert msg is not None, log.read_text()
    prev, cur = frames[back[-2]], frames[back[-1]]
    want = est.estimate(prev[0], cur[0], prev[1], cur[1]).forward
    np.testing.assert_allclose(flow_of(msg), want, atol=1e-4, rtol=1e-4)
    st = h.status("/bridge/flow_node", after=time.monotonic(), timeout=10)
    assert st is not None and st[2]["motion_boundary_gating"] == "semantic", st
    assert "label maps are back" in log.read_text()
    for p in env["procs"]:
        assert p.poll() is None


def test_camera_only_warning_quotes_the_bundled_models_measurement():
    """The start-up warning's figures are docs/results.md's newest blank-map measurement
    of the bundled model (this fails when a new model's row lands there first)."""
    import re
    from pathlib import Path

    from semarflow_ros.node_runtime import BLANK_MAP_COST

    text = (Path(__file__).resolve().parents[1] / "docs" / "results.md").read_text()
    section = text.split("## Semantic input of the bundled model", 1)[1].split("\n## ")[0]
    numbers = re.findall(r"[0-9]+\.[0-9]+|[0-9]+ %", BLANK_MAP_COST)
    assert len(numbers) == 5, BLANK_MAP_COST
    for number in numbers:
        assert number in section, (number, section)
