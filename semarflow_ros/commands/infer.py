"""Estimate optical flow for one image pair (+ their semantic maps) and write it.

IMG1 and IMG2 are RGB images of the same size (any size: they are resized to the
network size and the flow is scaled back to input pixels). SEM1 and SEM2 are label maps
of the same size (PNG or .npy; Cityscapes trainIds, 255 = ignore, or labelIds with
`--label-format labelid`); they may be left out only for models without semantic input.
FLOW (and --backward) are written by extension: .flo, .png (KITTI 16-bit) or .npy
(float32 H x W x 2).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from semarflow_core.errors import InputError

from . import add_label_format_argument, add_model_arguments


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("img1", type=Path, help="first RGB image")
    parser.add_argument("img2", type=Path, help="second RGB image")
    parser.add_argument("sem1", type=Path, nargs="?", help="label map of the first image")
    parser.add_argument("sem2", type=Path, nargs="?", help="label map of the second image")
    parser.add_argument("--out", type=Path, required=True, metavar="FLOW",
                        help="output flow IMG1 -> IMG2 (.flo, .png or .npy)")
    parser.add_argument("--color", type=Path, metavar="PNG", help="also write a colour image")
    parser.add_argument("--backward", type=Path, metavar="FLOW",
                        help="also write the backward flow IMG2 -> IMG1")
    parser.add_argument("--force", action="store_true",
                        help="replace output files that exist already (only the files named)")
    add_label_format_argument(parser, "--label-format",
                              help="ids in SEM1 / SEM2: Cityscapes trainIds (0-18) or "
                                   "labelIds (0-33); 255 = ignore")
    add_model_arguments(parser)


def read_rgb(path: Path) -> np.ndarray:
    """H x W x 3 uint8 RGB from any image file Pillow reads: 8/16-bit grey, RGB, RGBA,
    palette; the size is checked from the header first (`semarflow_core.image_io`)."""
    from semarflow_core.image_io import read_rgb as read

    return read(path)


def read_label_map(path: Path, label_format: str | None = None) -> np.ndarray:
    """H x W uint8/uint16 label map from a PNG (grey or palette indices) or .npy; with
    `label_format` its values are checked (`semarflow_core.labels.validate_label_map`)."""
    from semarflow_core.image_io import open_image

    try:
        if path.suffix.lower() == ".npy":
            from semarflow_core.image_io import load_npy

            arr = load_npy(path, "label map")
        else:
            with open_image(path, "label map") as im:
                if im.mode not in ("L", "P", "I", "I;16", "I;16B", "I;16L", "I;16N"):
                    raise InputError(f"{path}: a label map must be a single-channel image "
                                     f"(grey or palette), got mode {im.mode}")
                arr = np.asarray(im)
    except FileNotFoundError:
        raise InputError(f"label map not found: {path}") from None
    except (OSError, ValueError, SyntaxError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(f"cannot read label map {path}: {' '.join(str(exc).split())}") from None
    if not np.issubdtype(arr.dtype, np.integer) or arr.ndim != 2:
        raise InputError(f"{path}: label map must be a 2-D integer array, got "
                         f"{arr.shape} {arr.dtype}")
    if arr.size and (arr.min() < 0 or arr.max() > 65535):
        raise InputError(f"{path}: label values out of range 0..65535 "
                         f"({int(arr.min())}..{int(arr.max())})")
    if label_format is not None:
        from semarflow_core.labels import validate_label_map

        validate_label_map(arr, label_format, source=str(path), hint="--label-format labelid")
    return arr.astype(np.uint16 if arr.max(initial=0) > 255 else np.uint8)


def _check_out(path: Path) -> None:
    from semarflow_core.flow_io import FLOW_EXTENSIONS

    if path.suffix.lower() not in FLOW_EXTENSIONS:
        raise InputError(f"{path}: unknown flow file type {path.suffix or '(none)'!r}; "
                         "use .flo, .png (KITTI) or .npy")


def run(args: argparse.Namespace) -> int:
    for out in (args.out, args.backward):
        if out is not None:
            _check_out(out)
    if args.color is not None and args.color.suffix.lower() != ".png":
        raise InputError(f"--color must be a .png file, got {args.color}")
    if (args.sem1 is None) != (args.sem2 is None):
        raise InputError("give both SEM1 and SEM2 (or neither, for models without semantics)")
    from semarflow_core.fileutil import check_outputs, check_writable, refuse_existing

    check_outputs([args.img1, args.img2, args.sem1, args.sem2, args.checkpoint],
                  [args.out, args.backward, args.color])
    refuse_existing([args.out, args.backward, args.color], args.force)
    check_writable([args.out, args.backward, args.color])  # before the model runs
    img1, img2 = read_rgb(args.img1), read_rgb(args.img2)
    lab1 = read_label_map(args.sem1, args.label_format) if args.sem1 else None
    lab2 = read_label_map(args.sem2, args.label_format) if args.sem2 else None

    from semarflow_core.estimator import FlowEstimator
    from semarflow_core.flow_io import write_flow

    est = FlowEstimator(args.checkpoint, device=args.device, precision=args.precision,
                        input_size=args.size, label_format=args.label_format,
                        engine=args.engine, refine=args.refine)
    if est.uses_semantics and lab1 is None:
        raise InputError(f"the {est.config.name} model needs semantic maps: "
                         "semarflow infer IMG1 IMG2 SEM1 SEM2 --out FLOW")
    res = est.estimate(img1, img2, lab1, lab2, backward=args.backward is not None)
    for flow in (res.forward, res.backward):
        if flow is not None and not np.isfinite(flow).all():  # never a NaN flow, exit 0
            bad = int((~np.isfinite(flow).all(axis=-1)).sum())
            raise InputError(f"the model's flow is NaN or Inf at {bad} of "
                             f"{flow.shape[0] * flow.shape[1]} pixels (a broken checkpoint?); "
                             "nothing written")
    write_flow(args.out, res.forward)
    if args.backward is not None:
        write_flow(args.backward, res.backward)
    if args.color is not None:
        from PIL import Image

        from semarflow_core.fileutil import atomic_write
        from semarflow_core.flow_viz import flow_to_color

        with atomic_write(args.color) as tmp:
            Image.fromarray(flow_to_color(res.forward)).save(tmp, format="PNG")
    mag = np.linalg.norm(res.forward, axis=-1)
    print(f"wrote {args.out} ({res.forward.shape[1]}x{res.forward.shape[0]}, "
          f"mean |flow| {mag.mean():.2f} px, max {mag.max():.2f} px)")
    return 0
