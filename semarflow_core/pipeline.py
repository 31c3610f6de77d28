"""One frame pair in, every output out: the per-pair path of the node, `semarflow replay`
and `semarflow bag2dataset` (no ROS needed).

Every caller runs the same steps, in this order (docs/node.md):
1. decode: `decode_image` (Image or CompressedImage -> RGB), `decode_labels` and
   `train_ids` (label values validated for `semantic_format`; labelIds become trainIds
   here, before pairing, so everything after sees trainIds);
2. synchronise: `semarflow_core.sync.StampSynchronizer` pairs a `Frame` (image) with a
   `LabelMap` (semantic) by stamp; `join` makes the synchronized `Frame` and refuses a
   semantic map whose size differs from the image's;
3. gate: `PairGate.push` pairs each synchronized frame with the previous one unless the
   stamps break (`semarflow_core.sync.pair_break`: a gap or a clock jump) or the
   resolution changed (`frame_break`); the current frame starts the next pair either way.
   Steps 2 and 3 run in one `semarflow_core.frame_stream.FrameStream` per camera, which
   also resets the gate when a clock jump resets the synchronizer;
4. estimate: `process_pair` runs the estimator on the pair and returns `PairOutputs`:
   the flow, and the colour rendering, the semantics-gated motion boundaries and the
   occlusion mask (forward-backward check), each computed when first read, so a caller
   can publish the flow first or derive the rest on another thread.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any

import numpy as np

from semarflow_core import compressed_image, image_msg
from semarflow_core.boundaries import BoundarySettings, motion_boundaries, occlusion_from_fb
from semarflow_core.errors import InputError
from semarflow_core.flow_viz import flow_to_color
from semarflow_core.labels import labelid_to_trainid
from semarflow_core.sync import PairBreak, SyncedPair, pair_break


@dataclass(frozen=True)
class Frame:
    """One camera frame: header stamp, H x W x 3 uint8 RGB, H x W uint8 trainIds (None
    without semantics), the caller's `header` (what it stamps outputs with: an rclpy
    Header in the node, a `bags.frames.BagStamp` in a bag) and `ready_s`, the
    time.perf_counter() when its last message arrived (the node's latency)."""

    stamp_ns: int
    rgb: np.ndarray
    labels: np.ndarray | None = None
    header: Any = None
    ready_s: float = 0.0


@dataclass(frozen=True)
class LabelMap:
    """The semantic item handed to the synchronizer: trainIds and their arrival time."""

    labels: np.ndarray
    ready_s: float = 0.0


@dataclass(frozen=True)
class FramePair:
    """Two consecutive synchronized frames; flow goes from `prev` to `cur`."""

    prev: Frame
    cur: Frame


@dataclass(frozen=True)
class OutputOptions:
    """What `process_pair` derives: boundary settings, and whether to run the backward
    pass for the occlusion mask."""

    boundary: BoundarySettings = field(default_factory=BoundarySettings)
    occlusion: bool = False


# ------------------------------------------------------------------------- 1. decode
def decode_image(msg: Any) -> np.ndarray:
    """Camera Image (rgb8, bgr8, rgba8, bgra8, mono8) or CompressedImage -> RGB uint8."""
    return compressed_image.to_rgb(msg)


def decode_labels(msg: Any) -> np.ndarray:
    """Label-map Image (mono8/mono16) or PNG CompressedImage -> H x W label values."""
    return compressed_image.to_labels(msg)


def train_ids(labels: np.ndarray, semantic_format: str) -> np.ndarray:
    """Validate label values of `semantic_format` (trainid | labelid) and return uint8
    trainIds (labelIds converted). Raises InputError naming the fix for wrong values."""
    image_msg.validate_labels(labels, semantic_format)
    if semantic_format == "labelid":
        labels = labelid_to_trainid(labels)
    return labels.astype(np.uint8, copy=False)


# ------------------------------------------------------------------------- 2. synchronise
def join(pair: SyncedPair) -> Frame:
    """The synchronized frame of a synchronizer pair (a `Frame` and a `LabelMap` or None).

    Raises InputError when the semantic map and the image differ in size."""
    frame: Frame = pair.image
    sem: LabelMap | None = pair.semantic
    if sem is None:
        return frame
    (h, w), (sh, sw) = frame.rgb.shape[:2], sem.labels.shape[:2]
    if (sh, sw) != (h, w):
        raise InputError(f"image {h}x{w} and semantic map {sh}x{sw} (HxW) differ in size")
    return replace(frame, labels=sem.labels, ready_s=max(frame.ready_s, sem.ready_s))


# ------------------------------------------------------------------------- 3. gate
def frame_break(prev: Frame, cur: Frame, max_frame_gap_s: float) -> PairBreak | None:
    """None if `prev` and `cur` may form a flow pair; else why not: the stamps break
    (`pair_break`) or the resolution changed (kind "resolution")."""
    broken = pair_break(prev.stamp_ns, cur.stamp_ns, max_frame_gap_s)
    if broken is None and prev.rgb.shape != cur.rgb.shape:
        (ph, pw), (ch, cw) = prev.rgb.shape[:2], cur.rgb.shape[:2]
        broken = PairBreak("resolution",
                           f"resolution changed from {ph}x{pw} to {ch}x{cw} (HxW)")
    return broken


class PairGate:
    """Turns the stream of synchronized frames into frame pairs (see the module docstring)."""

    def __init__(self, max_frame_gap_s: float) -> None:
        self._prev: Frame | None = None
        self._why: PairBreak | None = None  # reported by the frame after a reset
        self.configure(max_frame_gap_s)

    def configure(self, max_frame_gap_s: float) -> None:
        """Set the largest time (s) between the two frames of a pair (> 0)."""
        if not (np.isfinite(max_frame_gap_s) and max_frame_gap_s > 0):
            raise InputError(f"max_frame_gap must be > 0 s, got {max_frame_gap_s}")
        self.max_frame_gap_s = float(max_frame_gap_s)

    def reset(self, why: PairBreak | None = None) -> None:
        """Forget the previous frame: the next frame pairs with nothing. `why` (a clock
        jump) is the break that frame reports, if there was a previous frame."""
        if self._prev is not None:
            self._why = why
        self._prev = None

    def push(self, cur: Frame) -> tuple[FramePair | None, PairBreak | None]:
        """(pair, None) when `cur` pairs with the previous frame; (None, None) for the
        first frame; (None, why) on a break or after `reset(why)`. `cur` is the previous
        frame from now on."""
        prev, self._prev = self._prev, cur
        if prev is None:
            why, self._why = self._why, None
            return None, why
        broken = frame_break(prev, cur, self.max_frame_gap_s)
        if broken is not None:
            return None, broken
        return FramePair(prev, cur), None


# ------------------------------------------------------------------------- 4. estimate
class PairOutputs:
    """Every output of one pair. `forward` (H x W x 2 float32, prev -> cur, input
    pixels) and `backward` (with occlusion) are computed by `process_pair`; the others
    when first read (on whichever thread reads them)."""

    def __init__(self, pair: FramePair, forward: np.ndarray, backward: np.ndarray | None,
                 boundary: BoundarySettings, model_s: float) -> None:
        self.pair = pair
        self.forward = forward
        self.backward = backward
        self.boundary = boundary
        self.model_s = model_s  # seconds in the estimator

    @cached_property
    def flow_color(self) -> np.ndarray:
        """H x W x 3 uint8 colour-wheel rendering of the flow."""
        return flow_to_color(self.forward)

    @cached_property
    def motion_boundary(self) -> np.ndarray:
        """H x W bool: motion boundaries gated by the previous frame's semantics."""
        b = self.boundary
        return motion_boundaries(self.forward, self.pair.prev.labels, b.threshold,
                                 b.relative, b.semantic_radius, b.classes)

    @cached_property
    def occlusion(self) -> np.ndarray | None:
        """H x W bool: pixels of the previous frame hidden in the current one (None
        without the backward pass)."""
        if self.backward is None:
            return None
        return occlusion_from_fb(self.forward, self.backward)


def process_pair(estimator: Any, pair: FramePair, options: OutputOptions) -> PairOutputs:
    """Estimate the flow of `pair` with `estimator` (a `FlowEstimator`, trainId labels);
    InputError from the estimator (a pair it refuses) reaches the caller."""
    t0 = time.perf_counter()
    res = estimator.estimate(pair.prev.rgb, pair.cur.rgb, pair.prev.labels, pair.cur.labels,
                             backward=options.occlusion)
    model_s = time.perf_counter() - t0
    backward = res.backward if options.occlusion else None
    return PairOutputs(pair, res.forward, backward, options.boundary, model_s)
