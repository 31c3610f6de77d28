"""Run the ROS 2 flow node (the same program as `flow_node` / `ros2 run semarflow_ros flow_node`).

ROS arguments follow `--ros-args`, e.g.
  semarflow node --ros-args -r image:=/camera/image_raw -p input_width:=1216
  semarflow node --lifecycle --ros-args -r image:=/camera/image_raw
(`--lifecycle`: the managed node, the same program as `flow_lifecycle_node`.)
Run `flow_node --help` for the parameter list.
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """`--ros-args` and everything after it go to ROS unchanged."""
    parser.add_argument("--lifecycle", action="store_true",
                        help="run the managed (lifecycle) node: configure loads the model, "
                             "activate starts the topics (docs/node.md)")
    parser.add_argument("--ros-args", dest="ros_args", nargs=argparse.REMAINDER, default=None,
                        metavar="ROS_ARGS",
                        help="ROS 2 arguments: remappings (-r), parameters (-p), --params-file")


def run(args: argparse.Namespace) -> int:
    """Start the node; returns its exit code (0 on SIGINT/SIGTERM, 2 on bad parameters)."""
    if args.lifecycle:
        from semarflow_ros.flow_lifecycle_node import main
    else:
        from semarflow_ros.flow_node import main

    return main([] if args.ros_args is None else ["--ros-args", *args.ros_args])
