"""Demo: replay the sample driving bag through the bundled model and show the results.

1. Renders the sample bag once (a 10 Hz procedural drive with camera images, semantic
   maps and exact ground-truth flow, the same generator as `semarflow synth --bag`) into
   OUT/sample_drive/ and reuses it afterwards.
2. Replays it through the bundled SemARFlow model with `semarflow replay`'s code path,
   writing OUT/demo/ (rosbag2 MCAP: flow, flow colour, motion boundaries, inputs copied).
3. Writes OUT/demo_preview.png (per pair: image, semantics, flow, motion boundaries,
   error against ground truth) and OUT/demo_preview.gif (the sequence, animated).
4. Prints where everything is, the frames per second, and EPE / Fl against ground truth.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from . import add_model_arguments

DEMO_SEED = 1_500_000  # an evaluation-reserved seed: the bundled model never trained on it
DEMO_FRAMES = 16
DEMO_SIZE = (256, 832)
PREVIEW_ROWS = 4
TILE_SCALE = 0.5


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
    wanted = {"seed": DEMO_SEED, "frames": frames, "size": list(DEMO_SIZE)}
    if path.exists() and stamp_file.exists():
        try:
            if json.loads(stamp_file.read_text()) == wanted:
                return path
        except ValueError:
            pass
    print(f"rendering the sample bag ({frames} frames at {DEMO_SIZE[1]}x{DEMO_SIZE[0]}) "
          f"-> {path}", flush=True)
    write_synth_bag(path, DEMO_SEED, frames, DEMO_SIZE, noise=True, force=True,
                    progress=None)
    stamp_file.write_text(json.dumps(wanted))
    return path


def labeled_tile(img, label: str):
    """Half-size copy of `img` with `label` written in its top-left corner."""
    import cv2
    import numpy as np

    small = cv2.resize(np.ascontiguousarray(img), None, fx=TILE_SCALE, fy=TILE_SCALE,
                       interpolation=cv2.INTER_AREA)
    cv2.putText(small, label, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3,
                cv2.LINE_AA)
    cv2.putText(small, label, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1,
                cv2.LINE_AA)
    return small


def preview_row(result: Any) -> Any:
    """One row of the preview: image | semantics | flow | motion boundaries | error map."""
    import numpy as np

    from semarflow_core.flow_viz import error_image
    from semarflow_core.labels import colorize

    img = result.image1
    sem = colorize(result.labels1) if result.labels1 is not None else np.zeros_like(img)
    bnd = img.copy()
    bnd[result.motion_boundary] = (255, 0, 255)
    tiles = [labeled_tile(img, "image t"), labeled_tile(sem, "semantics"),
             labeled_tile(result.flow_color, "flow")]
    tiles.append(labeled_tile(bnd, "motion boundaries"))
    if result.gt_flow is not None:
        err = error_image(result.flow, result.gt_flow, result.gt_valid)
        epe = result.metrics["EPE_all"] if result.metrics else float("nan")
        tiles.append(labeled_tile(err, f"error (EPE {epe:.2f} px)"))
    return np.concatenate(tiles, axis=1)


def write_previews(results: list[Any], png: Path, gif: Path) -> None:
    """Grid PNG of a few pairs and an animated GIF of all of them (atomic writes)."""
    import cv2
    import imageio.v3 as iio
    import numpy as np

    from semarflow_core.fileutil import atomic_write

    rows = [preview_row(r) for r in results]
    pick = np.linspace(0, len(rows) - 1, min(PREVIEW_ROWS, len(rows))).round().astype(int)
    grid = np.concatenate([rows[i] for i in sorted(set(pick))], axis=0)
    with atomic_write(png) as tmp:
        cv2.imwrite(str(tmp), grid[..., ::-1])
    with atomic_write(gif) as tmp:
        iio.imwrite(tmp, np.stack(rows), extension=".gif", duration=200, loop=0)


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

    from bags.replay import replay_bag
    from semarflow_core.errors import InputError
    from semarflow_core.estimator import FlowEstimator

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
    summary = replay_bag(sample, out_bag, estimator=estimator, copy_input=True,
                         overwrite=args.force, progress=not args.no_progress,
                         keep_results=args.frames)
    png, gif = out / "demo_preview.png", out / "demo_preview.gif"
    write_previews(summary.results, png, gif)
    print()
    for line in summary.lines():
        print(line)
    mcap = sorted(out_bag.glob("*.mcap"))
    print(f"\noutput bag:  {out_bag}/ ({', '.join(p.name for p in mcap)}; open in Foxglove "
          "or `ros2 bag play`)")
    print(f"preview:     {png}")
    print(f"animation:   {gif}")
    print(f"throughput:  {summary.fps:.2f} frame pairs/s on {summary.device} "
          f"({summary.engine} {summary.precision})")
    if summary.metrics:
        m = summary.metrics
        print(f"accuracy:    EPE {m['EPE_all']:.2f} px, Fl {m['Fl_all']:.2f} % against the "
              "ground truth of the sample bag")
    return 0
