"""Pair a camera stream with its semantic stream by header stamp (no ROS needed).

`StampSynchronizer` plays the role of message_filters' ApproximateTime policy for two
topics, `"image"` and `"semantic"`. It runs inside `semarflow_core.frame_stream.FrameStream`,
the one frame stream of the live node and the bag tools, so both pair frames identically.

Rules (each stream is expected to be monotonic in its stamps):
- An image and a semantic map with the same stamp are paired immediately.
- Otherwise an image is paired with the nearest semantic map within `tolerance_s`, as
  soon as that choice is certain: a semantic map older than the image is only taken once
  the next semantic map has arrived and is not closer; a newer one is taken at once
  (later maps can only be farther), unless an already buffered later image is closer to it.
- Items that can no longer be matched (too old for every future partner) are dropped and
  counted in `dropped`. Each item is used at most once.
- Each buffer holds at most `queue_size` items; overflow drops the oldest (`overflow`).
- A stamp not newer than the previous one of its stream is dropped (`out_of_order`),
  unless it lies more than `jump_reset_s` in the past: that is a time jump (a restarted
  bag or simulation clock), so both buffers are cleared (`resets`) and it starts afresh.

`pair_break` is the stamp rule deciding whether two consecutive synchronized frames may
form a flow pair (through `semarflow_core.pipeline.PairGate`, in the
`semarflow_core.frame_stream.FrameStream` of the node, `semarflow replay` and `semarflow
bag2dataset`): not when the stamps go backwards (a clock jump: the
flow would be stamped in the past and computed from a frame far away) and not when they
lie more than `max_frame_gap` apart.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

from semarflow_core.errors import InputError

TOPICS = ("image", "semantic")

# Defaults shared by the live node, `semarflow replay` and `semarflow bag2dataset`, so that
# replaying a bag pairs and resets exactly as the node would have on the same stream.
DEFAULT_SYNC_TOLERANCE_S = 0.01
DEFAULT_MAX_FRAME_GAP_S = 0.5


@dataclass(frozen=True)
class PairBreak:
    """Why two consecutive frames do not form a pair: `kind` is "backwards" (a clock
    jump, stamps not increasing) or "gap" (more than max_frame_gap apart); `reason` is
    one line for logs."""

    kind: str
    reason: str

    @property
    def label(self) -> str:
        """A short summary key without numbers (replay's skip counts, bag2dataset's new
        sequences); kind "resolution" comes from `semarflow_core.pipeline.frame_break`."""
        return BREAK_LABELS.get(self.kind, self.kind)


BREAK_LABELS = {"backwards": "clock jumped backwards", "gap": "frame gap > max_frame_gap",
                "resolution": "image size changed"}


def pair_break(prev_stamp_ns: int, cur_stamp_ns: int, max_frame_gap_s: float
               ) -> PairBreak | None:
    """None if the frames at `prev_stamp_ns` and `cur_stamp_ns` may form a flow pair."""
    gap_s = (int(cur_stamp_ns) - int(prev_stamp_ns)) * 1e-9
    if gap_s <= 0:
        return PairBreak("backwards", f"time jumped backwards by {-gap_s:.3f} s")
    if gap_s > max_frame_gap_s:
        return PairBreak("gap", f"gap of {gap_s:.3f} s > max_frame_gap {max_frame_gap_s} s")
    return None


@dataclass(frozen=True)
class SyncedPair:
    """One synchronized frame: the image's stamp, the image item and its semantic item.

    `semantic` is None when the synchronizer runs without a semantic stream.
    """

    stamp_ns: int
    image: Any
    semantic: Any


class StampSynchronizer:
    """Approximate-time pairing of `"image"` and `"semantic"` items by stamp (ns)."""

    def __init__(
        self,
        tolerance_s: float,
        queue_size: int,
        require_semantic: bool = True,
        jump_reset_s: float | None = 1.0,
    ) -> None:
        if int(queue_size) < 1:
            raise InputError(f"sync queue_size must be >= 1, got {queue_size}")
        self.configure(tolerance_s, jump_reset_s)
        self.queue_size = int(queue_size)
        self.require_semantic = bool(require_semantic)
        self._buf: dict[str, deque[tuple[int, Any]]] = {t: deque() for t in TOPICS}
        self._last: dict[str, int | None] = {t: None for t in TOPICS}
        self.pairs = 0
        self.resets = 0
        self.dropped = {t: 0 for t in TOPICS}
        self.overflow = {t: 0 for t in TOPICS}
        self.out_of_order = {t: 0 for t in TOPICS}
        self.last_rejected: str | None = None
        self.last_jump_ns = 0  # how far the stamps went back at the last reset

    # ------------------------------------------------------------------ public API
    def configure(self, tolerance_s: float, jump_reset_s: float | None = 1.0) -> None:
        """Set the pairing tolerance and the clock-jump distance (both s; None = never
        reset); buffered items are kept (the node's parameters change at run time)."""
        if not tolerance_s >= 0.0:
            raise InputError(f"sync tolerance must be >= 0 s, got {tolerance_s}")
        if jump_reset_s is not None and not jump_reset_s >= 0.0:
            raise InputError(f"jump_reset_s must be >= 0 s or None, got {jump_reset_s}")
        self.tolerance_ns = round(tolerance_s * 1e9)
        self.jump_reset_ns = None if jump_reset_s is None else round(jump_reset_s * 1e9)

    def add(self, topic: str, stamp_ns: int, item: Any) -> list[SyncedPair]:
        """Add one item; return the pairs that became certain (oldest first).

        An item rejected as out of order returns [] and sets `last_rejected` to a reason.
        """
        if topic not in TOPICS:
            raise InputError(f"unknown sync topic {topic!r} (expected 'image' or 'semantic')")
        stamp_ns = int(stamp_ns)
        self.last_rejected = None
        if not self.require_semantic:
            if topic == "semantic":
                return []
            if not self._accept_stamp(topic, stamp_ns):
                return []
            self.pairs += 1
            return [SyncedPair(stamp_ns, item, None)]
        if not self._accept_stamp(topic, stamp_ns):
            return []
        buf = self._buf[topic]
        buf.append((stamp_ns, item))
        if len(buf) > self.queue_size:
            buf.popleft()
            self.overflow[topic] += 1
        return self._match()

    def flush(self) -> list[SyncedPair]:
        """End of the stream: pair what is still buffered as if no later message could
        come (an image whose map arrived just before it waits for the next map, which at
        the end of a bag never arrives). Returns those pairs; the buffers keep the rest."""
        if not self.require_semantic:
            return []
        return self._match(final=True)

    def reset(self) -> None:
        """Forget every buffered item and the last stamps (counters are kept)."""
        for t in TOPICS:
            self._buf[t].clear()
            self._last[t] = None

    def pending(self, topic: str) -> int:
        """Number of buffered, not yet paired items of `topic`."""
        return len(self._buf[topic])

    def stats(self) -> dict[str, int]:
        """Counters as a flat dict (for diagnostics and reports)."""
        out = {"pairs": self.pairs, "resets": self.resets}
        for t in TOPICS:
            out[f"dropped_{t}"] = self.dropped[t]
            out[f"overflow_{t}"] = self.overflow[t]
            out[f"out_of_order_{t}"] = self.out_of_order[t]
        return out

    # ------------------------------------------------------------------ internals
    def _accept_stamp(self, topic: str, stamp_ns: int) -> bool:
        last = self._last[topic]
        if last is not None and stamp_ns <= last:
            if self.jump_reset_ns is not None and last - stamp_ns > self.jump_reset_ns:
                self.reset()
                self.resets += 1
                self.last_jump_ns = last - stamp_ns
            else:
                self.out_of_order[topic] += 1
                self.last_rejected = (
                    f"{topic} stamp {stamp_ns} ns is not newer than the previous {last} ns"
                )
                return False
        self._last[topic] = stamp_ns
        return True

    def _match(self, final: bool = False) -> list[SyncedPair]:
        images, sems = self._buf["image"], self._buf["semantic"]
        tol = self.tolerance_ns
        out: list[SyncedPair] = []
        while images and sems:
            ti, img = images[0]
            ts, sem = sems[0]
            if ti == ts:
                out.append(self._pair(ti, img, sem))
            elif ts < ti:
                if ti - ts > tol:  # too old for this image and for every later one
                    sems.popleft()
                    self.dropped["semantic"] += 1
                    continue
                if len(sems) < 2:  # a closer semantic map may still arrive
                    if not final:
                        break
                    out.append(self._pair(ti, img, sem))
                    continue
                if abs(sems[1][0] - ti) < ti - ts:
                    sems.popleft()
                    self.dropped["semantic"] += 1
                    continue
                out.append(self._pair(ti, img, sem))
            else:  # ti < ts: the oldest semantic map is this image's nearest
                if ts - ti > tol or (len(images) > 1 and abs(images[1][0] - ts) < ts - ti):
                    images.popleft()
                    self.dropped["image"] += 1
                    continue
                out.append(self._pair(ti, img, sem))
        return out

    def _pair(self, stamp_ns: int, image: Any, semantic: Any) -> SyncedPair:
        self._buf["image"].popleft()
        self._buf["semantic"].popleft()
        self.pairs += 1
        return SyncedPair(stamp_ns, image, semantic)
