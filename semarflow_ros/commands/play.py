"""Publish a bag's messages to live ROS 2 topics with the recorded timing, so `flow_node`
can be tried on a recording without the `ros2` command line tools.

The stored bytes are published unchanged; gaps between messages follow their bag times,
scaled by --rate (2 = twice as fast). Publishers are reliable with depth 10, which
best-effort (sensor-data) subscribers also accept. Unless FASTRTPS_DEFAULT_PROFILES_FILE
is set, the shipped Fast DDS profile for large images is used (docs/node.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from . import positive_float_arg, seconds_arg


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("in_bag", type=Path, help="rosbag2 bag (MCAP or sqlite3)")
    parser.add_argument("--rate", type=positive_float_arg, default=1.0,
                        help="playback speed factor")
    parser.add_argument("--loop", action="store_true", help="start again at the end")
    parser.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics")
    parser.add_argument("--start", type=seconds_arg, default=None, metavar="S",
                        help="start S seconds after the beginning of the bag")
    parser.add_argument("--delay", type=seconds_arg, default=0.0, metavar="S",
                        help="wait S seconds before the first message (discovery)")
    parser.add_argument("--wait-for-subscribers", type=seconds_arg, default=0.0, metavar="S",
                        help="wait up to S seconds until every topic has a subscriber")
    parser.add_argument("--clock", action="store_true", help="also publish /clock (bag time)")
    parser.add_argument("--quiet", action="store_true", help="no summary")


def run(args: argparse.Namespace) -> int:
    from semarflow_ros.dds_profile import use_default_profile
    from semarflow_ros.play import play_bag

    use_default_profile()  # before rclpy creates a participant (docs/node.md)
    summary = play_bag(
        args.in_bag,
        rate=args.rate,
        loop=args.loop,
        topics=args.topics,
        delay_s=args.delay,
        start_s=args.start,
        wait_for_subscribers_s=args.wait_for_subscribers,
        clock=args.clock,
    )
    if not args.quiet:
        for line in summary.lines():
            print(line)
    return 0
