"""Read rosbag2 bags (MCAP or sqlite3), bare .mcap files and ROS 1 bags with `rosbags`.

No ROS installation is needed. `BagReader(path)` is a context manager with `topics`,
`counts`, `image_topics()`, `copy_spec(topic)` and `messages(...)`, which yields
`BagMessage(topic, msgtype, log_time_ns, index, raw, msg)`. Messages that cannot be
decoded are either fatal (`on_error="raise"`) or skipped and counted in `reader.skipped`
(`on_error="skip"`). Every failure is a `BagError` with one line naming the file (and
topic / message index). Writing: `bags.writer`.
"""

from __future__ import annotations

import contextlib
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

from bags.convert import ToCdr, ros1_to_ros2
from bags.errors import BAG_IO_ERRORS, BagError, one_line
from bags.typesys import IMAGE_TYPE, jazzy_typestore

OnError = Literal["raise", "skip"]


@dataclass(frozen=True)
class BagMessage:
    """One message of a bag.

    `index` counts messages of the same topic from 0 in bag order (the number used in
    error messages); `msg` is the decoded message, or None when read with decode=False.
    """

    topic: str
    msgtype: str
    log_time_ns: int
    index: int
    raw: bytes
    msg: Any | None


@dataclass(frozen=True)
class CopySpec:
    """What a writer needs to copy one topic of a bag (see `BagReader.copy_spec`)."""

    msgtype: str
    msgdef: str
    digest: str
    qos: list[Any]
    to_cdr: ToCdr | None  # raw bytes -> CDR bytes (ROS 1 sources)


def _resolve_bag_path(path: str | Path) -> Path:
    """Accept a rosbag2 directory, its .mcap/.db3 file, a bare .mcap file, a ROS 1 .bag."""
    p = Path(path)
    if not p.exists():
        raise BagError(f"{p}: no such bag (file or directory not found)")
    if p.is_file():
        if p.suffix in (".mcap", ".db3") and (p.parent / "metadata.yaml").exists():
            return p.parent
        if p.suffix in (".bag", ".mcap"):  # ROS 1, or MCAP without metadata.yaml (docs/bags.md)
            return p
        raise BagError(
            f"{p}: not a bag (expected a rosbag2 directory with metadata.yaml, "
            "an .mcap file or a ROS 1 .bag file)"
        )
    if not (p / "metadata.yaml").exists():
        raise BagError(f"{p}: not a rosbag2 bag (directory has no metadata.yaml)")
    return p


