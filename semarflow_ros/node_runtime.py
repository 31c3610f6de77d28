"""What `flow_node` and `flow_lifecycle_node` share: parameters, model, topics, worker.

`FlowRuntime` is a mixin for an rclpy `Node` or `LifecycleNode`. The node classes call
its steps at the moments they need them (docs/node.md, "Managed (lifecycle) node"):

  _declare_parameters  declare every parameter with its descriptor, read the values
  _load_model          validate the values, load (and compile) the model, warm it up
  _open                create the frame stream, publishers, subscriptions, worker, timer
  _close_io            stop the worker, destroy what `_open` created (model kept)
  _release_model       drop the model

The plain node runs all of them in its constructor; the lifecycle node runs them in its
transitions. Input callbacks, inference and diagnostics live in `node_io.FlowIO`.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import InvalidTopicNameException, ParameterException
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CompressedImage, Image

from semarflow_core import pipeline
from semarflow_core.blank_maps import BlankMapModel
from semarflow_core.errors import SemarflowError
from semarflow_core.frame_stream import FrameStream, StreamSettings
from semarflow_ros import node_params
from semarflow_ros.diagnostics import NodeStats
from semarflow_ros.node_io import TRANSPORT_WARN_PERIOD_S, FlowIO

ROS_OWN_PARAMETERS = ("use_sim_time", "start_type_description_service")  # every rclpy node's
# The price of camera-only operation for the bundled model, measured on synth-val
# (docs/results.md, "Semantic input of the bundled model"): all-ignore maps against the
# true maps. The start-up warning of `semantic_source:=none` quotes it.
BLANK_MAP_COST = ("on synth-val the bundled model's EPE rises from 9.00 to 11.82 px "
                  "(+31 %) and Fl-all by 4.11 points to 36.85 % with blank maps")


class NodeConfigError(SemarflowError):
    """The node cannot start (or configure) with the given parameters."""


def descriptor(spec: node_params.ParamSpec, read_only: bool | None = None) -> ParameterDescriptor:
    """The ROS parameter descriptor of `spec`: description, range, choices, read-only
    (`read_only` overrides the spec's flag: the lifecycle node checks those itself)."""
    ro = spec.read_only if read_only is None else read_only
    d = ParameterDescriptor(description=spec.description, read_only=ro)
    if spec.choices:
        d.additional_constraints = "one of: " + ", ".join(spec.choices)
    if spec.lo is not None and isinstance(spec.default, float):
        d.floating_point_range = [FloatingPointRange(
            from_value=float(spec.lo), to_value=float(spec.hi), step=0.0)]
    elif spec.lo is not None:
        d.integer_range = [IntegerRange(
            from_value=int(spec.lo), to_value=int(spec.hi), step=max(spec.step, 1))]
    return d


class FlowRuntime(FlowIO):
    """Mixin with the node's life-cycle steps (module docstring); `self` is a Node."""

    estimator: Any = None
    values: dict[str, Any]

    # ------------------------------------------------------------ parameters
    def _declare_parameters(self, read_only: bool | None = None) -> dict[str, Any]:
        """Declare every parameter with its descriptor (a given value wins); unknown
        given parameters are named in a warning. Raises NodeConfigError for a value of
        the wrong type (or none: ROS 2 cannot type an empty list `[]`)."""
        # the overrides of -p / --params-file, as rclpy's own declare_parameter reads them
        given = dict(self._parameter_overrides)
        try:
            for spec in node_params.PARAMS:
                if spec.name in given and given[spec.name].type_ == Parameter.Type.NOT_SET:
                    raise NodeConfigError(
                        f"invalid parameter: {spec.name} has no value (an empty list [] "
                        f"has no type in ROS 2); default {spec.default!r}")
                self.declare_parameter(spec.name, spec.default, descriptor(spec, read_only))
        except (ParameterException, ValueError, TypeError) as exc:
            raise NodeConfigError(f"invalid parameter: {exc}") from None
        unknown = sorted(set(given) - set(node_params.SPECS) - set(ROS_OWN_PARAMETERS))
        if unknown:
            self.get_logger().warning(f"ignoring unknown parameters: {', '.join(unknown)}")
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        return self._current_values()

    def _current_values(self) -> dict[str, Any]:
        return {p.name: self.get_parameter(p.name).value for p in node_params.PARAMS}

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
        if getattr(self, "stream", None) is not None:
            self.stream.configure(values["sync_tolerance"], values["max_frame_gap"])
        self.values = values

    @staticmethod
    def _output_options(values: dict[str, Any]) -> pipeline.OutputOptions:
        return pipeline.OutputOptions(node_params.boundary_settings(values),
                                      occlusion=bool(values["publish_occlusion"]))

    # ------------------------------------------------------------ model
    def _load_model(self, values: dict[str, Any]) -> None:
        """Validate `values`, then load the model (the engine's export/compile cache
        included) and warm it up. Raises NodeConfigError."""
        problems = node_params.check_all(values)
        if problems:
            raise NodeConfigError("invalid parameters: " + "; ".join(problems))
        self.values = values
        self.options = self._output_options(values)
        from semarflow_core.estimator import FlowEstimator  # imports torch: after checks

        v = values
        try:
            estimator = FlowEstimator(
                checkpoint=v["checkpoint"] or None, device=v["device"],
                precision=v["precision"], input_size=node_params.network_size(v),
                label_format="trainid", engine=v["engine"], refine=v["refine"])
        except SemarflowError as exc:
            raise NodeConfigError(f"cannot load the model: {exc}") from None
        except (RuntimeError, ValueError, OSError) as exc:  # e.g. CUDA unavailable
            raise NodeConfigError(
                f"cannot load the model on device {v['device']!r}: {exc}") from None
        self.estimator = estimator
        self.model = BlankMapModel(estimator)
        self.uses_semantics = bool(estimator.uses_semantics)
        # the model takes label maps and they come from a topic (not camera-only)
        self.subscribes_semantic = self.uses_semantics and v["semantic_source"] == "topic"
        h, w = estimator.input_size
        img = np.zeros((h, w, 3), np.uint8)
        self.model.estimate(img, img)  # warm-up: the first real frame is not slow

    def _release_model(self) -> None:
        self.estimator = self.model = None

    def input_mode(self) -> str:
        """One line: what the node subscribes and how boundaries are gated."""
        if self.subscribes_semantic:
            return "image + semantic input"
        if self.uses_semantics:
            return ("camera only (semantic_source none): blank label maps, motion "
                    "boundaries ungated")
        return "image only (checkpoint takes no semantics; boundaries ungated)"

    def warn_camera_only(self) -> None:
        """The start-up warning of `semantic_source:=none` with the measured cost."""
        if self.uses_semantics and not self.subscribes_semantic:
            self.get_logger().warning(
                "semantic_source is none: the model runs on blank label maps and "
                f"motion_boundary is ungated; {BLANK_MAP_COST} (docs/results.md); a "
                "segmentation topic gives more precise flow")

    # ------------------------------------------------------------ topics
    def _open(self) -> None:
        """Create the frame stream, publishers, subscriptions, worker and diagnostics
        timer (the model is loaded). Raises NodeConfigError for a bad topic name."""
        v = self.values
        self.stats = NodeStats()
        self._warned: dict[str, tuple[float, int]] = {}
        self.stream = FrameStream(StreamSettings(
            v["sync_tolerance"], v["queue_size"], v["max_frame_gap"],
            semantic=self.subscribes_semantic))
        self._opened_s = time.monotonic()
        self._bridging = False
        depth = int(v["queue_size"])
        reliability = (ReliabilityPolicy.RELIABLE if v["qos_reliability"] == "reliable"
                       else ReliabilityPolicy.BEST_EFFORT)
        sub_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                             reliability=reliability, durability=DurabilityPolicy.VOLATILE)
        # REP 2003: publish reliable (matches every subscriber), subscribe as sensor data.
        pub_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=min(depth, 5),
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
        self._entities: list[tuple[str, Any]] = []
        try:
            self.pub_flow = self._publisher(Image, "flow", pub_qos)
            self.pub_color = self._publisher(Image, "flow_color", pub_qos)
            self.pub_boundary = self._publisher(Image, "motion_boundary", pub_qos)
            self.pub_occlusion = self._publisher(Image, "occlusion", pub_qos)
            self.pub_diag = self._publisher(DiagnosticArray, "/diagnostics", 10)
            # the label-map subscription first: the executor serves ready subscriptions in
            # creation order, so a frame's map is handled before its image (which the
            # semantic fallback would otherwise bridge when the map stream just resumed)
            sem = (self._subscribe("semantic", self._on_semantic, sub_qos)
                   if self.subscribes_semantic else None)
            self.input_topics = {"image": self._subscribe("image", self._on_image, sub_qos)}
            if sem is not None:
                self.input_topics["semantic"] = sem
        except InvalidTopicNameException as exc:
            self._destroy_entities()
            raise NodeConfigError(f"invalid topic name: {exc}") from None
        self._job: tuple[pipeline.FramePair, pipeline.OutputOptions] | None = None
        self._cond = threading.Condition()
        self._stop = False
        self._worker = threading.Thread(target=self._work, name="flow_worker", daemon=True)
        self._worker.start()
        self._entities.append(("timer", self.create_timer(1.0, self._publish_diagnostics)))

    def _publisher(self, msg_type: Any, topic: str, qos: Any) -> Any:
        pub = self.create_publisher(msg_type, topic, qos)
        self._entities.append(("publisher", pub))
        return pub

    def _subscribe(self, topic: str, callback: Any, qos: QoSProfile) -> str:
        """Subscribe `topic` raw, or `<resolved topic>/compressed` as image_transport
        names it (so `-r image:=/cam/image_raw` gives /cam/image_raw/compressed)."""
        if self.values[f"{topic}_transport"] == "compressed":
            name, msg_type = self.resolve_topic_name(topic) + "/compressed", CompressedImage
        else:
            name, msg_type = topic, Image
        sub = self.create_subscription(msg_type, name, callback, qos,
                                       event_callbacks=self._qos_events(topic))
        self._entities.append(("subscription", sub))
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

    def _close_io(self) -> None:
        """Stop the worker (waits for the pair in progress) and destroy the topics."""
        if getattr(self, "_worker", None) is not None:
            with self._cond:
                self._stop = True
                self._cond.notify_all()
            self._worker.join(timeout=30.0)
            self._worker = None
        self._destroy_entities()
        self.stream = None

    def _destroy_entities(self) -> None:
        for kind, entity in reversed(getattr(self, "_entities", [])):
            getattr(self, f"destroy_{kind}")(entity)
        self._entities = []
