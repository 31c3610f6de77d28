"""The flow node's data path: input callbacks, the inference worker, diagnostics.

A mixin of `node_runtime.FlowRuntime` (which creates the topics these callbacks serve).
The executor thread runs the callbacks: they decode and validate each message and hand
it to the node's `semarflow_core.frame_stream.FrameStream` (synchronizer, pair gate,
clock jumps: the object `semarflow replay` and `semarflow bag2dataset` pair bags with),
then act on its events (`_handle`). The newest frame pair goes to one inference worker;
a pair still waiting when a newer one arrives is dropped and counted (latest wins), so
queues stay bounded at any input rate.

A model with semantic input whose label maps stop for `semantic_timeout` s while images
arrive is reported (/diagnostics WARN, throttled warning); with `semantic_fallback:=blank`
the images then go on without maps (blank maps, ungated boundaries) until a map comes
back (docs/node.md, "Camera only and a stopped semantic stream").
"""

from __future__ import annotations

import array
import os
import re
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import CompressedImage, Image

from semarflow_core import image_msg, pipeline
from semarflow_core.errors import InputError
from semarflow_core.frame_stream import StreamEvent
from semarflow_ros import dds_profile
from semarflow_ros.diagnostics import FIX_HINT

WARN_PERIOD_S = 2.0  # throttle: one warning per kind of bad input per period
TRANSPORT_WARN_PERIOD_S = 10.0  # throttle of the lost-messages / incompatible-QoS warning
SEMANTIC_WARN_PERIOD_S = 10.0  # throttle of the stopped-semantic-stream warning


def to_msg(fields: dict, header: Any) -> Image:
    """An Image with `header` from `semarflow_core.image_msg` fields."""
    msg = Image(height=fields["height"], width=fields["width"],
                encoding=fields["encoding"], is_bigendian=int(fields["is_bigendian"]),
                step=fields["step"])
    msg.header = header
    msg.data = array.array("B", fields["data"])
    return msg


