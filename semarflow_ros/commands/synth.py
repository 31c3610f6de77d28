"""Render procedural driving scenes with exact ground-truth flow.

Modes (one scene seed per pair / sequence; the same seed always gives the same files):
  semarflow synth OUT_DIR --pairs N [--seed S] [--size HxW]     flow benchmark, KITTI 2015
                                                                 layout (semarflow eval reads it)
  semarflow synth OUT_DIR --split synth-val                     the fixed evaluation split
                                                                 (200 pairs, 256x832)
  semarflow synth OUT_DIR --sequences K --length L [--seed S]   training sequences (the
                                                                 layout bag2dataset writes)
  semarflow synth --bag OUT_BAG [--length L] [--seed S]         one sequence as a rosbag2
                                                                 MCAP bag with ground truth
Seeds 1000000..1999999 are reserved for evaluation; --sequences refuses them.
--generator 2 renders the same streets with generator version 2 (more texture, thin
structures, people, ego pitch/roll/bounce, light; docs/training.md); 1 is the default.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from . import size_arg


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out_dir", nargs="?", type=Path, metavar="OUT_DIR",
                        help="output directory (benchmark or sequences)")
    parser.add_argument("--pairs", type=int, default=None, metavar="N",
                        help="benchmark: number of frame pairs (default 10; synth-val: 200)")
    parser.add_argument("--seed", type=int, default=None, metavar="S",
                        help="first scene seed; pair/sequence i uses seed S+i (default 0)")
    parser.add_argument("--size", type=size_arg, default=None, metavar="HxW",
                        help="image size (default 256x832)")
    parser.add_argument("--split", choices=("synth-val",), default=None,
                        help="write a fixed benchmark split (seeds and size are fixed)")
    parser.add_argument("--sequences", type=int, default=None, metavar="K",
                        help="write K training sequences instead of a benchmark")
    parser.add_argument("--length", type=int, default=None, metavar="L",
                        help="frames per sequence / bag (default 20, at most 100)")
    parser.add_argument("--val-fraction", type=float, default=0.0, metavar="F",
                        help="sequences: share of sequences listed as validation in meta.json")
    parser.add_argument("--bag", type=Path, default=None, metavar="OUT_BAG",
                        help="write one sequence as a rosbag2 MCAP bag (10 Hz) with "
                        "/camera/image_raw, /camera/semantic, /camera/camera_info and "
                        "/ground_truth/flow")
    parser.add_argument("--noise", choices=("auto", "on", "off"), default="auto",
                        help="exposure change + sensor noise (auto: on for --sequences, "
                        "off for benchmarks and bags)")
    parser.add_argument("--generator", type=int, choices=(1, 2, 3), default=1,
                        help="scene generator version: 1 (default, semarflow-synth-1, as "
                        "synth-val), 2 (semarflow-synth-2, more realism) or 3 "
                        "(semarflow-synth-3: generator 2 with real-camera texture and tone)")
    parser.add_argument("--jobs", type=int, default=1, metavar="N",
                        help="render in N processes (same files as with one)")
    parser.add_argument("--force", action="store_true",
                        help="replace an existing output written by this tool")
    parser.add_argument("--no-progress", action="store_true", help="no progress output")
    dom = parser.add_argument_group(
        "capture domain (with --bag; defaults = the camera and light the bundled model "
        "was trained on, see docs/training.md)")
    dom.add_argument("--focal-scale", type=float, default=1.0, metavar="F",
                     help="focal length relative to the default 0.58 x width")
    dom.add_argument("--camera-height", type=float, default=None, metavar="M",
                     help="camera mounting height above the road in metres (default 1.65)")
    dom.add_argument("--camera-pitch", type=float, default=0.0, metavar="DEG",
                     help="extra nose-down camera pitch in degrees")
    dom.add_argument("--color-cast", type=_gains, default=(1.0, 1.0, 1.0), metavar="R,G,B",
                     help="per-channel sensor gains, e.g. 1.1,1.0,0.8")
    dom.add_argument("--exposure", type=float, default=1.0, metavar="G",
                     help="overall exposure gain")
    dom.add_argument("--dusk", type=float, default=0.0, metavar="X",
                     help="dusk light from 0 (the scene's daylight) to 1 (sun at the horizon)")


def _gains(text: str) -> tuple[float, float, float]:
    try:
        gains = tuple(float(v) for v in text.split(","))
    except ValueError:
        gains = ()
    if len(gains) != 3:
        raise argparse.ArgumentTypeError(f"expected three gains R,G,B, got {text!r}")
    return gains


def capture_domain(args: argparse.Namespace):
    """The CaptureDomain the command-line options describe (training.synth.domain)."""
    from training.synth import CAMERA_HEIGHT, CaptureDomain

    height = CAMERA_HEIGHT if args.camera_height is None else args.camera_height
    return CaptureDomain(focal_scale=args.focal_scale, camera_height=height,
                         pitch_deg=args.camera_pitch, color_cast=args.color_cast,
                         exposure=args.exposure, dusk=args.dusk)


def _progress(enabled: bool, what: str):
    if not enabled:
        return None
    start = time.monotonic()

    def report(done: int, total: int) -> None:
        if done == total or done % max(1, total // 20) == 0:
            rate = done / max(time.monotonic() - start, 1e-9)
            print(f"\r{what}: {done}/{total} ({rate:.2f}/s)", end="\n" if done == total else "",
                  file=sys.stderr, flush=True)
    return report


def _check_args(args: argparse.Namespace) -> tuple[tuple[int, int], int, int]:
    """Refuse contradictory or out-of-range options; returns (size, seed, length)."""
    from semarflow_core.errors import InputError
    from training.synth import MAX_SEQUENCE_FRAMES

    if args.out_dir is None and args.bag is None:
        raise InputError("give an OUT_DIR and/or --bag OUT_BAG")
    if args.split and (args.seed is not None or args.size is not None):
        raise InputError("--split fixes the seeds and the size; do not pass --seed/--size")
    if args.split and args.sequences is not None:
        raise InputError("--split writes a benchmark; it cannot be combined with --sequences")
    if args.out_dir is None and (args.split or args.sequences is not None or args.pairs):
        raise InputError("--pairs/--split/--sequences need an OUT_DIR")
    if args.sequences is not None and args.pairs is not None:
        raise InputError("--pairs (benchmark) and --sequences are exclusive")
    for name in ("pairs", "sequences", "length", "jobs"):
        value = getattr(args, name)
        if value is not None and value < 1:
            raise InputError(f"--{name} must be >= 1, got {value}")
    if not 0.0 <= args.val_fraction <= 1.0:
        raise InputError(f"--val-fraction must be in [0, 1], got {args.val_fraction}")
    size = args.size or (256, 832)
    seed = 0 if args.seed is None else args.seed
    if seed < 0:
        raise InputError(f"--seed must be >= 0, got {seed}")
    length = args.length or 20
    if length > MAX_SEQUENCE_FRAMES:
        raise InputError(f"--length must be <= {MAX_SEQUENCE_FRAMES} (10 s at 10 Hz; the "
                         f"generated street is ~260 m long), got {length}")
    return size, seed, length


def _write_sequences(args: argparse.Namespace, seed: int, length: int,
                     size: tuple[int, int]) -> None:
    """OUT_DIR as training sequences (--sequences K), staged then moved into place."""
    from semarflow_core.fileutil import exclusive_output
    from training.synth import check_training_seeds, staged_output, write_sequences

    seeds = range(seed, seed + args.sequences)
    check_training_seeds(seeds)
    with exclusive_output(args.out_dir), staged_output(args.out_dir, args.force) as tmp:
        write_sequences(tmp, seeds, length, size, noise=args.noise != "off",
                        val_fraction=args.val_fraction,
                        progress=_progress(not args.no_progress, "frames"), jobs=args.jobs,
                        generator=args.generator)
    print(f"wrote {args.sequences} sequences x {length} frames ({size[0]}x{size[1]}) "
          f"to {args.out_dir}")


def _write_benchmark(args: argparse.Namespace, seed: int, size: tuple[int, int]) -> None:
    """OUT_DIR as a flow benchmark: --pairs N from --seed, or a fixed --split."""
    from semarflow_core.errors import InputError
    from semarflow_core.fileutil import exclusive_output
    from training.synth import SPLITS, staged_output, write_benchmark

    split = SPLITS[args.split] if args.split else None
    if split is not None:
        n = split.pairs if args.pairs is None else args.pairs
        if n > split.pairs:
            raise InputError(f"{split.name} has {split.pairs} pairs, asked for {n}")
        seeds, size = split.seeds[:n], split.size
        split_name = split.name if n == split.pairs else f"{split.name}[:{n}]"
    else:
        n = 10 if args.pairs is None else args.pairs
        seeds, split_name = range(seed, seed + n), None
    with exclusive_output(args.out_dir), staged_output(args.out_dir, args.force) as tmp:
        write_benchmark(tmp, seeds, size, noise=args.noise == "on", split=split_name,
                        progress=_progress(not args.no_progress, "pairs"), jobs=args.jobs,
                        generator=args.generator)
    print(f"wrote {n} pairs ({size[0]}x{size[1]}) to {args.out_dir}")


def run(args: argparse.Namespace) -> int:
    from semarflow_core.errors import InputError

    size, seed, length = _check_args(args)
    domain = capture_domain(args)
    if not domain.is_default and args.bag is None:
        raise InputError("the capture-domain options (--focal-scale, --camera-height, "
                         "--camera-pitch, --color-cast, --exposure, --dusk) need --bag")
    from semarflow_core.fileutil import check_outputs

    check_outputs([], [args.out_dir, args.bag], kind="dir")
    if args.bag is not None:  # before OUT_DIR is written: refuse a bag that is not ours
        from bags.writer import check_bag_output

        check_bag_output([], args.bag, args.force)

    if args.out_dir is not None:
        if args.sequences is not None:
            _write_sequences(args, seed, length, size)
        else:
            _write_benchmark(args, seed, size)
    if args.bag is not None:
        from semarflow_ros.synth_bag import write_synth_bag

        counts = write_synth_bag(args.bag, seed, length, size, args.noise == "on", args.force,
                                 _progress(not args.no_progress, "frames"), domain=domain,
                                 generator=args.generator)
        print(f"wrote {args.bag}: " + ", ".join(f"{t} {c}" for t, c in sorted(counts.items())))
    return 0