class BagReader:
    """Read a rosbag2 (MCAP/sqlite3) or ROS 1 bag; use as a context manager."""

    def __init__(self, path: str | Path) -> None:
        self.path = _resolve_bag_path(path)
        self.skipped: Counter[str] = Counter()
        self.first_errors: list[str] = []
        self._reader: Any = None

    # -- open / close -------------------------------------------------------------
    def __enter__(self) -> BagReader:
        from rosbags.highlevel import AnyReader

        try:
            reader = AnyReader([self.path], default_typestore=jazzy_typestore())
            reader.open()
        except BagError:
            raise
        except BAG_IO_ERRORS as exc:
            raise BagError(
                f"{self.path}: cannot open bag (truncated, corrupt or unsupported): "
                f"{one_line(exc)}"
            ) from exc
        self._reader = reader
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._reader is not None:
            with contextlib.suppress(Exception):
                self._reader.close()
            self._reader = None

    @property
    def _r(self) -> Any:
        if self._reader is None:
            raise BagError(f"{self.path}: bag reader is not open (use `with BagReader(...)`)")
        return self._reader

    # -- metadata -----------------------------------------------------------------
    @property
    def storage(self) -> str:
        """'mcap', 'sqlite3' or 'rosbag1'."""
        if self.path.is_file():
            return "rosbag1" if self.path.suffix == ".bag" else "mcap"
        names = [p.name for p in self.path.iterdir()]
        if any(".mcap" in n for n in names):
            return "mcap"
        return "sqlite3" if any(".db3" in n for n in names) else "unknown"

    @property
    def is_ros1(self) -> bool:
        return not self._r.is2

    @property
    def topics(self) -> dict[str, str]:
        """topic -> message type (sorted by topic)."""
        return {c.topic: c.msgtype for c in sorted(self._r.connections, key=lambda c: c.topic)}

    @property
    def counts(self) -> dict[str, int]:
        """topic -> number of messages (from the bag's index)."""
        out: Counter[str] = Counter()
        for c in self._r.connections:
            out[c.topic] += int(c.msgcount)
        return dict(out)

    @property
    def message_count(self) -> int:
        return int(self._r.message_count)

    @property
    def start_ns(self) -> int:
        return int(self._r.start_time)

    @property
    def end_ns(self) -> int:
        return int(self._r.end_time)

    def image_topics(self) -> list[str]:
        """Topics of type sensor_msgs/msg/Image (for error messages and defaults)."""
        return [t for t, ty in self.topics.items() if ty == IMAGE_TYPE]

    def require_topic(self, topic: str, msgtype: str | None = IMAGE_TYPE) -> None:
        """Raise BagError (listing the bag's image topics) unless `topic` is in the bag."""
        topics = self.topics
        if topic not in topics:
            images = ", ".join(self.image_topics()) or "none"
            raise BagError(
                f"{self.path}: topic {topic} not in bag (image topics in this bag: {images})"
            )
        if msgtype is not None and topics[topic] != msgtype:
            raise BagError(
                f"{self.path}: topic {topic} has type {topics[topic]}, expected {msgtype}"
            )

    def copy_spec(self, topic: str) -> CopySpec:
        """How to copy `topic` into a rosbag2 bag unchanged: its type, ROS 2 message
        definition and hash, QoS, and a converter of raw data to CDR (ROS 1 bags,
        `bags.convert`)."""
        for c in self._r.connections:
            if c.topic != topic:
                continue
            ts = self._r.typestore
            qos = list(getattr(c.ext, "offered_qos_profiles", None) or ())
            try:
                if not self._r.is2:
                    msgdef, digest, to_cdr = ros1_to_ros2(ts, c.msgtype)
                    return CopySpec(c.msgtype, msgdef, digest, qos, to_cdr)
                if c.msgdef.data and c.digest:
                    return CopySpec(c.msgtype, c.msgdef.data, c.digest, qos, None)
                msgdef, _ = ts.generate_msgdef(c.msgtype, ros_version=2)
                return CopySpec(c.msgtype, msgdef, ts.hash_rihs01(c.msgtype), qos, None)
            except BAG_IO_ERRORS as exc:
                raise BagError(
                    f"{self.path}: topic {topic}: cannot copy type {c.msgtype}: {one_line(exc)}"
                ) from exc
        raise BagError(f"{self.path}: topic {topic} not in bag")

    # -- messages -----------------------------------------------------------------
    def decode(self, raw: bytes, msgtype: str) -> Any:
        """Decode one serialized message (CDR, or ROS 1 for ROS 1 bags)."""
        return self._r.deserialize(raw, msgtype)

    def messages(
        self,
        topics: Iterable[str] | None = None,
        *,
        start_ns: int | None = None,
        stop_ns: int | None = None,
        decode: bool = True,
        on_error: OnError = "raise",
    ) -> Iterator[BagMessage]:
        """Messages in log-time order, optionally only of `topics` and in [start, stop).

        A message that fails to decode raises BagError (`on_error="raise"`) or is
        skipped and counted in `self.skipped[topic]` (`on_error="skip"`). A bag whose
        storage breaks off (truncated, corrupt chunk) always raises BagError.
        """
        r = self._r
        wanted = set(topics) if topics is not None else None
        conns = [c for c in r.connections if wanted is None or c.topic in wanted]
        if wanted is not None and not conns:
            return
        index: Counter[str] = Counter()
        it = r.messages(connections=conns, start=start_ns, stop=stop_ns)
        last = "the first message"
        while True:
            try:
                conn, log_time, raw = next(it)
            except StopIteration:
                return
            except BAG_IO_ERRORS as exc:
                raise BagError(
                    f"{self.path}: bag is truncated or corrupt (after {last}): {one_line(exc)}"
                ) from exc
            topic = conn.topic
            i = index[topic]
            index[topic] += 1
            last = f"message {i} of {topic}"
            msg = None
            if decode:
                try:
                    msg = r.deserialize(raw, conn.msgtype)
                except BAG_IO_ERRORS as exc:
                    line = (
                        f"{self.path}: topic {topic} message {i}: cannot decode "
                        f"{conn.msgtype}: {one_line(exc)}"
                    )
                    if on_error == "raise":
                        raise BagError(line) from exc
                    self.note_skip(topic, line)
                    continue
            yield BagMessage(topic, conn.msgtype, int(log_time), i, bytes(raw), msg)

    def note_skip(self, topic: str, line: str) -> None:
        """Count a skipped message of `topic` and remember the first few reasons."""
        self.skipped[topic] += 1
        if len(self.first_errors) < 5:
            self.first_errors.append(line)