def stamp_ns(msg: Any) -> int:
    """The header stamp of a message in nanoseconds."""
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class FlowIO:
    """Callbacks, worker and diagnostics of the flow node (module docstring)."""

    # ------------------------------------------------------------ input
    def _warn(self, kind: str, reason: str) -> None:
        """Log `reason` at most once per WARN_PERIOD_S per kind of problem (+ a count)."""
        now = time.monotonic()
        kind = f"{kind}:{re.sub(r'[0-9]+', '#', reason)}"  # same problem, other numbers
        last, suppressed = self._warned.get(kind, (-1e9, 0))
        if now - last >= WARN_PERIOD_S:
            more = f" (+{suppressed} similar)" if suppressed else ""
            self.get_logger().warning(f"dropped message: {reason}{more}")
            self._warned[kind] = (now, 0)
        else:
            self._warned[kind] = (last, suppressed + 1)

    def _bad(self, kind: str, reason: str) -> None:
        self.stats.bad_input(kind, reason)
        self._warn(kind, reason)

    def _on_image(self, msg: Image | CompressedImage) -> None:
        stamp = stamp_ns(msg)
        self.stats.seen("image", stamp)
        try:
            rgb = pipeline.decode_image(msg)
        except InputError as exc:
            self._bad("image", str(exc))
            return
        frame = pipeline.Frame(stamp, rgb, header=msg.header, ready_s=time.perf_counter())
        if self._bridge_now():
            self.stats.count("blank_map_frames")
            self._handle(self.stream.add_without_map(frame))  # no map: blank, ungated
            return
        self._handle(self.stream.add_image(frame))

    def semantic_silence_s(self, now: float | None = None) -> float:
        """Seconds since the last label map (or since the topics opened, if none came)."""
        now = time.monotonic() if now is None else now
        last = self.stats.last_semantic
        return now - (self._opened_s if last is None else last)

    def _bridge_now(self) -> bool:
        """True while `semantic_fallback:=blank` bridges a stopped semantic stream."""
        bridging = (self.subscribes_semantic and self.values["semantic_fallback"] == "blank"
                    and self.semantic_silence_s() > self.values["semantic_timeout"])
        if bridging and not self._bridging:
            self.get_logger().warning(
                f"no label map for {self.semantic_silence_s():.1f} s: going on with blank "
                "label maps and ungated motion boundaries until they come back "
                "(semantic_fallback blank)")
            self.stream.drop_waiting()  # images waiting for their maps will not get them
        self._bridging = bridging
        return bridging

    def _on_semantic(self, msg: Image | CompressedImage) -> None:
        stamp = stamp_ns(msg)
        if self._bridging:
            self.get_logger().info("label maps are back: flow uses them again")
            self._bridging = False
        self.stats.seen("semantic", stamp)
        try:
            labels = pipeline.decode_labels(msg)
        except InputError as exc:
            self._bad("semantic", str(exc))
            return
        try:
            labels = pipeline.train_ids(labels, self.values["semantic_format"])
        except InputError as exc:
            self._bad("labels", str(exc))
            return
        self._handle(self.stream.add_labels(stamp, pipeline.LabelMap(labels,
                                                                      time.perf_counter())))

    def _handle(self, events: list[StreamEvent]) -> None:
        """Act on what the frame stream made of one message: warn about a dropped one
        (kinds out_of_order, size_mismatch), log a break, hand a pair to the worker."""
        for event in events:
            if event.dropped:
                self._bad(event.kind, event.reason)
                continue
            self.stats.count("pairs")
            if event.broken is not None:
                self._reset(event.broken.reason)
            if event.pair is not None:
                self._submit(event.pair)

    def _reset(self, why: str) -> None:
        self.stats.count("resets")
        self.get_logger().info(f"frame pair reset: {why}; no flow for this frame")

    def _submit(self, pair: pipeline.FramePair) -> None:
        """Hand `pair` to the inference worker; a pair still waiting is dropped (latest
        wins)."""
        with self._cond:
            if self._job is not None:
                self.stats.count("dropped_busy")
            self._job = (pair, self.options)
            self._cond.notify()

    # ------------------------------------------------------------ inference
    def _work(self) -> None:
        while True:
            with self._cond:
                while self._job is None and not self._stop:
                    self._cond.wait()
                if self._stop:
                    return
                job, self._job = self._job, None
            try:
                self._process(*job)
            except InputError as exc:
                self._bad("image", f"frame pair rejected by the model: {exc}")
            except Exception as exc:  # keep serving; reported in /diagnostics as ERROR
                self.stats.error(f"{type(exc).__name__}: {exc}")
                self.get_logger().error(f"inference failed: {type(exc).__name__}: {exc}",
                                        throttle_duration_sec=WARN_PERIOD_S)

    def _process(self, pair: pipeline.FramePair, options: pipeline.OutputOptions) -> None:
        out = pipeline.process_pair(self.model, pair, options)
        header = pair.cur.header
        self.pub_flow.publish(to_msg(image_msg.flow_to_fields(out.forward), header))
        self.stats.output((time.perf_counter() - pair.cur.ready_s) * 1e3, out.model_s * 1e3)
        self.pub_boundary.publish(to_msg(image_msg.mono8_to_fields(out.motion_boundary),
                                         header))
        if self.values["publish_color"]:
            self.pub_color.publish(to_msg(image_msg.rgb_to_fields(out.flow_color), header))
        if out.occlusion is not None:
            self.pub_occlusion.publish(to_msg(image_msg.mono8_to_fields(out.occlusion),
                                              header))

    # ------------------------------------------------------------ diagnostics
    def boundary_gating(self) -> str:
        """How `motion_boundary` is gated now (a /diagnostics value)."""
        if not self.uses_semantics:
            return "ungated (the model takes no label maps)"
        if not self.subscribes_semantic:
            return "ungated (semantic_source none: camera only)"
        return "ungated (blank label maps: semantic_fallback)" if self._bridging else "semantic"

    def _publish_diagnostics(self) -> None:
        v = self.values
        extra = {
            "device": str(self.estimator.device),
            "precision": str(self.estimator.precision),
            "engine": str(self.estimator.engine),
            "refine": str(self.estimator.refine),
            "threads": str(self.estimator.threads),
            "input_size": "{}x{}".format(*self.estimator.input_size),
            "uses_semantics": str(self.uses_semantics).lower(),
            "semantic_source": v["semantic_source"] if self.uses_semantics else "none",
            "semantic_fallback": v["semantic_fallback"],
            "motion_boundary_gating": self.boundary_gating(),
            "pending_images": str(self.stream.pending("image")),
            "pending_semantics": str(self.stream.pending("semantic")),
            "dds_profile": os.environ.get(dds_profile.ENV_VAR, ""),
            **{f"{t}_topic": name for t, name in self.input_topics.items()},
        }
        level, message, values = self.stats.report(
            self.subscribes_semantic, float(v["semantic_timeout"]), self.stream.sync.stats(),
            extra,
            fallback=v["semantic_fallback"], silence_s=self.semantic_silence_s())
        if self.uses_semantics and not self.subscribes_semantic and message == "running":
            message = "running camera only (blank label maps, motion boundaries ungated)"
        if "semantic stream stopped" in message:
            self.get_logger().warning(
                next(p for p in message.split("; ") if p.startswith("semantic stream")),
                throttle_duration_sec=SEMANTIC_WARN_PERIOD_S)
        status = DiagnosticStatus(
            level=bytes([level]), name=f"{self.get_fully_qualified_name()}: flow",
            message=message, hardware_id=str(self.estimator.device),
            values=[KeyValue(key=k, value=val) for k, val in values])
        problem = self.stats.transport_problem()
        if problem is not None:  # name the real path of the fix (docs/node.md)
            self.get_logger().warning(
                problem.replace(FIX_HINT, f"give the camera driver, flow_node and every "
                                f"consumer the shipped Fast DDS profile: "
                                f"{dds_profile.export_line()} (docs/node.md)"),
                throttle_duration_sec=TRANSPORT_WARN_PERIOD_S)
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(arr)
