"""Publish a bag's messages to live ROS 2 topics with the recorded timing.

The serialized (CDR) bytes stored in the bag are published as they are (rclpy's
`publish(bytes)`), so any message type whose Python package is installed plays, without
decoding and re-encoding images. Message i goes out at
`t_start + delay + (log_time_i - log_time_0) / rate` on the monotonic clock. An rclpy
node, so it lives in `semarflow_ros` (bags are read with `bags.reader`); `rclpy` is
imported only when playback starts (`semarflow play`).
"""

from __future__ import annotations

import importlib
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bags.errors import BagError
from bags.reader import BagReader


@dataclass
class PlaySummary:
    """Messages published per topic, loops done and wall time."""

    published: dict[str, int] = field(default_factory=dict)
    loops: int = 0
    elapsed_s: float = 0.0
    max_lag_s: float = 0.0

    def lines(self) -> list[str]:
        total = sum(self.published.values())
        out = [f"published {total} messages in {self.elapsed_s:.2f} s ({self.loops} pass(es)), "
               f"largest lag behind schedule {1000 * self.max_lag_s:.1f} ms"]
        out += [f"  {t}: {n}" for t, n in sorted(self.published.items())]
        return out


def message_class(msgtype: str) -> Any:
    """'sensor_msgs/msg/Image' -> the rclpy message class (from the installed package)."""
    parts = msgtype.split("/")
    if len(parts) != 3:
        raise BagError(f"cannot publish type {msgtype!r}: expected pkg/msg/Name")
    pkg, sub, name = parts
    try:
        module = importlib.import_module(f"{pkg}.{sub}")
        return getattr(module, name)
    except (ImportError, AttributeError):
        raise BagError(
            f"cannot publish type {msgtype}: its ROS 2 Python package {pkg} is not installed"
        ) from None


def _sleep_until(deadline: float, stop: Callable[[], bool]) -> None:
    while True:
        left = deadline - time.monotonic()
        if left <= 0 or stop():
            return
        time.sleep(min(left, 0.05) if left > 0.002 else left)


def _selected_topics(reader: BagReader, topics: Sequence[str] | None) -> dict[str, str]:
    """topic -> message type of what plays: `topics` (each must be in the bag) or all."""
    all_topics = reader.topics
    if topics:
        missing = [t for t in topics if t not in all_topics]
        if missing:
            raise BagError(
                f"{reader.path}: topic(s) {', '.join(missing)} not in bag "
                f"(topics: {', '.join(all_topics) or 'none'})"
            )
        selected = {t: all_topics[t] for t in topics}
    else:
        selected = dict(all_topics)
    if not selected:
        raise BagError(f"{reader.path}: bag has no topics to play")
    return selected


def _wait_for_subscribers(pubs: dict[str, Any], seconds: float,
                          stop: Callable[[], bool]) -> None:
    """Wait up to `seconds` until every publisher has a subscriber (or `stop()`)."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and not stop():
        if all(p.get_subscription_count() > 0 for p in pubs.values()):
            return
        time.sleep(0.02)


@dataclass
class _Pass:
    """What one pass over the bag publishes to, and when it starts."""

    pubs: dict[str, Any]
    clock_pub: Any | None
    rate: float
    start_ns: int | None
    stop: Callable[[], bool]


def _play_once(reader: BagReader, out: _Pass, t0_wall: float, summary: PlaySummary,
               counts: Counter[str]) -> None:
    """One pass: each message at `t0_wall + (log_time - first log_time) / rate`."""
    t0_bag: int | None = None
    for m in reader.messages(list(out.pubs), start_ns=out.start_ns, decode=False):
        if out.stop():
            return
        if t0_bag is None:
            t0_bag = m.log_time_ns
        due = t0_wall + (m.log_time_ns - t0_bag) / 1e9 / out.rate
        _sleep_until(due, out.stop)
        summary.max_lag_s = max(summary.max_lag_s, time.monotonic() - due)
        if out.clock_pub is not None:
            from rosgraph_msgs.msg import Clock

            c = Clock()
            c.clock.sec, c.clock.nanosec = divmod(m.log_time_ns, 1_000_000_000)
            out.clock_pub.publish(c)
        out.pubs[m.topic].publish(m.raw)
        counts[m.topic] += 1


def play_bag(
    bag: str | Path,
    *,
    rate: float = 1.0,
    loop: bool = False,
    topics: Sequence[str] | None = None,
    delay_s: float = 0.0,
    start_s: float | None = None,
    wait_for_subscribers_s: float = 0.0,
    clock: bool = False,
    node_name: str = "semarflow_play",
    max_loops: int | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> PlaySummary:
    """Play `bag` to live topics (see module docstring). Returns a `PlaySummary`.

    `topics` restricts playback (default: all topics); `wait_for_subscribers_s` waits up
    to that long until every publisher has a subscriber; `clock` also publishes
    /clock (rosgraph_msgs/Clock) with the bag time; `max_loops` bounds `loop`.
    """
    if not rate > 0:
        raise BagError(f"--rate must be > 0, got {rate}")
    stop = should_stop or (lambda: False)
    with BagReader(bag) as reader:
        if reader.is_ros1:
            raise BagError(f"{reader.path}: ROS 1 bags cannot be played (convert with rosbags)")
        selected = _selected_topics(reader, topics)
        classes = {t: message_class(ty) for t, ty in selected.items()}
        start_ns = None if start_s is None else reader.start_ns + round(start_s * 1e9)

        import rclpy
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        own_context = not rclpy.ok()
        if own_context:
            rclpy.init()
        node = rclpy.create_node(node_name)
        summary = PlaySummary()
        counts: Counter[str] = Counter()
        try:
            qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
            pubs = {t: node.create_publisher(classes[t], t, qos) for t in selected}
            clock_pub = None
            if clock:
                from rosgraph_msgs.msg import Clock

                clock_pub = node.create_publisher(Clock, "/clock", qos)
            if wait_for_subscribers_s > 0:
                _wait_for_subscribers(pubs, wait_for_subscribers_s, stop)
            out = _Pass(pubs, clock_pub, rate, start_ns, stop)
            t_begin = time.monotonic()
            while True:
                summary.loops += 1
                t0_wall = time.monotonic() + (delay_s if summary.loops == 1 else 0.0)
                _play_once(reader, out, t0_wall, summary, counts)
                if stop() or not loop or (max_loops is not None and summary.loops >= max_loops):
                    break
            summary.elapsed_s = time.monotonic() - t_begin
            time.sleep(0.1)  # let the middleware deliver the last messages
        finally:
            node.destroy_node()
            if own_context:
                rclpy.try_shutdown()
        summary.published = dict(counts)
        return summary
