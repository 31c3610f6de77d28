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

With `semantic_source:=none` a model with semantic input runs on `image` alone (blank
label maps, ungated boundaries). `flow_lifecycle_node` is the same node as a managed
(lifecycle) node. Frames go through `semarflow_core.pipeline`, the code `semarflow
replay` and `semarflow bag2dataset` run on bags: decode (labelIds to trainIds),
synchronize, pair gate (gap, clock jump, resolution change), `process_pair` (flow,
colour, boundaries, occlusion). Parameters are validated in the on-set callback and
applied in the post-set callback. The steps are in `node_runtime`, the data path
(callbacks, worker, diagnostics) in `node_io`.
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
import tempfile
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from semarflow_core.errors import SemarflowError
from semarflow_ros import dds_profile, node_params
from semarflow_ros.diagnostics import ERROR, OK, WARN
from semarflow_ros.node_runtime import FlowRuntime, NodeConfigError

NODE_NAME = "flow_node"
USAGE = f"""usage: flow_node [-h] [--ros-args [ROS_ARGS ...]]

SemARFlow ROS 2 node: subscribes `image` (+ `semantic`), publishes `flow` (32FC2),
`flow_color` (rgb8), `motion_boundary` (mono8), `occlusion` (mono8) and /diagnostics.
`flow_lifecycle_node` is the same node as a managed (lifecycle) node.

examples:
  flow_node --ros-args -r image:=/camera/image_raw -r semantic:=/camera/semantic
  flow_node --ros-args -r image:=/camera/image_raw -p semantic_source:=none
  flow_node --ros-args -r __ns:=/front -p input_height:=384 -p input_width:=1216
  flow_node --ros-args -p publish_occlusion:=true
  flow_node --ros-args --params-file config/flow_node.yaml

parameters (set with -p NAME:=VALUE):
{node_params.help_text()}
"""


class FlowNode(FlowRuntime, Node):
    """The flow node; see the module docstring. Every step runs at construction."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        try:
            self._start()
        except BaseException:
            # a node that fails to start releases its ROS entities now, while the context
            # is up, not at interpreter exit after `rclpy.try_shutdown()`
            with contextlib.suppress(Exception):
                self.close()
            with contextlib.suppress(Exception):
                self.destroy_node()
            raise

    def _start(self) -> None:
        """Check the parameters, load the model, then create the topics and the worker."""
        self.values = self._declare_parameters()
        self._load_model(self.values)
        self._open()
        self.get_logger().info(
            f"ready: {self.estimator.describe()} (engine, precision, device, network "
            f"input, threads), {self.input_mode()}")
        self.warn_camera_only()

    def close(self) -> None:
        """Stop the worker (waits for the pair in progress) and destroy the topics."""
        self._close_io()


def ros_init_error(exc: Exception) -> str:
    """One line from rcl's argument-parsing error (the C source locations dropped)."""
    text = " ".join(str(exc).split())
    text = re.sub(r",? at /\S+:\d+", "", text).strip()
    text = text.replace("failed to initialize rcl: ", "").replace(". Error: error not set", "")
    if type(exc).__name__ == "UnknownROSArgsError":
        text = f"unknown ROS arguments {text}"
    return f"invalid ROS arguments: {text}"


class _Captured:
    """What a `quiet_stderr` block wrote to file descriptor 2."""

    def __init__(self) -> None:
        self.text = ""

    def read(self) -> str:
        return self.text


@contextlib.contextmanager
def quiet_stderr() -> Iterator[_Captured]:
    """Capture file descriptor 2 (C libraries log there) for the block."""
    captured = _Captured()
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield captured
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            captured.text = tmp.read().decode("utf-8", "replace")


def run_node(prog: str, usage: str, make_node: Callable[[], Any],
             argv: Sequence[str] | None = None) -> int:
    """Parse the command line, init rclpy, build the node with `make_node` and spin it.

    Bad ROS arguments and parameters end in one line `PROG: error: ...` and exit 2
    (docs/data_safety.md); SIGINT/SIGTERM end in exit 0."""
    args = list(sys.argv[1:] if argv is None else argv)
    own = args[: args.index("--ros-args")] if "--ros-args" in args else args
    if "-h" in own or "--help" in own:
        print(usage)
        return 0
    if own:
        print(usage.splitlines()[0], file=sys.stderr)
        print(f"{prog}: error: unrecognized arguments: {' '.join(own)} "
              "(ROS options go after --ros-args)", file=sys.stderr)
        return 2

    dds_profile.use_default_profile()  # before the first participant (docs/node.md)
    try:
        with quiet_stderr() as captured:
            rclpy.init(args=[prog, *args])
    except Exception as exc:  # RCLError / UnknownROSArgsError from rcl's argument parser
        # rcl's own "Failed to parse global arguments" log line is dropped: one line
        print(f"{prog}: error: {ros_init_error(exc)}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    sys.stderr.write(captured.read())  # a successful init's warnings, if any
    node = None
    try:
        try:
            node = make_node()
        except SemarflowError as exc:
            print(f"{prog}: error: {exc}", file=sys.stderr)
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


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `flow_node` and `semarflow node`; returns the exit code."""
    return run_node(NODE_NAME, USAGE, FlowNode, argv)


__all__ = ["ERROR", "OK", "USAGE", "WARN", "FlowNode", "NodeConfigError", "main", "run_node"]

if __name__ == "__main__":
    sys.exit(main())
