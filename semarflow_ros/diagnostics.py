"""Counters, latency statistics and health rules of the flow node (no ROS needed).

`NodeStats` is updated from the executor thread (callbacks) and the inference worker;
`NodeStats.report` turns it into a level (OK/WARN/ERROR), a one-line message and
key/value pairs, which the node copies into a diagnostic_msgs/DiagnosticStatus.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass, field

OK, WARN, ERROR = 0, 1, 2  # diagnostic_msgs/DiagnosticStatus levels
BAD_KINDS = ("image", "semantic", "labels", "size_mismatch", "out_of_order")
RECENT_S = 3.0  # bad input / errors within this window make the status WARN / ERROR


@dataclass
class NodeStats:
    """Thread-safe counters of one flow node."""

    images_in: int = 0
    semantics_in: int = 0
    pairs: int = 0
    frames_out: int = 0
    dropped_busy: int = 0
    resets: int = 0
    inference_errors: int = 0
    bad: dict[str, int] = field(default_factory=lambda: dict.fromkeys(BAD_KINDS, 0))
    last_image: float | None = None
    last_semantic: float | None = None
    last_bad: float | None = None
    last_bad_reason: str = ""
    last_error: float | None = None
    last_error_reason: str = ""
    latencies_ms: deque = field(default_factory=lambda: deque(maxlen=100))
    inference_ms: deque = field(default_factory=lambda: deque(maxlen=100))
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def count(self, name: str, n: int = 1) -> None:
        """Increment the counter attribute `name`."""
        with self._lock:
            setattr(self, name, getattr(self, name) + n)

    def seen(self, topic: str) -> None:
        """A message of `topic` ("image" or "semantic") arrived."""
        now = time.monotonic()
        with self._lock:
            if topic == "image":
                self.images_in += 1
                self.last_image = now
            else:
                self.semantics_in += 1
                self.last_semantic = now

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
    ) -> tuple[int, str, list[tuple[str, str]]]:
        """(level, message, key/value pairs) describing the node's health now."""
        now = time.monotonic() if now is None else now
        with self._lock:
            lat = list(self.latencies_ms)
            inf = list(self.inference_ms)
            level, msgs = OK, []
            if self.last_error is not None and now - self.last_error < RECENT_S:
                level = ERROR
                msgs.append(f"inference failed: {self.last_error_reason}")
            images_flowing = self.last_image is not None and now - self.last_image < 2.0
            if uses_semantics and images_flowing and (
                self.last_semantic is None or now - self.last_semantic > semantic_timeout_s
            ):
                level = max(level, WARN)
                since = ("never received" if self.last_semantic is None
                         else f"none for {now - self.last_semantic:.1f} s")
                msgs.append(f"semantic stream stopped ({since}); no flow is published")
            if self.last_bad is not None and now - self.last_bad < RECENT_S:
                level = max(level, WARN)
                msgs.append(f"bad input dropped: {self.last_bad_reason}")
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
                ("inference_errors", self.inference_errors),
                ("latency_mean_ms", f"{sum(lat) / len(lat):.2f}" if lat else "nan"),
                ("latency_max_ms", f"{max(lat):.2f}" if lat else "nan"),
                ("inference_mean_ms", f"{sum(inf) / len(inf):.2f}" if inf else "nan"),
                *((f"sync_{k}", v) for k, v in sync.items()),
                *extra.items(),
            ]
        return level, "; ".join(msgs), [(k, str(v)) for k, v in values]
