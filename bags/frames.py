"""The synchronized frames of a bag, decoded and paired by the node's frame stream.

`SyncedFrames` reads the camera (and semantic) topic of an open `BagReader`, used by
`semarflow replay` and `semarflow bag2dataset`: messages are decoded with
`pipeline.decode_image` / `decode_labels` / `train_ids` and handed to a
`semarflow_core.frame_stream.FrameStream`, the object the node's callbacks feed, so a bag
pairs exactly as the node would pair the same stream (sync tolerance, clock jumps, pair
gate). It yields the stream's `frame` events: each synchronized `Frame` (RGB, trainIds)
with the `FramePair` it closes or the break that stopped it. A message that cannot be
used is skipped, counted in `skipped` under a reason that names the problem
(`bags.topics.skip_reason`) and noted in the reader; at the end the stream is flushed
and images left without a semantic map are counted.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

from bags import topics as bag_topics
from bags.errors import BAG_IO_ERRORS
from bags.reader import BagMessage, BagReader
from bags.typesys import header_stamp_ns
from semarflow_core import pipeline
from semarflow_core.errors import InputError
from semarflow_core.frame_stream import OUT_OF_ORDER, FrameStream, StreamEvent, StreamSettings

UNMATCHED = "image without matching semantic map"
SIZE_MISMATCH = "semantic map size differs from image"


@dataclass(frozen=True)
class BagStamp:
    """`Frame.header` of a bag frame: the header's frame_id and the message's bag time."""

    frame_id: str
    log_time_ns: int


class SyncedFrames:
    """Iterate the `frame` events (`StreamEvent`) of `image_topic` (+ `semantic_topic`;
    None: images alone) of an open `reader`, oldest first.

    `other_topics` maps further topics to a kind for skip reasons (e.g. ground truth:
    "ground-truth flow"); their decoded messages go to `on_other(topic, stamp_ns, msg)`,
    which may raise InputError to skip one. `read_all` reads every topic of the bag and
    `on_raw(message)` sees each message read, before it is used (copying a bag).
    `synced` counts the frames the synchronizer paired (including any refused by
    `pipeline.join`); `stream` is the frame stream (`stream.sync`: its counters).
    """

    def __init__(
        self,
        reader: BagReader,
        image_topic: str,
        semantic_topic: str | None,
        skipped: Counter[str],
        *,
        semantic_format: str,
        sync_tolerance_s: float,
        queue_size: int,
        max_frame_gap_s: float,
        other_topics: Mapping[str, str] | None = None,
        on_other: Callable[[str, int, Any], None] | None = None,
        read_all: bool = False,
        on_raw: Callable[[BagMessage], None] | None = None,
        start_ns: int | None = None,
        stop_ns: int | None = None,
    ) -> None:
        self.reader = reader
        self.image_topic = image_topic
        self.semantic_topic = semantic_topic
        self.skipped = skipped
        self.semantic_format = semantic_format
        self.other_topics = dict(other_topics or {})
        self.on_other = on_other
        self.read_all = read_all
        self.on_raw = on_raw
        self.start_ns, self.stop_ns = start_ns, stop_ns
        self.stream = FrameStream(StreamSettings(sync_tolerance_s, queue_size, max_frame_gap_s,
                                                 semantic=semantic_topic is not None))

    @property
    def synced(self) -> int:
        """Frames the synchronizer paired (size mismatches included)."""
        return self.stream.synced

    @property
    def topics(self) -> set[str]:
        """The topics decoded (camera, semantic, `other_topics`)."""
        wanted = {self.image_topic, *self.other_topics}
        return wanted | ({self.semantic_topic} if self.semantic_topic else set())

    def _kind(self, topic: str) -> str:
        if topic == self.image_topic:
            return "image"
        return self.other_topics.get(topic, "semantic map")

    def _add(self, topic: str, stamp: int, msg: Any, log_time_ns: int) -> list[StreamEvent]:
        """Hand a decoded message to the frame stream (or to `on_other`)."""
        if topic in self.other_topics:
            if self.on_other is not None:
                self.on_other(topic, stamp, msg)
            return []
        if topic == self.image_topic:
            frame = pipeline.Frame(stamp, pipeline.decode_image(msg),
                                   header=BagStamp(str(msg.header.frame_id), log_time_ns))
            return self.stream.add_image(frame)
        labels = pipeline.train_ids(pipeline.decode_labels(msg), self.semantic_format)
        return self.stream.add_labels(stamp, pipeline.LabelMap(labels))

    def _frames(self, events: list[StreamEvent], topic: str) -> Iterator[StreamEvent]:
        """The `frame` events; dropped messages counted in `skipped`."""
        for event in events:
            if not event.dropped:
                yield event
            elif event.kind == OUT_OF_ORDER:
                self.skipped[f"out-of-order {topic} stamp"] += 1
            else:
                self.skipped[SIZE_MISMATCH] += 1

    def __iter__(self) -> Iterator[StreamEvent]:
        wanted = self.topics
        for m in self.reader.messages(None if self.read_all else wanted, start_ns=self.start_ns,
                                      stop_ns=self.stop_ns, decode=False):
            if self.on_raw is not None:
                self.on_raw(m)
            if m.topic not in wanted:
                continue
            where = f"{self.reader.path}: topic {m.topic} message {m.index}"
            try:
                msg = self.reader.decode(m.raw, m.msgtype)
                stamp = header_stamp_ns(msg)
            except BAG_IO_ERRORS as exc:
                self.skipped[f"undecodable {m.topic} message"] += 1
                self.reader.note_skip(m.topic, f"{where}: cannot decode: {exc}")
                continue
            try:
                events = self._add(m.topic, stamp, msg, m.log_time_ns)
            except InputError as exc:
                self.skipped[bag_topics.skip_reason(self._kind(m.topic), exc, self.skipped)] += 1
                self.reader.note_skip(m.topic, f"{where}: {exc}")
                continue
            yield from self._frames(events, m.topic)
        yield from self._frames(self.stream.flush(), self.image_topic)  # a map came first
        unmatched = self.stream.unmatched_images()
        if unmatched:
            self.skipped[UNMATCHED] += unmatched
