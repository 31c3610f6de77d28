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

Frames go through `semarflow_core.pipeline`, the code `semarflow replay` and `semarflow
bag2dataset` run on bags: decode (labelIds to trainIds), synchronize, pair gate (gap,
clock jump, resolution change), `process_pair` (flow, colour, boundaries, occlusion).
Parameters are validated in the on-set callback and applied in the post-set callback.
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
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CompressedImage, Image

from semarflow_core import image_msg, pipeline
from semarflow_core.errors import InputError, SemarflowError
from semarflow_core.sync import StampSynchronizer, SyncedPair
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
ROS_OWN_PARAMETERS = ("use_sim_time", "start_type_description_service")  # every rclpy node's


class NodeConfigError(SemarflowError):
    """The node cannot start with the given parameters."""


def descriptor(spec: node_params.ParamSpec) -> ParameterDescriptor:
    """The ROS parameter descriptor of `spec`: description, range, choices, read-only."""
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


class FlowNode(Node):
    """The flow node; see the module docstring. Frames go through
    `semarflow_core.pipeline`, as in `semarflow replay`."""

    def __init__(self, **node_kwargs: Any) -> None:
        # overrides are declared first so that unknown ones can be named (then dropped)
        super().__init__(NODE_NAME, automatically_declare_parameters_from_overrides=True,
                         **node_kwargs)
        try:
            self._start()
        except BaseException:
            # a node that fails to start releases its ROS entities now, while the context
            # is up, not at interpreter exit after `rclpy.try_shutdown()`
            with contextlib.suppress(Exception):
                self.destroy_node()
            raise

    def _start(self) -> None:
        """Check the parameters, load the model, then create the topics and the worker."""
        self.stats = NodeStats()
        self._warned: dict[str, tuple[float, int]] = {}
        self.values = self._declare_parameters()
        self.options = self._output_options(self.values)

        from semarflow_core.estimator import FlowEstimator  # imports torch: after checks

        v = self.values
        try:
            self.estimator = FlowEstimator(
                checkpoint=v["checkpoint"] or None, device=v["device"],
                precision=v["precision"], input_size=node_params.network_size(v),
                label_format="trainid", engine=v["engine"], refine=v["refine"])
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
        self.gate = pipeline.PairGate(v["max_frame_gap"])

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
        # as ROS 2's parameter demos: validate when set, apply once set
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        self._job: tuple[pipeline.FramePair, pipeline.OutputOptions] | None = None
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

    def _declare_parameters(self) -> dict[str, Any]:
        """Declare every parameter with its descriptor (keeping a given value) and check
        the set; unknown given parameters are named in a warning and undeclared."""
        given = set(self.list_parameters([], 0).names)
        try:
            for spec in node_params.PARAMS:
                if spec.name in given:  # declared from the override: again, with a descriptor
                    self.undeclare_parameter(spec.name)
                self.declare_parameter(spec.name, spec.default, descriptor(spec))
        except ParameterException as exc:
            raise NodeConfigError(f"invalid parameter: {exc}") from None
        values = {p.name: self.get_parameter(p.name).value for p in node_params.PARAMS}
        problems = node_params.check_all(values)
        if problems:
            raise NodeConfigError("invalid parameters: " + "; ".join(problems))
        unknown = sorted(given - set(node_params.SPECS) - set(ROS_OWN_PARAMETERS))
        if unknown:
            self.get_logger().warning(f"ignoring unknown parameters: {', '.join(unknown)}")
            for name in unknown:
                self.undeclare_parameter(name)
        return values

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
    @staticmethod
    def _output_options(values: dict[str, Any]) -> pipeline.OutputOptions:
        return pipeline.OutputOptions(node_params.boundary_settings(values),
                                      occlusion=bool(values["publish_occlusion"]))

    def _validate_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """On-set callback: refuse the whole request if any value is invalid."""
        new = {p.name: p.value for p in params if p.name in node_params.SPECS}
        problems = node_params.check_all(new)
        if problems:
            return SetParametersResult(successful=False, reason="; ".join(problems))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params: list[Parameter]) -> None:
        """Post-set callback: the new values take effect from the next frame pair."""
        values = {**self.values,
                  **{p.name: p.value for p in params if p.name in node_params.SPECS}}
        self.options = self._output_options(values)
        self.sync.configure(values["sync_tolerance"], values["max_frame_gap"])
        self.gate.configure(values["max_frame_gap"])
        self.values = values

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
        self._add("image", stamp, frame)

    def _on_semantic(self, msg: Image | CompressedImage) -> None:
        stamp = stamp_ns(msg)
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
        self._add("semantic", stamp, pipeline.LabelMap(labels, time.perf_counter()))

    def _add(self, topic: str, stamp: int, item: Any) -> None:
        before = self.sync.resets
        pairs = self.sync.add(topic, stamp, item)
        if self.sync.last_rejected:
            self._bad("out_of_order", self.sync.last_rejected)
        if self.sync.resets != before:
            self.gate.reset()
            self._reset("time jumped backwards")
        for pair in pairs:
            self._on_synced(pair)

    def _reset(self, why: str) -> None:
        self.stats.count("resets")
        self.get_logger().info(f"frame pair reset: {why}; no flow for this frame")

    def _on_synced(self, synced: SyncedPair) -> None:
        try:
            frame = pipeline.join(synced)
        except InputError as exc:
            self._bad("size_mismatch", str(exc))
            return
        self.stats.count("pairs")
        pair, broken = self.gate.push(frame)  # the frame starts the next pair either way
        if broken is not None:
            self._reset(broken.reason)
        if pair is None:
            return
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
        out = pipeline.process_pair(self.estimator, pair, options)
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
    def _publish_diagnostics(self) -> None:
        timeout = max(1.0, float(self.values["max_frame_gap"]))
        extra = {
            "device": str(self.estimator.device),
            "precision": str(self.estimator.precision),
            "engine": str(self.estimator.engine),
            "refine": str(self.estimator.refine),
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

    dds_profile.use_default_profile()  # before the first participant (docs/node.md)
    rclpy.init(args=[NODE_NAME, *args])
    node = None
    try:
        try:
            node = FlowNode()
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


__all__ = ["ERROR", "OK", "USAGE", "WARN", "FlowNode", "NodeConfigError", "main"]

if __name__ == "__main__":
    sys.exit(main())
