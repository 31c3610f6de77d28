"""`flow_lifecycle_node`: `flow_node` as a managed (rclpy.lifecycle) node.

The same parameters, topics and outputs as `flow_node` (docs/node.md), brought up by a
lifecycle manager (Nav2's lifecycle_manager, Autoware's, `ros2 lifecycle set`):

  configure   validate the parameters, load and compile the model (engine cache included)
  activate    create the subscriptions, publishers and /diagnostics; flow from now on
  deactivate  destroy them (no flow, no subscription), the model stays loaded
  cleanup     release the model (back to unconfigured)
  shutdown    all of the above

A failed transition (bad parameter, unloadable model) goes to ErrorProcessing with the
reason in the log; the node then returns to unconfigured, where the parameters the
plain node reads only at start (model, QoS, transports, semantic_source) may be set
before the next configure. Parameters of the wrong type end the process at start in
one line and exit 2, as `flow_node` does.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter

from semarflow_ros import node_params
from semarflow_ros.flow_node import USAGE as NODE_USAGE
from semarflow_ros.flow_node import run_node
from semarflow_ros.node_runtime import FlowRuntime, NodeConfigError

NODE_NAME = "flow_node"  # the same node name: remappings and parameter files carry over
PROG = "flow_lifecycle_node"
USAGE = (NODE_USAGE.replace("usage: flow_node", f"usage: {PROG}", 1)
         .replace("SemARFlow ROS 2 node:", "SemARFlow ROS 2 managed (lifecycle) node:", 1)
         .replace("`flow_lifecycle_node` is the same node as a managed (lifecycle) node.",
                  "`flow_node` is the same node, unmanaged (active from the start).", 1)
         .replace("\n  flow_node ", f"\n  {PROG} ")
         + "\nlifecycle: configure loads the model, activate starts the topics, deactivate "
           "stops them,\ncleanup releases the model (docs/node.md).\n")
RESTART_PARAMS = tuple(p.name for p in node_params.PARAMS if p.read_only)

Return = TransitionCallbackReturn


class FlowLifecycleNode(FlowRuntime, LifecycleNode):
    """The flow node as a lifecycle node (module docstring)."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self.configured = False
        self.active = False
        # read-only parameters are checked here instead: settable while unconfigured
        self.values = self._declare_parameters(read_only=False)
        self.get_logger().info("unconfigured: waiting for the configure transition")

    # ------------------------------------------------------------ parameters
    def _validate_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Refuse invalid values, and start-time parameters while configured."""
        fixed = sorted(p.name for p in params if p.name in RESTART_PARAMS
                       and p.value != self.values.get(p.name))
        if self.configured and fixed:
            return SetParametersResult(successful=False, reason=(
                f"{', '.join(fixed)} take effect at configure: deactivate and clean up "
                "the node first"))
        return super()._validate_parameters(params)

    # ------------------------------------------------------------ transitions
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self._load_model(self._current_values())
        except Exception as exc:  # NodeConfigError, or anything the engine raises
            reason = str(exc) if isinstance(exc, NodeConfigError) else (
                f"{type(exc).__name__}: {exc}")
            self._failure = f"configure failed: {reason}"
            self.get_logger().error(self._failure)
            return Return.ERROR
        self.configured = True
        self.get_logger().info(
            f"configured: {self.estimator.describe()} (engine, precision, device, network "
            f"input, threads), {self.input_mode()}")
        self.warn_camera_only()
        return Return.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self._open()
        except NodeConfigError as exc:
            self._failure = f"activate failed: {exc}"
            self.get_logger().error(self._failure)
            return Return.ERROR
        self.active = True
        self.get_logger().info(f"active: subscribed {', '.join(self.input_topics.values())}")
        return Return.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._close_io()
        self.active = False
        self.get_logger().info("inactive: topics stopped, model kept")
        return Return.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release_model()
        self.configured = False
        self.get_logger().info("unconfigured: model released")
        return Return.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.close()
        return Return.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """ErrorProcessing: release everything and go back to unconfigured."""
        self.close()
        self.get_logger().error(
            f"error processing ({getattr(self, '_failure', 'transition failed')}): "
            "back to unconfigured; fix the parameters and configure again")
        return Return.SUCCESS

    def close(self) -> None:
        """Stop the topics and release the model (any state)."""
        self._close_io()
        self._release_model()
        self.active = self.configured = False


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `flow_lifecycle_node` and `semarflow node --lifecycle`."""
    return run_node(PROG, USAGE, FlowLifecycleNode, argv)


if __name__ == "__main__":
    sys.exit(main())
