"""semarflow_core.frame_stream: the one frame stream of the node and the bag tools.

The unit tests drive a `FrameStream` directly. The comparison test feeds one message
sequence (a lost label map, duplicates, a gap, clock jumps backwards large and small, a
map a few ms before its image, a new resolution, a map of the wrong size) to the node's
own input callbacks (a real `FlowNode` in this process, its model replaced by a stub;
no message goes over DDS: the test calls the callbacks the executor would call) and, as
a bag, to `replay_bag` and `convert_bags`: all three must form the same frame pairs.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import rclpy
import rosbag_fixtures as rf
from node_helpers import make_msg, pick_domain_id

from bags.replay import ReplayOptions, replay_bag
from bags.to_dataset import ConvertOptions, convert_bags
from semarflow_core.dataset_layout import SequenceLayout
from semarflow_core.frame_stream import (
    FRAME,
    OUT_OF_ORDER,
    SIZE_MISMATCH,
    FrameStream,
    StreamSettings,
)
from semarflow_core.image_msg import mono8_to_fields, rgb_to_fields
from semarflow_core.pipeline import Frame, LabelMap

MS = 1_000_000
T0 = 1_700_000_000 * 1_000_000_000
CAM, SEM = "/camera/image_raw", "/camera/semantic"


def _frame(stamp_ns: int, h: int = 4, w: int = 6) -> Frame:
    return Frame(stamp_ns, np.zeros((h, w, 3), np.uint8), header=stamp_ns)


def _labels(h: int = 4, w: int = 6) -> LabelMap:
    return LabelMap(np.zeros((h, w), np.uint8))


def _feed(stream: FrameStream, items: list[tuple[str, int]]) -> list[tuple]:
    """(kind, stamp ms, previous stamp ms of the pair or the break's kind) per event."""
    out = []
    for topic, t in items:
        stamp = T0 + t * MS
        events = (stream.add_image(_frame(stamp)) if topic == "image"
                  else stream.add_labels(stamp, _labels()))
        for ev in events:
            if ev.kind != FRAME:
                out.append((ev.kind, (ev.stamp_ns - T0) // MS, ev.topic))
            elif ev.pair is not None:
                out.append(("pair", (ev.stamp_ns - T0) // MS, (ev.pair.prev.stamp_ns - T0) // MS))
            else:
                out.append(("frame", (ev.stamp_ns - T0) // MS, ev.broken and ev.broken.kind))
    return out


def test_a_clock_jump_resets_the_gate_so_no_pair_spans_it():
    """The frames before and after a jump never pair, even when their stamps are close:
    here an image without its map (t=3000 ms) makes the image stamps jump back."""
    s = FrameStream(StreamSettings(0.0, 10, 0.5))
    got = _feed(s, [("semantic", 0), ("image", 0), ("semantic", 100), ("image", 100),
                    ("image", 3000),  # its label map is lost
                    ("image", 200), ("semantic", 200),  # 2.8 s back: a clock jump
                    ("semantic", 300), ("image", 300)])
    assert got == [("frame", 0, None), ("pair", 100, 0), ("frame", 200, "backwards"),
                   ("pair", 300, 200)]
    assert s.sync.resets == 1
    assert s.unmatched_images() == 0  # the lost-map image went with the reset


def test_gap_duplicates_small_jumps_and_sizes():
    s = FrameStream(StreamSettings(0.0, 10, 0.5))
    got = _feed(s, [("semantic", 0), ("image", 0),
                    ("semantic", 0), ("image", 0),  # duplicates
                    ("semantic", 800), ("image", 800),  # a gap > max_frame_gap
                    ("semantic", 700), ("image", 700),  # 0.1 s back: out of order
                    ("semantic", 900), ("image", 900)])
    assert got == [("frame", 0, None), (OUT_OF_ORDER, 0, "semantic"), (OUT_OF_ORDER, 0, "image"),
                   ("frame", 800, "gap"), (OUT_OF_ORDER, 700, "semantic"),
                   (OUT_OF_ORDER, 700, "image"), ("pair", 900, 800)]
    assert s.sync.resets == 0
    assert s.add_labels(T0 + 1000 * MS, _labels(2, 3)) == []  # waits for its image
    (ev,) = s.add_image(_frame(T0 + 1000 * MS))
    assert ev.kind == SIZE_MISMATCH and "differ in size" in ev.reason and ev.dropped
    assert s.synced == 4  # 0, 800, 900 and the refused one


def test_camera_only_bridging_flush_and_reconfigure():
    only = FrameStream(StreamSettings(0.0, 10, 0.5, semantic=False))
    assert only.add_labels(T0, _labels()) == []  # label maps are not used
    assert only.add_image(_frame(T0))[0].broken is None
    (ev,) = only.add_image(_frame(T0 + 100 * MS))
    assert ev.pair is not None and ev.pair.cur.labels is None

    s = FrameStream(StreamSettings(0.01, 10, 0.5))
    s.add_labels(T0, _labels())
    s.add_image(_frame(T0))
    s.add_image(_frame(T0 + 100 * MS))  # waits for its map
    s.drop_waiting()  # the node's semantic fallback gives up on it
    assert s.pending("image") == 0
    (ev,) = s.add_without_map(_frame(T0 + 200 * MS))
    assert ev.pair is not None and ev.pair.prev.stamp_ns == T0  # the gate kept its frame
    s.add_labels(T0 + 297 * MS, _labels())  # 3 ms before its image
    assert s.add_image(_frame(T0 + 300 * MS)) == []  # a closer map may still come
    (ev,) = s.flush()  # end of a recording: no closer map will come
    assert ev.pair is not None and ev.stamp_ns == T0 + 300 * MS
    s.configure(0.01, 0.05)
    s.add_labels(T0 + 400 * MS, _labels())
    (ev,) = s.add_image(_frame(T0 + 400 * MS))
    assert ev.broken is not None and ev.broken.kind == "gap"


# ------------------------------------------------------------ node and bags agree
H, W = 32, 48
# (topic, stamp ms, frame index for the pixels, image size); fed in this order
SEQUENCE: list[tuple[str, int, int, tuple[int, int]]] = []


def _add(t: int, k: int, size=(H, W), image_first: bool = False, sem: bool = True,
         img: bool = True, sem_dt: int = 0, sem_size=None) -> None:
    items = []
    if sem:
        items.append(("semantic", t + sem_dt, k, sem_size or size))
    if img:
        items.insert(len(items) if not image_first else 0, ("image", t, k, size))
    SEQUENCE.extend(items)


_add(0, 0)
_add(100, 1)
_add(200, 2)
_add(300, 3, sem=False)  # a lost label map
_add(400, 4)
_add(400, 4)  # duplicates of both messages
_add(1400, 5)  # a gap of 1 s > max_frame_gap
_add(1500, 6)
_add(3500, 7, sem=False)  # an image without its map, then the clock jumps back 1.9 s
_add(1600, 8, image_first=True)
_add(1700, 9)
_add(-5000, 10)  # a restarted clock: 6.7 s back
_add(-4900, 11)
_add(-5100, 12)  # 0.2 s back: out of order, dropped
_add(-4800, 13)
_add(-4700, 14, sem_dt=-3)  # the map 3 ms before its image
_add(-4600, 15)
_add(-4500, 16, size=(40, 64))  # a new resolution
_add(-4400, 17, size=(40, 64))
_add(-4300, 18, size=(40, 64), sem_size=(H, W))  # a map of the wrong size
_add(-4200, 19, size=(40, 64))
_add(-4100, 20, size=(40, 64))

# the pairs the node's rules give (flow from the first stamp to the second, in ms)
WANT = [(0, 100), (100, 200), (200, 400), (1400, 1500), (1600, 1700), (-5000, -4900),
        (-4900, -4800), (-4800, -4700), (-4700, -4600), (-4500, -4400), (-4400, -4200),
        (-4200, -4100)]


def _arrays(k: int, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    return rf.textured(k, *size), rf.labels(*size)


class _StubEstimator:
    """Stands in for FlowEstimator in the node and in replay: zero flow."""

    uses_semantics = True
    device, precision, engine, refine, threads = "cpu", "fp32", "stub", "none", 1
    input_size = (64, 64)

    def __init__(self, *args, **kwargs) -> None:
        pass

    def describe(self) -> str:
        return "stub"

    def estimate(self, image1, image2, labels1=None, labels2=None, backward=False):
        h, w = image1.shape[:2]
        return SimpleNamespace(forward=np.zeros((h, w, 2), np.float32), backward=None)


def _ms(stamp_ns: int) -> int:
    return (stamp_ns - T0) // MS


def _node_pairs(monkeypatch) -> tuple[list[tuple[int, int]], list[str]]:
    """The pairs the node's callbacks hand to its inference worker, and its resets."""
    import semarflow_core.estimator
    from semarflow_ros.flow_node import FlowNode

    monkeypatch.setattr(semarflow_core.estimator, "FlowEstimator", _StubEstimator)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=pick_domain_id())
    pairs: list[tuple[int, int]] = []
    resets: list[str] = []
    try:
        node = FlowNode(context=ctx)
        try:
            node._submit = lambda pair: pairs.append((_ms(pair.prev.stamp_ns),
                                                      _ms(pair.cur.stamp_ns)))
            log_reset = node._reset
            node._reset = lambda why: (resets.append(why), log_reset(why))
            for topic, t, k, size in SEQUENCE:
                rgb, lab = _arrays(k, size)
                fields = rgb_to_fields(rgb) if topic == "image" else mono8_to_fields(lab)
                msg = make_msg(fields, T0 + t * MS)
                (node._on_image if topic == "image" else node._on_semantic)(msg)
            assert node.stats.bad["out_of_order"] == 4 and node.stats.bad["size_mismatch"] == 1
        finally:
            node.close()
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    return pairs, resets


def _bag(path: Path) -> Path:
    msgs = []
    for i, (topic, t, k, size) in enumerate(SEQUENCE):
        rgb, lab = _arrays(k, size)
        msg = rf.image(T0 + t * MS, rgb, "rgb8") if topic == "image" else rf.image(
            T0 + t * MS, lab, "mono8")
        msgs.append((CAM if topic == "image" else SEM, rf.IMAGE, T0 + i * MS, msg))
    return rf.write_bag(path, msgs)


def test_node_replay_and_bag2dataset_form_the_same_pairs(tmp_path, monkeypatch):
    node_pairs, resets = _node_pairs(monkeypatch)
    assert node_pairs == WANT
    assert len(resets) == 4  # gap, two clock jumps, new resolution: one log line each
    assert sum("backwards" in r for r in resets) == 2

    bag = _bag(tmp_path / "drive")
    replayed: list[tuple[int, int]] = []
    summary = replay_bag(bag, tmp_path / "out", ReplayOptions(sync_queue_size=10),
                         estimator=_StubEstimator(), progress=False,
                         on_pair=lambda r: replayed.append((_ms(r.prev_stamp_ns),
                                                            _ms(r.stamp_ns))))
    assert replayed == node_pairs
    skipped = summary.skipped
    assert skipped["clock jumped backwards"] == 2 and skipped["frame gap > max_frame_gap"] == 1
    assert skipped["image size changed"] == 1 and skipped["first frame (no previous frame)"] == 1
    assert skipped["out-of-order /camera/image_raw stamp"] == 2
    assert skipped["out-of-order /camera/semantic stamp"] == 2

    ds = convert_bags([bag], tmp_path / "ds", ConvertOptions(), progress=False)
    layout = SequenceLayout(tmp_path / "ds")
    trained = []
    for name in layout.sequences():  # training pairs consecutive rows of a sequence
        stamps = [_ms(st) for _, st in layout.read_index(name)]
        trained += list(itertools.pairwise(stamps))
    assert sorted(trained) == sorted(node_pairs)
    assert len(layout.sequences()) == 1 + len(resets) == 1 + len(ds.sequences[0].parts)


@pytest.mark.parametrize("queue_size", [10, 30, 60])
def test_the_deeper_buffers_of_the_bag_tools_pair_the_same(queue_size):
    """The buffer depths of the node (queue_size 10), replay (30) and bag2dataset (60)
    form the same pairs on the comparison sequence."""
    s = FrameStream(StreamSettings(0.01, queue_size, 0.5))
    got = []
    for topic, t, _k, size in SEQUENCE:
        stamp = T0 + t * MS
        events = (s.add_image(_frame(stamp, *size)) if topic == "image"
                  else s.add_labels(stamp, _labels(*size)))
        got += [(_ms(ev.pair.prev.stamp_ns), _ms(ev.pair.cur.stamp_ns))
                for ev in events if ev.pair is not None]
    got += [(_ms(ev.pair.prev.stamp_ns), _ms(ev.pair.cur.stamp_ns))
            for ev in s.flush() if ev.pair is not None]
    assert got == WANT
