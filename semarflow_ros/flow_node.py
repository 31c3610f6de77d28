"""`flow_node`: the SemARFlow ROS 2 node (camera + segmentation in, dense optical flow out).

Subscribes (relative names, so namespaces and remapping work):
  image      sensor_msgs/Image  rgb8, bgr8, rgba8, bgra8 or mono8
  semantic   sensor_msgs/Image  mono8/mono16 label map (only with a semantic checkpoint)
  (with image_transport / semantic_transport `compressed`: sensor_msgs/CompressedImage on
  `image/compressed` (JPEG/PNG) / `semantic/compressed` (PNG only), as image_transport names them)
Publishes, each with the header (stamp, frame_id) of the current frame:
  flow             32FC2: u, v in input pixels, previous -> current frame
  flow_color       rgb8 colour-wheel rendering of `flow` (publish_color)
  motion_boundary  mono8 0/255: semantics-gated motion boundaries (docs/node.md)
  occlusion        mono8 0/255: pixels of the previous frame hidden in the current one
                   (publish_occlusion; costs a backward flow pass)
  /diagnostics     diagnostic_msgs/DiagnosticArray at 1 Hz

Threads: the executor thread runs the callbacks (decode, validate, synchronize) and hands
the newest frame pair to one inference worker; a pair still waiting when a newer one
arrives is dropped and counted (latest wins), so queues stay bounded at any input rate.
"""

from __future__ import annotations

import array
import contextlib
import os
import re
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from semarflow_core.errors import InputError, SemarflowError
from semarflow_ros import dds_profile, node_params
from semarflow_ros.diagnostics import ERROR, FIX_HINT, OK, WARN, NodeStats

NODE_NAME = "flow_node"
USAGE = f"""usage: flow_node [-h] [--ros-args [ROS_ARGS ...]]

SemARFlow ROS 2 node: subscribes `image` (+ `semantic`), publishes `flow` (32FC2),
`flow_color` (rgb8), `motion_boundary` (mono8), `occlusion` (mono8) and /diagnostics.

examples:
  flow_node --ros-args -r image:=/camera/image_raw -r semantic:=/camera/semantic
  flow_node --ros-args -r __ns:=/front -p input_height:=384 -p input_width:=1216
  flow_node --ros-args -p publish_occlusion:=true
  flow_node --ros-args --params-file config/flow_node.yaml

parameters (set with -p NAME:=VALUE):
{node_params.help_text()}
"""
WARN_PERIOD_S = 2.0  # throttle: one warning per kind of bad input per period
TRANSPORT_WARN_PERIOD_S = 10.0  # throttle of the lost-messages / incompatible-QoS warning


@dataclass
class Frame:
    """One synchronized frame: header, RGB image, trainId labels (or None), arrival time."""

    header: Any
    rgb: np.ndarray
    labels: np.ndarray | None
    ready_s: float  # time.perf_counter() when the last of its messages arrived

    @property
    def stamp_ns(self) -> int:
        return self.header.stamp.sec * 1_000_000_000 + self.header.stamp.nanosec


class NodeConfigError(SemarflowError):
    """The node cannot start with the given parameters."""


