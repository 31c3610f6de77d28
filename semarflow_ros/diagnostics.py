"""Counters, latency statistics and health rules of the flow node (no ROS needed).

`NodeStats` is updated from the executor thread (callbacks) and the inference worker;
`NodeStats.report` turns it into a level (OK/WARN/ERROR), a one-line message and
key/value pairs, which the node copies into a diagnostic_msgs/DiagnosticStatus.

Transport losses (docs/node.md, "Large images over DDS") are seen two ways: the
middleware's message-lost QoS events (`lost_in_transport`), and `StreamRate`, which
compares the rate the header stamps promise with the rate that arrives.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass, field

OK, WARN, ERROR = 0, 1, 2  # diagnostic_msgs/DiagnosticStatus levels
BAD_KINDS = ("image", "semantic", "labels", "size_mismatch", "out_of_order")
RECENT_S = 3.0  # bad input / errors within this window make the status WARN / ERROR
RATE_WINDOW_S = 5.0  # expected vs received rates over the last messages of this many seconds
RATE_MIN_SHARE = 0.9  # receiving less than this share of the expected rate is a WARN
RATE_MIN_MESSAGES = 4  # rates need at least this many messages in the window
PAUSE_NS = 2_000_000_000  # a stamp step above this is a paused stream, not lost messages
FIX_HINT = ("give the camera driver, flow_node and every consumer the shipped Fast DDS "
            "profile (export FASTRTPS_DEFAULT_PROFILES_FILE=.../fastdds_large_images.xml, "
            "docs/node.md) or use qos_reliability:=reliable")


class StreamRate:
    """Expected vs received message rate of one stream, in header-stamp time.

    The expected period comes from the shortest steps of the last 100 stamp steps
    between consecutive messages (`period_ns`), so the longer steps that lost messages
    leave do not raise it as long as a few consecutive frames arrived recently (a stream
    that loses every other frame from its start looks like half the rate here; the
    middleware's message-lost events catch that).
    The received rate is (messages - 1) / stamp span over the last `window_s` seconds.
    `missing` counts the frames the stamp steps say were skipped (a step of k periods =
    k - 1 missing); a step over 2 s is a pause of the stream and restarts the window.
    """

    def __init__(self, window_s: float = RATE_WINDOW_S) -> None:
        self.window_s = window_s
        self._items: deque[tuple[float, int]] = deque()
        self._steps: deque[int] = deque(maxlen=100)
        self.missing = 0

    def add(self, stamp_ns: int, now: float) -> None:
        """A message with header stamp `stamp_ns` arrived at time.monotonic() `now`."""
        items = self._items
        if items and stamp_ns <= items[-1][1]:
            items.clear()  # clock jump or out of order: start measuring afresh
            self._steps.clear()
        if items and stamp_ns - items[-1][1] > PAUSE_NS:
            items.clear()  # the stream paused (not a transport loss): new window
        if items:
            step = stamp_ns - items[-1][1]
            self._steps.append(step)
            period = self.period_ns()
            if period:
                self.missing += max(0, round(step / period) - 1)
        items.append((now, int(stamp_ns)))
        while items and now - items[0][0] > self.window_s:
            items.popleft()

    def period_ns(self) -> float | None:
        """The stream's nominal stamp period (None until enough messages arrived).

        Start from the shortest cluster of at least 3 recent steps within 25 % of each
        other (a lone short step, e.g. a duplicate, does not count), then take the median
        of the steps within 0.5-1.5 periods, three times (removes the jitter bias of the
        start; steps of two or more periods, i.e. lost frames, stay out).
        """
        steps = sorted(self._steps)
        period = None
        for i, short in enumerate(steps):
            cluster = [v for v in steps[i:i + RATE_MIN_MESSAGES * 4] if v <= 1.25 * short]
            if len(cluster) >= RATE_MIN_MESSAGES - 1:
                period = float(cluster[len(cluster) // 2])
                break
        if period is None:
            return None
        for _ in range(3):
            near = [v for v in steps if 0.5 * period < v < 1.5 * period]
            period = float(near[len(near) // 2])
        return period

    def rates(self, now: float) -> tuple[float, float] | None:
        """(expected Hz, received Hz) over the window, or None (too few messages)."""
        items = [(t, s) for t, s in self._items if now - t <= self.window_s]
        period = self.period_ns()
        if len(items) < RATE_MIN_MESSAGES or not period:
            return None
        span = items[-1][1] - items[0][1]
        if span <= 0:
            return None
        return 1e9 / period, (len(items) - 1) * 1e9 / span


@dataclass
class NodeStats:
    """Thread-safe counters of one flow node."""

    images_in: int = 0
    semantics_in: int = 0
    pairs: int = 0
    frames_out: int = 0
    dropped_busy: int = 0
    resets: int = 0
    blank_map_frames: int = 0  # images paired without a label map (semantic_fallback blank)
    inference_errors: int = 0
    bad: dict[str, int] = field(default_factory=lambda: dict.fromkeys(BAD_KINDS, 0))
    last_image: float | None = None
    last_semantic: float | None = None
    last_bad: float | None = None
    last_bad_reason: str = ""
    last_error: float | None = None
    last_error_reason: str = ""
    lost_in_transport: dict[str, int] = field(default_factory=dict)
    last_lost: float | None = None
    incompatible_qos: int = 0
    last_incompatible_reason: str = ""
    rates: dict[str, StreamRate] = field(default_factory=dict)
    latencies_ms: deque = field(default_factory=lambda: deque(maxlen=100))
    inference_ms: deque = field(default_factory=lambda: deque(maxlen=100))
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def count(self, name: str, n: int = 1) -> None:
        """Increment the counter attribute `name`."""
        with self._lock:
            setattr(self, name, getattr(self, name) + n)

    def seen(self, topic: str, stamp_ns: int | None = None) -> None:
        """A message of `topic` ("image" or "semantic") with header stamp `stamp_ns` arrived."""
        now = time.monotonic()
        with self._lock:
            if stamp_ns is not None:
                self.rates.setdefault(topic, StreamRate()).add(stamp_ns, now)
            if topic == "image":
                self.images_in += 1
                self.last_image = now
            else:
                self.semantics_in += 1
                self.last_semantic = now

    def lost(self, topic: str, count: int) -> None:
        """The middleware reported `count` more messages of `topic` lost (QoS event)."""
        with self._lock:
            self.lost_in_transport[topic] = self.lost_in_transport.get(topic, 0) + int(count)
            self.last_lost = time.monotonic()

    def incompatible(self, reason: str) -> None:
        """A publisher's QoS cannot match a subscription (QoS event)."""
        with self._lock:
            self.incompatible_qos += 1
            self.last_incompatible_reason = reason

    def transport_problem(self, now: float | None = None) -> str | None:
        """A one-line description of recent transport losses (None: none), naming the fix."""
        now = time.monotonic() if now is None else now
        with self._lock:
            return self._transport_problem(now)

    def _transport_problem(self, now: float) -> str | None:
        parts = []
        if self.last_lost is not None and now - self.last_lost < RECENT_S:
            lost = ", ".join(f"{n} {t}" for t, n in sorted(self.lost_in_transport.items()))
            parts.append(f"messages lost in transport ({lost} so far)")
        for topic, rate in sorted(self.rates.items()):
            r = rate.rates(now)
            if r is not None and r[1] < RATE_MIN_SHARE * r[0]:
                parts.append(f"{topic}: receiving {r[1]:.1f} of {r[0]:.1f} Hz")
        if not parts:
            return None
        return "; ".join(parts) + f" - {FIX_HINT}"

    def bad_input(self, kind: str, reason: str) -> None:
        """A message was dropped as bad input of `kind` (one of BAD_KINDS)."""
        with self._lock:
            self.bad[kind] += 1
            self.last_bad = time.monotonic()
            self.last_bad_reason = reason

    def error(self, reason: str) -> None:
        """Inference (or publishing) failed for one pair."""
        with self._lock:
            self.inference_errors += 1
            self.last_error = time.monotonic()
            self.last_error_reason = reason

    def output(self, latency_ms: float, inference_ms: float) -> None:
        """A flow message was published `latency_ms` after its pair was complete."""
        with self._lock:
            self.frames_out += 1
            self.latencies_ms.append(latency_ms)
            self.inference_ms.append(inference_ms)

    def report(
        self,
        uses_semantics: bool,
        semantic_timeout_s: float,
        sync: dict[str, int],
        extra: dict[str, str],
        now: float | None = None,
        fallback: str = "wait",
        silence_s: float | None = None,
    ) -> tuple[int, str, list[tuple[str, str]]]:
        """(level, message, key/value pairs) describing the node's health now.

        `uses_semantics`: the node subscribes label maps; they count as stopped when
        none came for `semantic_timeout_s` (`silence_s`: seconds since the last one or
        since the node opened its topics; default from the last one) while images
        arrive. `fallback` ("wait" | "blank") says what the flow does meanwhile."""
        now = time.monotonic() if now is None else now
        with self._lock:
            lat = list(self.latencies_ms)
            inf = list(self.inference_ms)
            level, msgs = OK, []
            if self.last_error is not None and now - self.last_error < RECENT_S:
                level = ERROR
                msgs.append(f"inference failed: {self.last_error_reason}")
            images_flowing = self.last_image is not None and now - self.last_image < 2.0
            if silence_s is None:
                silence_s = (float("inf") if self.last_semantic is None
                             else now - self.last_semantic)
            if uses_semantics and images_flowing and silence_s > semantic_timeout_s:
                level = max(level, WARN)
                since = ("never received" if self.last_semantic is None
                         else f"none for {now - self.last_semantic:.1f} s")
                then = ("flow goes on with blank label maps and ungated motion boundaries "
                        "(semantic_fallback blank)" if fallback == "blank"
                        else "no flow is published (semantic_fallback:=blank would go "
                        "on with blank maps)")
                msgs.append(f"semantic stream stopped ({since}); {then}")
            if self.last_bad is not None and now - self.last_bad < RECENT_S:
                level = max(level, WARN)
                msgs.append(f"bad input dropped: {self.last_bad_reason}")
            problem = self._transport_problem(now)
            if problem is not None:
                level = max(level, WARN)
                msgs.append(problem)
            if self.incompatible_qos:
                level = max(level, WARN)
                msgs.append(f"incompatible QoS: {self.last_incompatible_reason}")
            if not msgs:
                msgs.append("running" if self.frames_out else
                            "waiting for frames" if not images_flowing else "warming up")
            sync_failures = sum(v for k, v in sync.items() if k.startswith(("dropped", "overflow")))
            values = [
                ("images_in", self.images_in),
                ("semantics_in", self.semantics_in),
                ("pairs", self.pairs),
                ("frames_out", self.frames_out),
                ("dropped_busy", self.dropped_busy),
                ("sync_failures", sync_failures),
                ("bad_messages", sum(self.bad.values())),
                *((f"bad_{k}", v) for k, v in self.bad.items()),
                ("resets", self.resets),
                ("blank_map_frames", self.blank_map_frames),
                *((f"lost_in_transport_{t}", self.lost_in_transport.get(t, 0))
                  for t in ("image", "semantic")),
                ("incompatible_qos", self.incompatible_qos),
                *self._rate_values(now),
                ("inference_errors", self.inference_errors),
                ("latency_mean_ms", f"{sum(lat) / len(lat):.2f}" if lat else "nan"),
                ("latency_max_ms", f"{max(lat):.2f}" if lat else "nan"),
                ("inference_mean_ms", f"{sum(inf) / len(inf):.2f}" if inf else "nan"),
                *((f"sync_{k}", v) for k, v in sync.items()),
                *extra.items(),
            ]
        return level, "; ".join(msgs), [(k, str(v)) for k, v in values]

    def _rate_values(self, now: float) -> list[tuple[str, str]]:
        out = []
        for topic in ("image", "semantic"):
            rate = self.rates.get(topic)
            r = rate.rates(now) if rate is not None else None
            out += [(f"{topic}_rate_expected_hz", f"{r[0]:.2f}" if r else "nan"),
                    (f"{topic}_rate_received_hz", f"{r[1]:.2f}" if r else "nan"),
                    (f"{topic}_missing", rate.missing if rate is not None else 0)]
        return out
