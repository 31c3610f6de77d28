"""Integration tests of `flow_node` over real DDS: node subprocesses, isolated domain
(its command line and parameter checks without a graph: test_node_cli.py).

Two nodes run for the whole module on one random ROS_DOMAIN_ID: `/front/flow_node`
(`flow_node`) with a random-init SemARFlow (semantic) checkpoint and the occlusion output
on, `/rear/flow_node` (`semarflow node`) with a no-semantics (baseline) checkpoint and
reliable QoS. A random-init network gives
random flow, so these tests check the plumbing (the published flow equals FlowEstimator's
output for the same frames, computed here) — the boundary geometry is tested with
hand-made flow in test_boundaries.py.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from node_helpers import (
    Clock,
    Harness,
    encode,
    flow_of,
    make_checkpoint,
    make_msg,
    pick_domain_id,
    ros_env,
    scene,
    stamp_of,
    start_node,
)

from semarflow_core.boundaries import motion_boundaries, occlusion_from_fb
from semarflow_core.estimator import FlowEstimator
from semarflow_core.flow_viz import flow_to_color
from semarflow_core.image_msg import image_to_labels, image_to_rgb, mono8_to_fields, rgb_to_fields
from semarflow_ros.diagnostics import FIX_HINT

REPO = Path(__file__).resolve().parents[1]
NET = ["-p", "device:=cpu", "-p", "input_height:=64", "-p", "input_width:=128"]
FRONT_IMAGE, FRONT_SEM = "/cam/image_raw", "/front/semantic"
REAR_IMAGE = "/rear/image"
BAD_STARTS = {  # parameter override -> text the error line must contain
    "input_height:=100": "input_height",
    "semantic_format:=cityscapes": "semantic_format",
    "sync_tolerance:=-1.0": "sync_tolerance",
    "boundary_classes:=[cars]": "boundary_classes",
    "checkpoint:=/nonexistent/model.pt": "cannot load the model",
    "engine:=tensorrt": "engine",
    "input_width:=0": "both be 0",  # height 64 from NET, width 0 = the model's: refused
}


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("node")
    # one model cache for the nodes (inherited) and this process's reference estimators
    mp = pytest.MonkeyPatch()
    mp.setenv("SEMARFLOW_CACHE", str(tmp / "cache"))
    domain = pick_domain_id()
    ck_sem = make_checkpoint(tmp / "final.pt", "final")
    ck_base = make_checkpoint(tmp / "baseline.pt", "baseline")
    front = start_node(domain, tmp / "front.log", [
        "-r", "__ns:=/front", "-r", f"image:={FRONT_IMAGE}", "-p", f"checkpoint:={ck_sem}",
        *NET, "-p", "publish_occlusion:=true", "-p", "no_such_param:=3"])
    rear = start_node(domain, tmp / "rear.log", [
        "-r", "__ns:=/rear", "-p", f"checkpoint:={ck_base}", *NET,
        "-p", "qos_reliability:=reliable", "-p", "engine:=onnxruntime"],  # `semarflow node`
        via_cli=True, env={"SEMARFLOW_CACHE": str(tmp / "onnx-cache")})  # runs the same
    bad = {arg: subprocess.Popen(
        [sys.executable, "-m", "semarflow_ros.flow_node", "--ros-args", "-r", "__ns:=/bad",
         "-p", f"checkpoint:={ck_sem}", *NET, "-p", arg], cwd=REPO, env=ros_env(domain),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for arg in BAD_STARTS}
    harness = Harness(domain, ["/front", "/rear"])
    ok = harness.wait_connected([FRONT_IMAGE, FRONT_SEM], "/front/flow", timeout=90)
    ok = ok and harness.wait_connected([REAR_IMAGE], "/rear/flow", timeout=90)  # ONNX export
    # the front node runs the defaults (engine and precision auto: OpenVINO) on one thread
    # (OMP_NUM_THREADS=1 in ros_env); the rear one ONNX Runtime, compared with torch fp32
    state = dict(harness=harness, front=front, rear=rear, bad=bad, tmp=tmp, clock=Clock(),
                 est_sem=FlowEstimator(ck_sem, "cpu", input_size=(64, 128), threads=1),
                 est_base=FlowEstimator(ck_base, "cpu", "fp32", (64, 128), engine="torch"))
    try:
        assert ok, "nodes did not come up:\n" + (tmp / "front.log").read_text() + (
            tmp / "rear.log").read_text()
        yield state
    finally:
        harness.close()
        for p in (front, rear, *bad.values()):
            if p.poll() is None:
                p.kill()
                p.wait()
        mp.undo()


def log_of(env, which: str = "front") -> str:
    return (env["tmp"] / f"{which}.log").read_text()


def send(h: Harness, rgb, labels, stamp: int, image_topic=FRONT_IMAGE, sem_topic=FRONT_SEM,
         encoding: str = "rgb8", sem_encoding: str = "mono8", frame_id: str = "camera") -> float:
    """Publish one frame (semantic first, as a segmenter would lag behind... or not)."""
    if labels is not None:
        lab = labels.astype(np.uint16) if sem_encoding in ("mono16", "16UC1") else labels
        f = (mono8_to_fields(lab) if lab.dtype == np.uint8 else
             dict(height=lab.shape[0], width=lab.shape[1], is_bigendian=0,
                  step=lab.shape[1] * 2, data=lab.tobytes()))
        f["encoding"] = sem_encoding
        h.publish(sem_topic, make_msg(f, stamp, frame_id))
    return h.publish(image_topic, make_msg(encode(rgb, encoding), stamp, frame_id))


# --------------------------------------------------------------------------- graph
def test_relative_names_remapping_and_namespaces(env):
    assert "ignoring unknown parameters: no_such_param" in log_of(env)
    node = env["harness"].node
    pubs = dict(node.get_publisher_names_and_types_by_node("flow_node", "/front"))
    subs = dict(node.get_subscriber_names_and_types_by_node("flow_node", "/front"))
    for t in ("flow", "flow_color", "motion_boundary", "occlusion"):
        assert pubs[f"/front/{t}"] == ["sensor_msgs/msg/Image"]
    assert pubs["/diagnostics"] == ["diagnostic_msgs/msg/DiagnosticArray"]
    assert subs[FRONT_IMAGE] == ["sensor_msgs/msg/Image"]  # remapped
    assert subs[FRONT_SEM] == ["sensor_msgs/msg/Image"]  # relative -> namespaced
    info = node.get_subscriptions_info_by_topic(FRONT_IMAGE)
    assert [i.qos_profile.reliability.name for i in info] == ["BEST_EFFORT"]  # sensor data
    rear_subs = dict(node.get_subscriber_names_and_types_by_node("flow_node", "/rear"))
    assert REAR_IMAGE in rear_subs and "/rear/semantic" not in rear_subs  # no-semantics model
    info = node.get_subscriptions_info_by_topic(REAR_IMAGE)
    assert [i.qos_profile.reliability.name for i in info] == ["RELIABLE"]


# --------------------------------------------------------------------------- outputs
def test_outputs_equal_the_estimator_for_every_encoding(env):
    h, clock, est = env["harness"], env["clock"], env["est_sem"]
    encodings = ["rgb8", "bgr8", "rgba8", "bgra8", "mono8"]
    sem_encodings = ["mono8", "mono16", "8UC1", "16UC1", "mono8"]
    stamps = [clock.next(10.0)] + [clock.next(0.1) for _ in encodings[1:]]
    frames = [scene(k) for k in range(len(encodings))]
    for k, (enc, senc) in enumerate(zip(encodings, sem_encodings)):
        send(h, *frames[k], stamps[k], encoding=enc, sem_encoding=senc, frame_id=f"cam{k}")
        if k:
            assert h.output("/front/flow", stamps[k]) is not None, log_of(env)
    for k in range(1, len(encodings)):
        outs = {t: h.output(f"/front/{t}", stamps[k]) for t in
                ("flow", "flow_color", "motion_boundary", "occlusion")}
        for t, m in outs.items():
            assert m is not None, t
            assert (m.height, m.width) == (96, 160) and m.header.frame_id == f"cam{k}"
            assert stamp_of(m) == stamps[k]
        assert outs["flow"].encoding == "32FC2" and outs["flow_color"].encoding == "rgb8"
        assert outs["motion_boundary"].encoding == outs["occlusion"].encoding == "mono8"
        prev_rgb, cur_rgb = frames[k - 1][0], frames[k][0]
        if encodings[k - 1] == "mono8":
            prev_rgb = np.repeat(prev_rgb[:, :, :1], 3, axis=2)
        if encodings[k] == "mono8":
            cur_rgb = np.repeat(cur_rgb[:, :, :1], 3, axis=2)
        ref = est.estimate(prev_rgb, cur_rgb, frames[k - 1][1], frames[k][1], backward=True)
        flow = flow_of(outs["flow"])
        np.testing.assert_allclose(flow, ref.forward, atol=1e-4, rtol=1e-4)
        np.testing.assert_array_equal(image_to_rgb(outs["flow_color"]), flow_to_color(flow))
        boundary = image_to_labels(outs["motion_boundary"])
        assert set(np.unique(boundary)) <= {0, 255}
        np.testing.assert_array_equal(boundary > 0, motion_boundaries(flow, frames[k - 1][1]))
        occ = image_to_labels(outs["occlusion"]) > 0
        assert (occ != occlusion_from_fb(ref.forward, ref.backward)).mean() < 0.01
    # diagnostics say what `auto` chose (the reference estimator made the same choice)
    st = h.status("/front/flow_node", after=time.monotonic(), timeout=10)
    assert st is not None and (st[2]["engine"], st[2]["precision"]) == (est.engine,
                                                                         est.precision)
    assert est.engine == "openvino" and st[2]["threads"] == "1"


def test_no_semantics_node_runs_on_images_alone_with_ungated_boundaries(env):
    h, clock, est = env["harness"], env["clock"], env["est_base"]
    t0, t1 = clock.next(10.0), clock.next(0.1)
    (a, _), (b, _) = scene(0), scene(1)
    send(h, a, None, t0, image_topic=REAR_IMAGE)
    send(h, b, None, t1, image_topic=REAR_IMAGE)
    flow_msg = h.output("/rear/flow", t1)
    assert flow_msg is not None, log_of(env, "rear")
    flow = flow_of(flow_msg)
    # the rear node runs ONNX Runtime: equal to torch up to float reassociation
    np.testing.assert_allclose(flow, est.estimate(a, b).forward, atol=1e-3, rtol=1e-3)
    assert len(list((env["tmp"] / "onnx-cache").rglob("*.onnx"))) == 1
    boundary = image_to_labels(h.output("/rear/motion_boundary", t1)) > 0
    np.testing.assert_array_equal(boundary, motion_boundaries(flow, None))
    assert "image only" in log_of(env, "rear")
    st = h.status("/rear/flow_node", after=time.monotonic(), timeout=10)
    assert st is not None and st[2]["uses_semantics"] == "false"
    assert st[2]["engine"] == "onnxruntime"


# --------------------------------------------------------------------------- bad input
def _bad_messages(rgb, lab):
    """name -> (function stamp -> [(topic, msg)], diagnostics counter it increments)."""
    good_img = encode(rgb, "rgb8")
    lab_f = dict(mono8_to_fields(lab), encoding="mono8")

    def img(**change):
        return lambda stamp: [("image", make_msg({**good_img, **change}, stamp))]

    def sem(**change):
        return lambda stamp: [("semantic", make_msg({**lab_f, **change}, stamp))]

    small = lab[::2, ::2].copy()
    out_of_range = lab.copy()
    out_of_range[0, 0] = 42
    def mismatch(stamp):
        return [("semantic", make_msg(mono8_to_fields(small), stamp)), *img()(stamp)]

    return {
        "unknown encoding": (img(encoding="yuv422"), "bad_image"),
        "truncated data": (img(data=good_img["data"][:-7]), "bad_image"),
        "padded data": (img(data=good_img["data"] + b"\0" * 5), "bad_image"),
        "step too small": (img(step=10), "bad_image"),
        "zero-sized image": (img(height=0, width=0, step=0, data=b""), "bad_image"),
        "semantic wrong encoding": (sem(encoding="rgb8"), "bad_semantic"),
        "label values out of range": (sem(data=out_of_range.tobytes()), "bad_labels"),
        "size mismatch": (mismatch, "bad_size_mismatch"),
    }


def test_each_bad_input_is_dropped_and_good_frames_still_flow(env):
    h, clock = env["harness"], env["clock"]
    (a, la), (b, lb) = scene(0), scene(1)
    before = h.status("/front/flow_node", after=time.monotonic(), timeout=10)[2]
    send(h, a, la, clock.next(10.0))
    expected: dict[str, int] = {}
    for name, (msgs, counter) in _bad_messages(a, la).items():
        for topic, msg in msgs(clock.next(0.05)):
            h.publish(FRONT_IMAGE if topic == "image" else FRONT_SEM, msg)
        expected[counter] = expected.get(counter, 0) + 1
        t = clock.next(0.05)
        send(h, b, lb, t)
        assert h.output("/front/flow", t) is not None, (
            f"no flow after {name}:\n{log_of(env)}\n{h.stamps('/front/flow')[-5:]} {t}"
            f"\n{h.status('/front/flow_node', after=time.monotonic(), timeout=10)}")
    # stamps out of order: an older frame after a newer one
    t_late = clock.t - 30_000_000
    send(h, a, la, t_late)
    t = clock.next(0.05)
    send(h, b, lb, t)
    assert h.output("/front/flow", t) is not None
    assert t_late not in h.stamps("/front/flow")
    expected["bad_out_of_order"] = 2  # the image and its semantic map

    st = h.status("/front/flow_node", after=time.monotonic(), timeout=10)
    assert st[0] == 1 and "bad input dropped" in st[1]  # WARN
    for counter, n in expected.items():
        assert int(st[2][counter]) - int(before[counter]) == n, counter
    log = log_of(env)
    for text in ("unsupported encoding 'yuv422'", "truncated", "padded", "zero-sized",
                 "outside the trainid range", "differ in size", "not newer"):
        assert text in log, text


def test_bad_input_warnings_are_throttled(env):
    h, clock = env["harness"], env["clock"]
    rgb, _ = scene(0)
    n_before = log_of(env).count("unsupported encoding 'yuv9'")
    before = int(h.status("/front/flow_node", after=time.monotonic(), timeout=10)[2]["bad_image"])
    for _ in range(30):
        h.publish(FRONT_IMAGE, make_msg({**encode(rgb, "rgb8"), "encoding": "yuv9"},
                                        clock.next(0.01)))
    # best effort, depth 10: a few may be lost in transport; most arrive and are counted
    st = h.status("/front/flow_node", after=time.monotonic(), timeout=60,
                  until=lambda r: int(r[2]["bad_image"]) - before >= 10)
    assert st is not None, "the node did not count the bad images"
    # one warning per WARN_PERIOD_S (2 s): >= 10 messages handled in well under 4 s give
    # <= 2 (one per message without the throttle)
    assert 1 <= log_of(env).count("unsupported encoding 'yuv9'") - n_before <= 3


def test_resets_on_gap_backwards_jump_and_resolution_change(env):
    h, clock = env["harness"], env["clock"]
    (a, la), (b, lb) = scene(0), scene(1)
    before = int(h.status("/front/flow_node", after=time.monotonic(), timeout=10)[2]["resets"])
    n_log = log_of(env).count("frame pair reset")
    t0 = clock.next(10.0)
    send(h, a, la, t0)
    t_gap = clock.next(1.0)  # > max_frame_gap (0.5 s)
    send(h, b, lb, t_gap)
    time.sleep(0.3)
    t = clock.next(0.1)
    send(h, a, la, t)
    assert h.output("/front/flow", t) is not None
    clock.t -= 5_000_000_000  # the clock jumps back 5 s (a restarted bag)
    t_back = clock.next(0.0)
    send(h, b, lb, t_back)
    time.sleep(0.3)
    t = clock.next(0.1)
    send(h, a, la, t)
    assert h.output("/front/flow", t) is not None
    sa, sla = scene(2, h=64, w=96)
    t_res = clock.next(0.1)
    send(h, sa, sla, t_res)
    time.sleep(0.3)
    sb, slb = scene(3, h=64, w=96)
    t = clock.next(0.1)
    send(h, sb, slb, t)
    out = h.output("/front/flow", t)
    assert out is not None and (out.height, out.width) == (64, 96)
    got = h.stamps("/front/flow")
    assert t_gap not in got and t_back not in got and t_res not in got
    st = h.status("/front/flow_node", after=time.monotonic(), timeout=10)
    assert int(st[2]["resets"]) - before >= 3
    log = log_of(env)
    assert log.count("frame pair reset") - n_log >= 3
    assert "max_frame_gap" in log and "backwards" in log and "resolution changed" in log


def test_semantic_stream_stop_warns_and_recovers(env):
    """Functional, not timed: images alone until the node says the semantic stream
    stopped (however long a loaded machine takes), no flow meanwhile, then flow and an OK
    status once semantic maps come again."""
    h, clock = env["harness"], env["clock"]
    a, _ = scene(0)

    def stopped(r):
        return "semantic stream stopped" in r[1]

    t_start = time.monotonic()
    silent, st = [], None
    while st is None and time.monotonic() - t_start < 60:
        silent.append(clock.next(0.1))
        send(h, a, None, silent[-1])
        st = h.status("/front/flow_node", after=t_start, timeout=0.1, until=stopped)
    assert st is not None and st[0] == 1, "no WARN for the stopped semantic stream"
    assert "no flow is published" in st[1]  # semantic_fallback wait (the default)
    assert h.wait(lambda: "semantic stream stopped" in log_of(env), timeout=5)  # warned
    assert not set(silent) & set(h.stamps("/front/flow"))
    resumed = []
    for k in range(3):
        resumed.append(clock.next(0.1))
        send(h, *(scene(k % 2)), resumed[-1])
    assert h.output("/front/flow", resumed[-1], timeout=60) is not None, log_of(env)
    t_ok, st = time.monotonic(), None

    def recovered(r):
        return "semantic stream stopped" not in r[1]

    while st is None and time.monotonic() - t_ok < 60:  # keep frames flowing until it clears
        send(h, *(scene(len(resumed) % 2)), clock.next(0.1))
        resumed.append(clock.t)
        st = h.status("/front/flow_node", after=t_ok, timeout=0.1, until=recovered)
    assert st is not None, "the semantic-stream WARN never cleared"
    # What may remain on a loaded machine is the transport's own WARN (best-effort images
    # lost, or arriving slower than their stamps say): a real condition, not this one.
    others = st[1].replace(f" - {FIX_HINT}", "").split("; ")
    def transport(part: str) -> bool:  # "messages lost in transport (...)", "image: receiving"
        return part.startswith("messages lost in transport") or ": receiving " in part

    assert st[0] == 0 or all(transport(p) for p in others), st


def test_burst_is_dropped_not_queued(env):
    """Frames faster than the node can process: pairs still waiting when a newer one
    arrives are dropped and counted (latest wins), buffers stay bounded, and the node
    serves a paced pair right after the burst. Latency and memory under a burst are
    measured by benchmarks/bench_node.py --burst, not asserted here."""
    h, clock = env["harness"], env["clock"]
    frames = [scene(0), scene(1)]
    msgs = [(make_msg(mono8_to_fields(lab), 0), make_msg(rgb_to_fields(rgb), 0))
            for rgb, lab in frames]
    send(h, *frames[1], clock.next(10.0))
    t = clock.next(0.1)
    send(h, *frames[0], t)
    assert h.output("/front/flow", t, timeout=60) is not None
    st0 = h.status("/front/flow_node", after=time.monotonic(), timeout=10)[2]
    sent = []
    for k in range(200):  # back to back: far faster than one inference per pair
        sem, img = msgs[k % 2]
        sent.append(clock.next(0.001))
        for m in (sem, img):
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(sent[-1], 1_000_000_000)
        h.publish(FRONT_SEM, sem)
        h.publish(FRONT_IMAGE, img)
    t = clock.next(0.1)  # a paced pair after the burst is served
    send(h, *frames[len(sent) % 2], t)
    assert h.output("/front/flow", t, timeout=60) is not None, log_of(env)
    st = h.status("/front/flow_node", after=time.monotonic(), timeout=10,
                  until=lambda r: int(r[2]["pairs"]) > int(st0["pairs"]))
    assert st is not None
    v = st[2]
    assert int(v["dropped_busy"]) > int(st0["dropped_busy"]), "the burst was not dropped"
    out = set(h.stamps("/front/flow")) & set(sent)
    assert len(out) < len(sent) // 2  # most burst pairs dropped, not queued for later
    assert int(v["pending_images"]) <= 10 and int(v["pending_semantics"]) <= 10  # queue_size


# --------------------------------------------------------------------------- parameters
def _set(h: Harness, **values):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    client = h.node.create_client(SetParameters, "/front/flow_node/set_parameters")
    assert client.wait_for_service(timeout_sec=10)
    req = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                            for k, v in values.items()])
    future = client.call_async(req)
    deadline = time.monotonic() + 10
    while not future.done() and time.monotonic() < deadline:
        time.sleep(0.02)
    h.node.destroy_client(client)
    return [r.successful for r in future.result().results]


def test_set_parameters_rejects_invalid_values_and_applies_valid_ones(env):
    h, clock = env["harness"], env["clock"]
    assert _set(h, boundary_threshold=-1.0) == [False]  # below the descriptor range
    assert _set(h, boundary_threshold="big") == [False]  # wrong type
    assert _set(h, semantic_format="ade20k") == [False]
    assert _set(h, boundary_classes=["cars"]) == [False]
    assert _set(h, input_height=128) == [False]  # read-only: needs a restart
    assert _set(h, boundary_threshold=999.0, publish_color=False) == [True, True]
    (a, la), (b, lb) = scene(0), scene(1)
    t0, t1 = clock.next(10.0), clock.next(0.1)
    send(h, a, la, t0)
    send(h, b, lb, t1)
    mb = h.output("/front/motion_boundary", t1)
    assert mb is not None and not image_to_labels(mb).any()  # threshold applied
    time.sleep(0.3)
    assert t1 not in h.stamps("/front/flow_color")  # colour turned off
    assert _set(h, boundary_threshold=1.0, publish_color=True) == [True, True]
    assert _set(h, max_frame_gap=0.05) == [True]  # post-set: the pair gate and the sync
    try:
        t2, t3 = clock.next(10.0), clock.next(0.1)
        send(h, a, la, t2)
        send(h, b, lb, t3)
        assert h.wait(lambda: "gap of 0.100 s > max_frame_gap 0.05 s" in log_of(env),
                      timeout=30), log_of(env)
        assert t3 not in h.stamps("/front/flow")
    finally:
        assert _set(h, max_frame_gap=0.5) == [True]
    assert env["front"].poll() is None


def test_labelid_semantic_format(env):
    from semarflow_core.labels import LABELID_TO_TRAINID

    h, clock, est = env["harness"], env["clock"], env["est_sem"]
    to_labelid = np.full(256, 255, np.uint8)
    for label_id in range(33, -1, -1):  # the smallest labelId of each trainId
        if LABELID_TO_TRAINID[label_id] != 255:
            to_labelid[LABELID_TO_TRAINID[label_id]] = label_id
    (a, la), (b, lb) = scene(0), scene(1)
    assert _set(h, semantic_format="labelid") == [True]
    try:
        t0, t1 = clock.next(10.0), clock.next(0.1)
        send(h, a, to_labelid[la], t0)
        send(h, b, to_labelid[lb], t1)
        msg = h.output("/front/flow", t1)
        assert msg is not None
        ref = est.estimate(a, b, la, lb, backward=True).forward
        np.testing.assert_allclose(flow_of(msg), ref, atol=1e-4, rtol=1e-4)
    finally:
        assert _set(h, semantic_format="trainid") == [True]


def test_invalid_parameters_at_start_exit_nonzero_with_a_clear_message(env):
    for arg, text in BAD_STARTS.items():
        proc = env["bad"][arg]
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 2, f"{arg}: rc {proc.returncode}\n{out}{err}"
        line = err.strip().splitlines()[-1]
        assert line.startswith("flow_node: error:") and text in line, f"{arg}: {err}"
        assert "Traceback" not in err


# --------------------------------------------------------------------------- shutdown
def test_zy_incompatible_qos_publisher_is_counted_and_named(env):
    """A best-effort camera cannot feed the rear node's reliable subscription: the QoS
    event is counted in /diagnostics and logged with the parameter to change."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image

    h = env["harness"]
    pub = h.node.create_publisher(Image, REAR_IMAGE, QoSProfile(
        depth=5, reliability=ReliabilityPolicy.BEST_EFFORT))
    try:
        st = h.status("/rear/flow_node", after=time.monotonic(), timeout=20,
                      until=lambda r: int(r[2]["incompatible_qos"]) >= 1)
        assert st is not None, log_of(env, "rear")
        assert st[0] == 1 and "incompatible QoS" in st[1]
        assert h.wait(lambda: "qos_reliability" in log_of(env, "rear"), timeout=5)
    finally:
        h.node.destroy_publisher(pub)


def test_zz_sigterm_and_sigint_exit_cleanly(env):
    for name, sig in (("front", signal.SIGTERM), ("rear", signal.SIGINT)):
        proc = env[name]
        assert proc.poll() is None, f"{name} node died early:\n{log_of(env, name)}"
        proc.send_signal(sig)
        assert proc.wait(timeout=20) == 0, log_of(env, name)
        assert "Traceback" not in log_of(env, name)