def _make_node_class():  # rclpy is imported only when a node is really started
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rcl_interfaces.msg import (
        FloatingPointRange,
        IntegerRange,
        ParameterDescriptor,
        SetParametersResult,
    )
    from rclpy.event_handler import SubscriptionEventCallbacks
    from rclpy.exceptions import ParameterException
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import CompressedImage, Image

    from semarflow_core import compressed_image, image_msg
    from semarflow_core.boundaries import motion_boundaries, occlusion_from_fb
    from semarflow_core.flow_viz import flow_to_color
    from semarflow_core.labels import labelid_to_trainid
    from semarflow_core.sync import StampSynchronizer, pair_break

    def descriptor(spec: node_params.ParamSpec) -> ParameterDescriptor:
        d = ParameterDescriptor(description=spec.description, read_only=spec.read_only)
        if spec.choices:
            d.additional_constraints = "one of: " + ", ".join(spec.choices)
        if spec.lo is not None and isinstance(spec.default, float):
            d.floating_point_range = [FloatingPointRange(
                from_value=float(spec.lo), to_value=float(spec.hi), step=0.0)]
        elif spec.lo is not None:
            d.integer_range = [IntegerRange(
                from_value=int(spec.lo), to_value=int(spec.hi), step=max(spec.step, 1))]
        return d

    def to_msg(fields: dict, header: Any) -> Image:
        msg = Image(height=fields["height"], width=fields["width"],
                    encoding=fields["encoding"], is_bigendian=int(fields["is_bigendian"]),
                    step=fields["step"])
        msg.header = header
        msg.data = array.array("B", fields["data"])
        return msg

    class FlowNode(Node):
        """The flow node; see the module docstring."""

        def __init__(self, **node_kwargs: Any) -> None:
            super().__init__(NODE_NAME, **node_kwargs)
            self.stats = NodeStats()
            self._warned: dict[str, tuple[float, int]] = {}
            try:
                for spec in node_params.PARAMS:
                    self.declare_parameter(spec.name, spec.default, descriptor(spec))
            except ParameterException as exc:
                raise NodeConfigError(f"invalid parameter: {exc}") from None
            self.values = {p.name: self.get_parameter(p.name).value for p in node_params.PARAMS}
            problems = node_params.check_all(self.values)
            if problems:
                raise NodeConfigError("invalid parameters: " + "; ".join(problems))
            declared = set(self._parameters)
            unknown = sorted(set(self._parameter_overrides) - declared)
            if unknown:
                self.get_logger().warning(f"ignoring unknown parameters: {', '.join(unknown)}")
            self.boundary = node_params.boundary_settings(self.values)

            v = self.values
            from semarflow_core.estimator import FlowEstimator  # imports torch: after checks

            try:
                self.estimator = FlowEstimator(
                    checkpoint=v["checkpoint"] or None, device=v["device"],
                    precision=v["precision"], input_size=node_params.network_size(v),
                    label_format="trainid", engine=v["engine"])
            except SemarflowError as exc:
                raise NodeConfigError(f"cannot load the model: {exc}") from None
            except (RuntimeError, ValueError, OSError) as exc:  # e.g. CUDA unavailable
                raise NodeConfigError(
                    f"cannot load the model on device {v['device']!r}: {exc}") from None
            self.uses_semantics = bool(self.estimator.uses_semantics)
            self._warm_up()
            self.sync = StampSynchronizer(v["sync_tolerance"], v["queue_size"],
                                          require_semantic=self.uses_semantics,
                                          jump_reset_s=v["max_frame_gap"])
            self._prev: Frame | None = None

            depth = int(v["queue_size"])
            reliability = (ReliabilityPolicy.RELIABLE if v["qos_reliability"] == "reliable"
                           else ReliabilityPolicy.BEST_EFFORT)
            sub_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                                 reliability=reliability, durability=DurabilityPolicy.VOLATILE)
            # REP 2003: publish reliable (matches every subscriber), subscribe as sensor data.
            pub_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=min(depth, 5),
                                 reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.VOLATILE)
            self.pub_flow = self.create_publisher(Image, "flow", pub_qos)
            self.pub_color = self.create_publisher(Image, "flow_color", pub_qos)
            self.pub_boundary = self.create_publisher(Image, "motion_boundary", pub_qos)
            self.pub_occlusion = self.create_publisher(Image, "occlusion", pub_qos)
            self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
            self.input_topics = {"image": self._subscribe("image", self._on_image, sub_qos)}
            if self.uses_semantics:
                self.input_topics["semantic"] = self._subscribe("semantic", self._on_semantic,
                                                                sub_qos)
            self.add_on_set_parameters_callback(self._on_set_parameters)

            self._job: tuple[Frame, Frame, bool] | None = None
            self._cond = threading.Condition()
            self._stop = False
            self._worker = threading.Thread(target=self._work, name="flow_worker", daemon=True)
            self._worker.start()
            self.create_timer(1.0, self._publish_diagnostics)
            self.get_logger().info(
                f"ready: {self.estimator.describe()} (engine, precision, device, network "
                "input, threads), "
                + ("image + semantic input" if self.uses_semantics
                   else "image only (checkpoint takes no semantics; boundaries ungated)"))

        def _subscribe(self, topic: str, callback: Any, qos: QoSProfile) -> str:
            """Subscribe `topic` raw, or `<resolved topic>/compressed` as image_transport
            names it (so `-r image:=/cam/image_raw` gives /cam/image_raw/compressed)."""
            if self.values[f"{topic}_transport"] == "compressed":
                name, msg_type = self.resolve_topic_name(topic) + "/compressed", CompressedImage
            else:
                name, msg_type = topic, Image
            sub = self.create_subscription(msg_type, name, callback, qos,
                                           event_callbacks=self._qos_events(topic))
            return sub.topic_name

        def _qos_events(self, topic: str) -> SubscriptionEventCallbacks:
            """Count messages the middleware lost and publishers whose QoS cannot match."""
            def lost(info: Any) -> None:
                self.stats.lost(topic, int(info.total_count_change))

            def incompatible(info: Any) -> None:
                self.stats.incompatible(
                    f"a publisher of {topic} offers QoS this subscription cannot accept "
                    f"(last policy id {info.last_policy_kind}); check qos_reliability")
                self.get_logger().warning(self.stats.last_incompatible_reason,
                                          throttle_duration_sec=TRANSPORT_WARN_PERIOD_S)

            return SubscriptionEventCallbacks(message_lost=lost, incompatible_qos=incompatible,
                                              use_default_callbacks=False)

        def _warm_up(self) -> None:
            """One inference at the network size, so the first real frame is not slow."""
            h, w = self.estimator.input_size
            img = np.zeros((h, w, 3), np.uint8)
            lab = np.zeros((h, w), np.uint8) if self.uses_semantics else None
            self.estimator.estimate(img, img, lab, lab)

        # ------------------------------------------------------------ parameters
        def _on_set_parameters(self, params: list) -> SetParametersResult:
            new = dict(self.values)
            for p in params:
                if p.name not in node_params.SPECS:
                    continue
                new[p.name] = p.value
            problems = node_params.check_all({p.name: new[p.name] for p in params
                                              if p.name in node_params.SPECS})
            if problems:
                return SetParametersResult(successful=False, reason="; ".join(problems))
            self.values = new
            self.boundary = node_params.boundary_settings(new)
            self.sync.tolerance_ns = round(new["sync_tolerance"] * 1e9)
            self.sync.jump_reset_ns = round(new["max_frame_gap"] * 1e9)
            return SetParametersResult(successful=True)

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
            self.stats.seen("image", msg.header.stamp.sec * 1_000_000_000
                            + msg.header.stamp.nanosec)
            try:
                rgb = compressed_image.to_rgb(msg)
            except InputError as exc:
                self._bad("image", str(exc))
                return
            self._add("image", msg, rgb)

        def _on_semantic(self, msg: Image | CompressedImage) -> None:
            self.stats.seen("semantic", msg.header.stamp.sec * 1_000_000_000
                            + msg.header.stamp.nanosec)
            try:
                labels = compressed_image.to_labels(msg)
            except InputError as exc:
                self._bad("semantic", str(exc))
                return
            fmt = self.values["semantic_format"]
            try:
                image_msg.validate_labels(labels, fmt)
            except InputError as exc:
                self._bad("labels", str(exc))
                return
            if fmt == "labelid":
                labels = labelid_to_trainid(labels)
            self._add("semantic", msg, labels.astype(np.uint8, copy=False))

        def _add(self, topic: str, msg: Image, data: np.ndarray) -> None:
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            before = self.sync.resets
            pairs = self.sync.add(topic, stamp, (msg.header, data, time.perf_counter()))
            if self.sync.last_rejected:
                self._bad("out_of_order", self.sync.last_rejected)
            if self.sync.resets != before:
                self._reset("time jumped backwards")
            for pair in pairs:
                self._on_pair(pair)

        def _reset(self, why: str) -> None:
            self._prev = None
            self.stats.count("resets")
            self.get_logger().info(f"frame pair reset: {why}; no flow for this frame")

        def _on_pair(self, pair: Any) -> None:
            header, rgb, t_img = pair.image
            labels, t_sem = None, t_img
            if pair.semantic is not None:
                _, labels, t_sem = pair.semantic
                if labels.shape != rgb.shape[:2]:
                    self._bad("size_mismatch",
                              f"image {rgb.shape[0]}x{rgb.shape[1]} and semantic map "
                              f"{labels.shape[0]}x{labels.shape[1]} (HxW) differ in size")
                    return
            self.stats.count("pairs")
            cur = Frame(header, rgb, labels, max(t_img, t_sem))
            prev = self._prev
            if prev is None:
                self._prev = cur
                return
            broken = pair_break(prev.stamp_ns, cur.stamp_ns, self.values["max_frame_gap"])
            why = broken.reason if broken is not None else None
            if why is None and prev.rgb.shape != cur.rgb.shape:
                why = (f"resolution changed from {prev.rgb.shape[0]}x{prev.rgb.shape[1]}"
                       f" to {cur.rgb.shape[0]}x{cur.rgb.shape[1]} (HxW)")
            if why is not None:
                self._reset(why)
            self._prev = cur  # the start of the next pair, also after a reset
            if why is None:
                with self._cond:
                    if self._job is not None:
                        self.stats.count("dropped_busy")
                    self._job = (prev, cur, bool(self.values["publish_occlusion"]))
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

        def _process(self, prev: Frame, cur: Frame, backward: bool) -> None:
            t0 = time.perf_counter()
            res = self.estimator.estimate(prev.rgb, cur.rgb, prev.labels, cur.labels,
                                          backward=backward)
            t1 = time.perf_counter()
            flow = res.forward
            header = cur.header
            self.pub_flow.publish(to_msg(image_msg.flow_to_fields(flow), header))
            self.stats.output((time.perf_counter() - cur.ready_s) * 1e3, (t1 - t0) * 1e3)
            b = self.boundary
            mask = motion_boundaries(flow, prev.labels, b.threshold, b.relative,
                                     b.semantic_radius, b.classes)
            self.pub_boundary.publish(to_msg(image_msg.mono8_to_fields(mask), header))
            if self.values["publish_color"]:
                self.pub_color.publish(to_msg(image_msg.rgb_to_fields(flow_to_color(flow)),
                                              header))
            if backward and res.backward is not None:
                occ = occlusion_from_fb(flow, res.backward)
                self.pub_occlusion.publish(to_msg(image_msg.mono8_to_fields(occ), header))

        # ------------------------------------------------------------ diagnostics
        def _publish_diagnostics(self) -> None:
            timeout = max(1.0, float(self.values["max_frame_gap"]))
            extra = {
                "device": str(self.estimator.device),
                "precision": str(self.estimator.precision),
                "engine": str(self.estimator.engine),
                "threads": str(self.estimator.threads),
                "input_size": "{}x{}".format(*self.estimator.input_size),
                "uses_semantics": str(self.uses_semantics).lower(),
                "pending_images": str(self.sync.pending("image")),
                "pending_semantics": str(self.sync.pending("semantic")),
                "dds_profile": os.environ.get(dds_profile.ENV_VAR, ""),
                **{f"{t}_topic": name for t, name in self.input_topics.items()},
            }
            level, message, values = self.stats.report(
                self.uses_semantics, timeout, self.sync.stats(), extra)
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

        def close(self) -> None:
            """Stop the worker (waits for the pair in progress)."""
            with self._cond:
                self._stop = True
                self._cond.notify_all()
            self._worker.join(timeout=30.0)

    return FlowNode


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `flow_node` and `semarflow node`; returns the exit code."""
    args = list(sys.argv[1:] if argv is None else argv)
    own = args[: args.index("--ros-args")] if "--ros-args" in args else args
    if "-h" in own or "--help" in own:
        print(USAGE)
        return 0
    if own:
        print(USAGE.splitlines()[0], file=sys.stderr)
        print(f"flow_node: error: unrecognized arguments: {' '.join(own)} "
              "(ROS options go after --ros-args)", file=sys.stderr)
        return 2

    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    dds_profile.use_default_profile()  # before the first participant (docs/node.md)
    rclpy.init(args=[NODE_NAME, *args])
    node = None
    try:
        try:
            node = _make_node_class()()
        except SemarflowError as exc:
            print(f"flow_node: error: {exc}", file=sys.stderr)
            return 2
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        with contextlib.suppress(KeyboardInterrupt, ExternalShutdownException):
            executor.spin()
        return 0
    except KeyboardInterrupt:
        return 0
    finally:
        if node is not None:
            node.close()
            with contextlib.suppress(Exception):  # the context may already be shut down
                node.destroy_node()
        rclpy.try_shutdown()


__all__ = ["ERROR", "OK", "USAGE", "WARN", "Frame", "NodeConfigError", "main"]

if __name__ == "__main__":
    sys.exit(main())
