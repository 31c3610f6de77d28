"""Demo: replay the sample driving bag through the bundled model and show the results.

1. Renders the sample bag once (a 10 Hz procedural drive with camera images, semantic
   maps and exact ground-truth flow, the same generator as `semarflow synth --bag`) into
   OUT/sample_drive/ and reuses it afterwards. The drive (seed DEMO_SEED, generator 2)
   was picked for flow with structure: the ego car turning at an intersection, a truck
   crossing, oncoming and turning cars, pedestrians.
2. Replays it through the bundled SemARFlow model with `semarflow replay`'s code path,
   writing OUT/demo/ (rosbag2 MCAP: flow, flow colour, motion boundaries, inputs copied).
3. Writes OUT/demo_preview.png (per pair: image, semantics, flow, motion boundaries,
   error against ground truth; flow coloured on one scale for the drive, stated in the
   legend: `semarflow_ros.demo_preview`) and OUT/demo_preview.gif (the sequence).
4. Prints where everything is, the frames per second, and EPE / Fl against ground truth.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from . import add_model_arguments

# an evaluation-reserved seed (the bundled model never trained on it) whose generator-2
# street has the ego car turning (0.11 rad/s at 3.5 m/s), a truck crossing, oncoming and
# turning cars and pedestrians in view (docs/node.md, "Demo")
DEMO_SEED = 1_502_779
DEMO_GENERATOR = 2
DEMO_FRAMES = 16
DEMO_SIZE = (256, 832)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=Path("out"), help="output directory (out/)")
    parser.add_argument("--frames", type=int, default=DEMO_FRAMES,
                        help=f"frames of the sample bag (default {DEMO_FRAMES})")
    add_model_arguments(parser, size_flag="--input-size")
    parser.add_argument("--force", action="store_true",
                        help="replace the outputs of an earlier demo in OUT (OUT/demo/, "
                             "OUT/demo_preview.png/.gif; files of yours in OUT are kept)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def ensure_sample_bag(path: Path, frames: int, progress: bool) -> Path:
    """Render the sample bag into `path` unless a matching one is there already."""
    from semarflow_ros.synth_bag import write_synth_bag

    stamp_file = path.parent / f".{path.name}.json"
    wanted = {"seed": DEMO_SEED, "generator": DEMO_GENERATOR, "frames": frames,
              "size": list(DEMO_SIZE)}
    if path.exists() and stamp_file.exists():
        try:
            if json.loads(stamp_file.read_text()) == wanted:
                return path
        except ValueError:
            pass
    print(f"rendering the sample bag ({frames} frames at {DEMO_SIZE[1]}x{DEMO_SIZE[0]}) "
          f"-> {path}", flush=True)
    write_synth_bag(path, DEMO_SEED, frames, DEMO_SIZE, noise=True, force=True,
                    progress=None, generator=DEMO_GENERATOR)
    stamp_file.write_text(json.dumps(wanted))
    return path


def _check_outputs(out: Path, force: bool) -> None:
    """Refuse (before anything is rendered) to replace an earlier demo's bag or previews
    without --force, and anything not written by semarflow even with it."""
    from bags.writer import check_bag_output
    from semarflow_core.fileutil import check_outputs, refuse_existing

    check_outputs([], [out], kind="dir")
    check_bag_output([], out / "demo", force)
    refuse_existing([out / "demo_preview.png", out / "demo_preview.gif"], force)


def run(args: argparse.Namespace) -> int:
    import torch

    from bags.replay import ReplayOptions, replay_bag
    from semarflow_core.errors import InputError
    from semarflow_core.estimator import FlowEstimator
    from semarflow_ros.demo_preview import write_previews

    if args.frames < 2:
        raise InputError(f"--frames must be >= 2, got {args.frames}")
    torch.set_num_threads(max(1, torch.get_num_threads()))
    out: Path = args.out
    _check_outputs(out, args.force)
    out.mkdir(parents=True, exist_ok=True)
    sample = ensure_sample_bag(out / "sample_drive", args.frames, not args.no_progress)
    kwargs = {"input_size": args.input_size} if args.input_size else {}
    estimator = FlowEstimator(checkpoint=args.checkpoint, device=args.device,
                              precision=args.precision, engine=args.engine,
                              refine=args.refine, **kwargs)
    out_bag = out / "demo"
    summary = replay_bag(sample, out_bag, ReplayOptions(copy_input=True), estimator=estimator,
                         overwrite=args.force, progress=not args.no_progress,
                         keep_results=args.frames)
    png, gif = out / "demo_preview.png", out / "demo_preview.gif"
    scale = write_previews(summary.results, png, gif)
    print()
    for line in summary.lines():
        print(line)
    mcap = sorted(out_bag.glob("*.mcap"))
    print(f"\noutput bag:  {out_bag}/ ({', '.join(p.name for p in mcap)}; open in Foxglove "
          "or `ros2 bag play`)")
    print(f"preview:     {png}")
    print(f"animation:   {gif}")
    print(f"flow colour: full colour at {scale:.1f} px (95th percentile of this drive's "
          "flow; legend in the preview)")
    print(f"throughput:  {summary.fps:.2f} frame pairs/s on {summary.device} "
          f"({summary.engine} {summary.precision})")
    if summary.metrics:
        m = summary.metrics
        print(f"accuracy:    EPE {m['EPE_all']:.2f} px, Fl {m['Fl_all']:.2f} % against the "
              "ground truth of the sample bag")
    return 0
