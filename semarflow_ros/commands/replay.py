"""Run the flow model over a recorded bag (MCAP / sqlite3 rosbag2, or ROS 1) and write
the results to a new bag.

Images and semantic maps are paired by header stamp exactly as the live node pairs them;
each synchronized frame is compared with the previous one, and the outputs

  /semarflow/flow (32FC2)  /semarflow/flow_color (rgb8)  /semarflow/motion_boundary (mono8)
  /semarflow/occlusion (mono8, with --occlusion)

carry the current frame's header and the input image's bag time. With --copy-input the
input topics are copied too, so the output plays back as one recording. If the bag has
/ground_truth/flow, EPE / Fl against it are printed and stored in OUT_BAG/semarflow_metrics.json.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from semarflow_core.sync import DEFAULT_MAX_FRAME_GAP_S, DEFAULT_SYNC_TOLERANCE_S

from . import add_label_format_argument, add_model_arguments, positive_seconds_arg, seconds_arg


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("in_bag", type=Path, help="input bag (rosbag2 directory or ROS 1 .bag)")
    parser.add_argument("out_bag", type=Path, help="output bag directory (must not exist)")
    parser.add_argument("--image-topic", default="/camera/image_raw",
                        help="camera topic: sensor_msgs/Image, or CompressedImage (JPEG/PNG, "
                             "e.g. /camera/image_raw/compressed)")
    parser.add_argument("--semantic-topic", default="/camera/semantic",
                        help="label-map topic: sensor_msgs/Image, or a PNG CompressedImage; "
                             "none: camera only (all-ignore label maps, ungated motion "
                             "boundaries, less precise flow: docs/node.md)")
    parser.add_argument("--gt-topic", default=None,
                        help="ground-truth flow topic for EPE / Fl (default /ground_truth/flow, "
                             "used when present; a topic given here must be in the bag)")
    add_label_format_argument(parser, help="label ids in the semantic topic (Cityscapes "
                              "trainIds or labelIds)")
    add_model_arguments(parser, size_flag="--input-size")
    parser.add_argument("--copy-input", action="store_true",
                        help="copy every input topic into the output bag")
    parser.add_argument("--occlusion", action="store_true",
                        help="also write /semarflow/occlusion (needs a backward pass)")
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    parser.add_argument("--start", type=seconds_arg, default=None, metavar="S",
                        help="start S seconds after the beginning of the bag")
    parser.add_argument("--end", type=seconds_arg, default=None, metavar="S",
                        help="stop S seconds after the beginning of the bag")
    parser.add_argument("--sync-tolerance", type=seconds_arg, default=DEFAULT_SYNC_TOLERANCE_S,
                        metavar="S",
                        help="largest image/semantic stamp difference paired (seconds)")
    parser.add_argument("--max-frame-gap", type=positive_seconds_arg,
                        default=DEFAULT_MAX_FRAME_GAP_S, metavar="S",
                        help="do not pair frames further apart than this (seconds)")
    parser.add_argument("--force", action="store_true", help="replace OUT_BAG if it exists")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from bags.reader import BagReader
    from bags.writer import check_bag_output

    BagReader(args.in_bag)  # a missing path or a directory that is no bag fails fast
    check_bag_output([args.in_bag], args.out_bag, args.force)  # before the model loads

    import torch

    from bags.replay import ReplayOptions, replay_bag

    torch.set_num_threads(max(1, min(torch.get_num_threads(), 8)))
    opts = ReplayOptions(
        checkpoint=args.checkpoint, device=args.device, precision=args.precision,
        input_size=args.input_size, engine=args.engine, refine=args.refine,
        image_topic=args.image_topic, semantic_topic=args.semantic_topic,
        gt_topic=args.gt_topic, semantic_format=args.semantic_format,
        sync_tolerance_s=args.sync_tolerance, max_frame_gap_s=args.max_frame_gap,
        start_s=args.start, end_s=args.end, storage=args.storage,
        copy_input=args.copy_input, occlusion=args.occlusion)
    summary = replay_bag(args.in_bag, args.out_bag, opts, overwrite=args.force,
                         progress=not args.no_progress)
    for line in summary.lines():
        print(line)
    return 0
