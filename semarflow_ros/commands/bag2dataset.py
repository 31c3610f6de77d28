"""Convert bags into the sequence layout that `semarflow train` reads.

Each bag becomes one sequence: synchronized image + semantic frames (paired by header
stamp like the node) written as RGB PNG and uint8 trainId PNG (converted from labelIds
with --semantic-format labelid), index.csv with the header stamps, and meta.json naming
the source bags and topics with a deterministic train/val split by sequence.
--stride K keeps every K-th synchronized frame; --min-flow-px X drops frames whose mean
motion from the last kept frame (OpenCV DIS) is below X pixels. An interrupted run is
resumed by running the same command again.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from semarflow_core.sync import DEFAULT_MAX_FRAME_GAP_S, DEFAULT_SYNC_TOLERANCE_S

from . import (
    add_label_format_argument,
    fraction_arg,
    nonneg_float_arg,
    positive_seconds_arg,
    seconds_arg,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("paths", nargs="+", type=Path, metavar="IN_BAG... OUT_DIR",
                        help="one or more input bags, then the output directory")
    parser.add_argument("--image-topic", default="/camera/image_raw",
                        help="camera topic: sensor_msgs/Image, or CompressedImage (JPEG/PNG, "
                             "e.g. /camera/image_raw/compressed)")
    parser.add_argument("--semantic-topic", default="/camera/semantic",
                        help="label-map topic: sensor_msgs/Image, or a PNG CompressedImage; "
                             "none: camera only (all-ignore label maps written: docs/bags.md)")
    add_label_format_argument(parser, help="ids in the bag's semantic maps (written as "
                              "trainIds)")
    parser.add_argument("--stride", type=int, default=1, metavar="K",
                        help="keep every K-th synchronized frame")
    parser.add_argument("--min-flow-px", type=nonneg_float_arg, default=0.0, metavar="X",
                        help="drop frames with mean motion below X px from the last kept one")
    parser.add_argument("--val-fraction", type=fraction_arg, default=0.0, metavar="F",
                        help="share of sequences in the validation split")
    parser.add_argument("--sync-tolerance", type=seconds_arg, default=DEFAULT_SYNC_TOLERANCE_S,
                        metavar="S",
                        help="largest image/semantic stamp difference paired (seconds)")
    parser.add_argument("--max-frame-gap", type=positive_seconds_arg,
                        default=DEFAULT_MAX_FRAME_GAP_S, metavar="S",
                        help="start a new sequence (NAME.part2, ...) where consecutive frames "
                             "are further apart than this or the clock jumps back (seconds)")
    parser.add_argument("--jobs", type=int, default=1, metavar="N",
                        help="bags in parallel")
    parser.add_argument("--force", action="store_true",
                        help="write into a non-empty OUT_DIR, replacing its sequences")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from bags.to_dataset import ConvertOptions, convert_bags
    from semarflow_core.errors import InputError

    if len(args.paths) < 2:
        raise InputError("expected at least one input bag and an output directory")
    *bags, out_dir = args.paths
    opts = ConvertOptions(
        image_topic=args.image_topic,
        semantic_topic=args.semantic_topic,
        semantic_format=args.semantic_format,
        stride=args.stride,
        min_flow_px=args.min_flow_px,
        sync_tolerance_s=args.sync_tolerance,
        max_frame_gap_s=args.max_frame_gap,
    )
    summary = convert_bags(bags, out_dir, opts, val_fraction=args.val_fraction, jobs=args.jobs,
                           force=args.force, progress=not args.no_progress)
    for line in summary.lines():
        print(line)
    return 0
