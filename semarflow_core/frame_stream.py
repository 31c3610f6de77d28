"""One frame stream for the node and the bag tools: decoded messages in, frame pairs out.

`FrameStream` runs steps 2 and 3 of `semarflow_core.pipeline` (docs/node.md, "Pairing and
resets") for every caller: the node's callbacks (`semarflow_ros.node_io`) and the bag
tools (`bags.frames.SyncedFrames`, used by `semarflow replay` and `semarflow
bag2dataset`) hand it each decoded image (a `pipeline.Frame`) and label map (a
`pipeline.LabelMap`) and act on the `StreamEvent`s it returns, so "pairs frames exactly
like the node" holds by construction:

- synchronise: `sync.StampSynchronizer` pairs images with label maps within
  `sync_tolerance_s` (`semantic=False`, the node's `semantic_source:=none`: images alone);
  a stamp not newer than the previous one of its topic is dropped (event
  `out_of_order`); one more than `max_frame_gap_s` in the past is a clock jump that
  clears the synchronizer *and* the pair gate;
- join: `pipeline.join` makes the synchronized frame (event `size_mismatch` when the map
  and the image differ in size);
- gate: `pipeline.PairGate` pairs it with the previous frame unless the stamps lie more
  than `max_frame_gap_s` apart, go backwards (the frame after a clock jump reports the
  jump) or the resolution changed.

Each synchronized frame gives one event of kind `frame`: with `pair` set, or `broken`
(why it pairs with nothing), or neither (the first frame).
"""

from __future__ import annotations

from dataclasses import dataclass

from semarflow_core.errors import InputError
from semarflow_core.pipeline import Frame, FramePair, LabelMap, PairGate, join
from semarflow_core.sync import (
    DEFAULT_MAX_FRAME_GAP_S,
    DEFAULT_SYNC_TOLERANCE_S,
    PairBreak,
    StampSynchronizer,
    SyncedPair,
)

FRAME = "frame"  # a synchronized frame (paired, the first, or after a break)
OUT_OF_ORDER = "out_of_order"  # a message whose stamp is not newer than its topic's last
SIZE_MISMATCH = "size_mismatch"  # a synchronized image and map of different sizes


@dataclass(frozen=True)
class StreamSettings:
    """How a stream pairs: the node's parameters `sync_tolerance`, `queue_size` (per
    topic), `max_frame_gap`, and whether label maps come (`semantic_source` topic)."""

    sync_tolerance_s: float = DEFAULT_SYNC_TOLERANCE_S
    queue_size: int = 10
    max_frame_gap_s: float = DEFAULT_MAX_FRAME_GAP_S
    semantic: bool = True


@dataclass(frozen=True)
class StreamEvent:
    """What one message did. Kind `frame`: `frame` is a synchronized frame, `pair` the
    pair it closes (None: no pair, `broken` says why, or neither: the first frame).
    Kinds `out_of_order` and `size_mismatch`: a message was dropped, `topic` and `reason`
    (one line for logs) say which and why."""

    kind: str
    stamp_ns: int
    frame: Frame | None = None
    pair: FramePair | None = None
    broken: PairBreak | None = None
    topic: str = "image"
    reason: str = ""

    @property
    def dropped(self) -> bool:
        """True for a message the stream could not use (not a synchronized frame)."""
        return self.kind != FRAME


class FrameStream:
    """Synchronizer + join + pair gate of one camera (module docstring)."""

    def __init__(self, settings: StreamSettings) -> None:
        self.settings = settings
        self.sync = StampSynchronizer(settings.sync_tolerance_s, settings.queue_size,
                                      require_semantic=settings.semantic,
                                      jump_reset_s=settings.max_frame_gap_s)
        self.gate = PairGate(settings.max_frame_gap_s)
        self.synced = 0  # frames the synchronizer paired (size mismatches included)

    def configure(self, sync_tolerance_s: float, max_frame_gap_s: float) -> None:
        """New tolerance and frame gap from the next message on (buffers kept)."""
        self.sync.configure(sync_tolerance_s, max_frame_gap_s)
        self.gate.configure(max_frame_gap_s)

    def add_image(self, frame: Frame) -> list[StreamEvent]:
        """A decoded camera frame (`labels` None; they come from the label map)."""
        return self._add("image", frame.stamp_ns, frame)

    def add_labels(self, stamp_ns: int, labels: LabelMap) -> list[StreamEvent]:
        """A decoded label map (trainIds) with its header stamp; ignored without
        semantics (`StreamSettings.semantic` False)."""
        return self._add("semantic", stamp_ns, labels)

    def add_without_map(self, frame: Frame) -> list[StreamEvent]:
        """A frame that goes on without a label map (the node's `semantic_fallback:=blank`
        while the map stream is stopped): straight to the pair gate."""
        return self._frames([SyncedPair(frame.stamp_ns, frame, None)])

    def drop_waiting(self) -> None:
        """Forget the buffered images and maps (they will not get their partners); the
        pair gate keeps its previous frame."""
        self.sync.reset()

    def flush(self) -> list[StreamEvent]:
        """End of a recording: pair what is still buffered (`StampSynchronizer.flush`)."""
        return self._frames(self.sync.flush())

    def unmatched_images(self) -> int:
        """Images that found no label map: dropped, plus (with semantics) still waiting."""
        waiting = self.sync.pending("image") if self.settings.semantic else 0
        return self.sync.dropped["image"] + waiting

    def pending(self, topic: str) -> int:
        """Buffered, not yet paired items of `topic` ("image" or "semantic")."""
        return self.sync.pending(topic)

    # ------------------------------------------------------------------ internals
    def _add(self, topic: str, stamp_ns: int, item: object) -> list[StreamEvent]:
        resets = self.sync.resets
        pairs = self.sync.add(topic, stamp_ns, item)
        if self.sync.last_rejected:
            return [StreamEvent(OUT_OF_ORDER, int(stamp_ns), topic=topic,
                                reason=self.sync.last_rejected)]
        if self.sync.resets != resets:  # a clock jump: no pair across it
            jump_s = self.sync.last_jump_ns * 1e-9
            self.gate.reset(PairBreak("backwards", f"time jumped backwards by {jump_s:.3f} s"))
        return self._frames(pairs)

    def _frames(self, pairs: list[SyncedPair]) -> list[StreamEvent]:
        events: list[StreamEvent] = []
        for synced in pairs:
            self.synced += 1
            try:
                frame = join(synced)
            except InputError as exc:
                events.append(StreamEvent(SIZE_MISMATCH, synced.stamp_ns, topic="semantic",
                                          reason=str(exc)))
                continue
            pair, broken = self.gate.push(frame)  # the frame starts the next pair either way
            events.append(StreamEvent(FRAME, frame.stamp_ns, frame, pair, broken,
                                      reason=broken.reason if broken else ""))
        return events
