"""semarflow_core.pipeline: decoding to trainIds, joining, the pair gate and process_pair
(the one per-pair path of the node, replay and bag2dataset)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from semarflow_core.boundaries import BoundarySettings, motion_boundaries, occlusion_from_fb
from semarflow_core.errors import InputError
from semarflow_core.flow_viz import flow_to_color
from semarflow_core.image_msg import mono8_to_fields
from semarflow_core.labels import CAR, LABELID_TO_TRAINID, ROAD
from semarflow_core.pipeline import (
    Frame,
    FramePair,
    LabelMap,
    OutputOptions,
    PairGate,
    decode_labels,
    join,
    process_pair,
    train_ids,
)
from semarflow_core.sync import PairBreak, StampSynchronizer, SyncedPair

S = 1_000_000_000
RNG = np.random.default_rng(0)


def _frame(stamp_ns: int, h: int = 8, w: int = 12, labels: bool = True) -> Frame:
    rgb = RNG.integers(0, 256, (h, w, 3), dtype=np.uint8)
    lab = np.where(RNG.random((h, w)) > 0.5, CAR, ROAD).astype(np.uint8) if labels else None
    return Frame(stamp_ns, rgb, lab, header=f"h{stamp_ns}")


def test_labelids_become_trainids_before_pairing_and_bad_values_name_the_fix():
    label_ids = np.array([[7, 26], [0, 255]], np.uint16)  # road, car, unlabeled, ignore
    msg = SimpleNamespace(**{**mono8_to_fields(label_ids.astype(np.uint8)),
                             "encoding": "mono8"})
    got = train_ids(decode_labels(msg), "labelid")
    assert got.dtype == np.uint8
    np.testing.assert_array_equal(got, LABELID_TO_TRAINID[label_ids])
    np.testing.assert_array_equal(train_ids(np.array([[0, 18]], np.uint16), "trainid"),
                                  [[0, 18]])
    with pytest.raises(InputError, match="labelid"):
        train_ids(np.array([[26]], np.uint8), "trainid")  # labelIds given as trainIds


def test_join_sets_labels_and_arrival_and_refuses_other_sizes():
    img = Frame(5 * S, np.zeros((4, 6, 3), np.uint8), header="h", ready_s=1.0)
    joined = join(SyncedPair(5 * S, img, LabelMap(np.ones((4, 6), np.uint8), ready_s=2.5)))
    assert joined.labels is not None and joined.labels.shape == (4, 6)
    assert (joined.ready_s, joined.header, img.labels) == (2.5, "h", None)
    assert join(SyncedPair(5 * S, img, None)) is img  # no semantic stream
    with pytest.raises(InputError, match=r"image 4x6 and semantic map 2x3 \(HxW\) differ"):
        join(SyncedPair(5 * S, img, LabelMap(np.ones((2, 3), np.uint8))))


def test_gate_pairs_consecutive_frames_and_breaks_on_gap_jump_and_resolution():
    gate = PairGate(0.5)
    a, b = _frame(10 * S), _frame(10 * S + S // 10)
    assert gate.push(a) == (None, None)  # first frame
    pair, broken = gate.push(b)
    assert broken is None and pair == FramePair(a, b)
    _, broken = gate.push(_frame(12 * S))  # 1.9 s later
    assert broken.kind == "gap" and broken.label == "frame gap > max_frame_gap"
    _, broken = gate.push(_frame(11 * S))  # the clock went back
    assert broken.kind == "backwards" and broken.label == "clock jumped backwards"
    _, broken = gate.push(_frame(11 * S + S // 10, h=16))
    assert broken.kind == "resolution" and "from 8x12 to 16x12 (HxW)" in broken.reason
    assert broken.label == "image size changed"
    pair, broken = gate.push(_frame(11 * S + S // 5, h=16))  # the break frame starts a pair
    assert broken is None and pair is not None
    gate.configure(0.05)
    assert gate.push(_frame(11 * S + 3 * S // 10, h=16))[1].kind == "gap"
    gate.reset()
    assert gate.push(_frame(11 * S + 4 * S // 10, h=16)) == (None, None)
    jump = PairBreak("backwards", "time jumped backwards by 9.000 s")
    gate.configure(0.5)
    gate.reset(jump)  # a clock jump: the next frame reports it, the one after pairs
    assert gate.push(_frame(11 * S + 5 * S // 10, h=16)) == (None, jump)
    assert gate.push(_frame(11 * S + 6 * S // 10, h=16))[0] is not None
    fresh = PairGate(0.5)
    fresh.reset(jump)  # nothing before the jump: just a first frame
    assert fresh.push(_frame(S)) == (None, None)
    with pytest.raises(InputError):
        gate.configure(0.0)


class _Estimator:
    """Known flow; records what it was given."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def estimate(self, image1, image2, labels1=None, labels2=None, backward=False):
        self.calls.append((image1, image2, labels1, labels2, backward))
        h, w = image1.shape[:2]
        fw = np.zeros((h, w, 2), np.float32)
        fw[:, w // 2:, 0] = 4.0  # the right half moves: a motion boundary in the middle
        bw = -fw if backward else None
        return SimpleNamespace(forward=fw, backward=bw)


def test_process_pair_returns_every_output_of_the_shared_functions():
    est = _Estimator()
    pair = FramePair(_frame(S), _frame(S + S // 10))
    settings = BoundarySettings(threshold=0.5, semantic_radius=20)
    out = process_pair(est, pair, OutputOptions(settings, occlusion=True))
    (img1, _, _, lab2, backward), = est.calls
    assert img1 is pair.prev.rgb and lab2 is pair.cur.labels and backward is True
    fw = out.forward
    np.testing.assert_array_equal(out.flow_color, flow_to_color(fw))
    want = motion_boundaries(fw, pair.prev.labels, 0.5, settings.relative, 20, settings.classes)
    np.testing.assert_array_equal(out.motion_boundary, want)
    assert out.motion_boundary.any()
    np.testing.assert_array_equal(out.occlusion, occlusion_from_fb(fw, out.backward))
    assert out.model_s >= 0.0
    plain = process_pair(est, pair, OutputOptions())
    assert est.calls[-1][4] is False and plain.backward is None and plain.occlusion is None


def test_synchronizer_reconfigured_through_its_method():
    sync = StampSynchronizer(0.0, 5, jump_reset_s=1.0)
    assert sync.add("image", 10 * S, "i") == []
    sync.configure(0.2, jump_reset_s=None)
    assert sync.pending("image") == 1  # buffered items are kept
    assert [p.semantic for p in sync.add("semantic", 10 * S + S // 10, "s")] == ["s"]
    sync.add("image", 20 * S, "late")
    sync.add("image", 5 * S, "back")  # no jump reset any more: out of order
    assert sync.resets == 0 and sync.out_of_order["image"] == 1
    with pytest.raises(InputError):
        sync.configure(-1.0)
