"""Evaluate predicted flow against KITTI-format ground truth (EPE and Fl, KITTI devkit rules).

PRED and GT are flow files (KITTI 16-bit PNG, .flo or .npy) or directories; directories
are matched by file name (`000000_10.png` in PRED against `000000_10.png` in GT; a
prediction may use another flow extension with the same stem). GT is the `flow_occ`
ground truth; `--noc` adds EPE/Fl on non-occluded and occluded pixels, `--obj-map`
foreground/background, `--semantic` (single-channel trainId PNGs of frame 1, or labelIds
with `--semantic-format labelid`) a per-class table. Predictions must be finite wherever
the ground truth is valid (NaN would score as zero error).
Directories are averaged per image (as the paper's code); `--pooled` sums pixels over
the set (as the KITTI devkit).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from semarflow_core.errors import InputError

from . import add_label_format_argument


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("pred", type=Path, help="predicted flow file or directory")
    parser.add_argument("gt", type=Path, help="ground-truth flow file or directory (flow_occ)")
    parser.add_argument("--noc", type=Path, help="non-occluded ground truth (flow_noc)")
    parser.add_argument("--obj-map", type=Path, help="moving-object maps (obj_map, > 0 = fg)")
    parser.add_argument("--semantic", type=Path, help="trainId PNGs of frame 1 (per-class table)")
    add_label_format_argument(parser, help="ids in the --semantic maps (Cityscapes trainIds "
                              "or labelIds)")
    parser.add_argument("--pooled", action="store_true",
                        help="sum errors over all pixels of the set (devkit) instead of per image")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--error-image", type=Path, metavar="DIR",
                        help="write KITTI-style error images into DIR (PRED's names, .png)")
    parser.add_argument("--force", action="store_true",
                        help="replace error images of the same names in DIR (nothing else)")


def _match(pred: Path, gt: Path) -> list[tuple[Path, Path]]:
    """Pairs (prediction file, ground-truth file), matched by file stem for directories."""
    from semarflow_core.flow_io import FLOW_EXTENSIONS

    if not gt.exists():
        raise InputError(f"{gt}: no such file or directory")
    if not pred.exists():
        raise InputError(f"{pred}: no such file or directory")
    if gt.is_file():
        if not pred.is_file():
            raise InputError(f"{pred}: is a directory but ground truth {gt} is a file")
        return [(pred, gt)]
    if not pred.is_dir():
        raise InputError(f"{pred}: is a file but ground truth {gt} is a directory")
    gt_files = sorted(p for p in gt.iterdir() if p.suffix.lower() in FLOW_EXTENSIONS)
    if not gt_files:
        raise InputError(f"{gt}: no flow files (.png, .flo, .npy) found")
    pairs = []
    for g in gt_files:
        candidates = [pred / f"{g.stem}{ext}" for ext in FLOW_EXTENSIONS]
        found = next((c for c in candidates if c.is_file()), None)
        if found is None:
            raise InputError(
                f"{pred}: no prediction for {g.name} (expected {g.stem}.png/.flo/.npy)"
            )
        pairs.append((found, g))
    return pairs


def _companion(option: Path | None, gt_file: Path, single: bool) -> Path | None:
    """The file of an optional input (--noc/--obj-map/--semantic) that belongs to `gt_file`."""
    if option is None:
        return None
    path = option if single and option.is_file() else option / gt_file.with_suffix(".png").name
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    return path


def _read_map(path: Path):
    import cv2
    import numpy as np

    from semarflow_core.image_io import check_image_file

    check_image_file(path, "object map")  # size from the header before decoding
    arr = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if arr is None:
        raise InputError(f"{path}: not a readable image")
    if arr.ndim == 3:
        arr = arr[..., 0]
    return np.asarray(arr)


def _read_semantic(path: Path, label_format: str):
    """Frame-1 label map as trainIds: single-channel, values checked (labelIds converted)."""
    from semarflow_core.labels import validate_label_map
    from semarflow_ros.commands.infer import read_label_map

    return validate_label_map(read_label_map(path), label_format, source=str(path),
                              hint="--semantic-format labelid")


def _check_error_images(args: argparse.Namespace, pairs: list[tuple[Path, Path]]) -> None:
    """The error images must not overwrite or land inside any input."""
    from semarflow_core.fileutil import check_outputs, refuse_existing

    if args.error_image is None:
        return
    check_outputs([], [args.error_image], kind="dir")
    inputs = [args.pred, args.gt, args.noc, args.obj_map, args.semantic]
    outputs = [args.error_image / f"{g.stem}.png" for _, g in pairs]
    check_outputs(inputs, outputs)
    refuse_existing(outputs, getattr(args, "force", False))


def evaluate_paths(args: argparse.Namespace) -> dict[str, Any]:
    """Evaluate as the command line does; returns the aggregated result dictionary."""
    from semarflow_core import flow_io, metrics
    from semarflow_core.errors import SemarflowError

    pairs = _match(args.pred, args.gt)
    _check_error_images(args, pairs)
    single = args.gt.is_file()
    fmt = getattr(args, "semantic_format", "trainid")
    results = []
    for pred_path, gt_path in pairs:
        pred, pred_valid = flow_io.read_flow(pred_path)
        gt, valid = flow_io.read_flow(gt_path)
        missing = valid & ~pred_valid if pred_valid.shape == valid.shape else None
        if missing is not None and missing.any():  # read as 0: would score as zero flow
            raise InputError(f"{pred_path}: prediction is NaN, Inf or marked invalid at "
                             f"{int(missing.sum())} of {int(valid.sum())} evaluated pixels; "
                             "a prediction must be valid wherever there is ground truth")
        noc_path = _companion(args.noc, gt_path, single)
        obj_path = _companion(args.obj_map, gt_path, single)
        sem_path = _companion(args.semantic, gt_path, single)
        valid_noc = flow_io.read_flow(noc_path)[1] if noc_path else None
        obj = _read_map(obj_path) if obj_path else None
        sem = _read_semantic(sem_path, fmt) if sem_path else None
        try:
            res = metrics.evaluate_pair(pred, gt, valid, valid_noc, obj, sem)
        except SemarflowError as exc:
            raise InputError(f"{pred_path}: {exc}") from None
        results.append(res)
        if args.error_image is not None:
            _write_error_image(args.error_image / f"{gt_path.stem}.png", pred, gt, valid)
    return metrics.aggregate(results, pooled=args.pooled)


def _write_error_image(path: Path, pred, gt, valid) -> None:
    import cv2

    from semarflow_core.fileutil import atomic_write
    from semarflow_core.flow_viz import error_image

    img = error_image(pred, gt, valid)
    with atomic_write(path) as tmp:
        cv2.imwrite(str(tmp), img[..., ::-1])


def format_table(summary: dict[str, Any]) -> str:
    """Human-readable table of an aggregated result."""
    header = f"{'region':<8}{'EPE (px)':>10}{'Fl (%)':>10}"
    lines = [f"pairs evaluated: {summary['pairs']}", "", header]
    for region in ("all", "noc", "occ", "fg", "bg"):
        if f"EPE_{region}" in summary:
            lines.append(
                f"{region:<8}{summary[f'EPE_{region}']:>10.3f}{summary[f'Fl_{region}']:>10.2f}"
            )
    if "per_class" in summary:
        lines += ["", f"{'class':<15}{'share (%)':>10}{'EPE (px)':>10}{'Fl (%)':>10}"]
        for name, row in summary["per_class"].items():
            lines.append(f"{name:<15}{row['share']:>10.2f}{row['EPE']:>10.3f}{row['Fl']:>10.2f}")
    if summary.get("by_magnitude"):
        lines += ["", "by ground-truth magnitude (visible pixels where a noc map is given; "
                      "scale: flow length along the true direction / true length)",
                  f"{'|gt| px':<15}{'share (%)':>10}{'EPE (px)':>10}{'Fl (%)':>10}{'scale':>8}"]
        for band, row in summary["by_magnitude"].items():
            scale = "-" if row["scale"] is None else f"{row['scale']:.3f}"
            lines.append(f"{band:<15}{row['share']:>10.2f}{row['EPE']:>10.3f}"
                         f"{row['Fl']:>10.2f}{scale:>8}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    summary = evaluate_paths(args)
    if args.json:
        print(json.dumps(summary, sort_keys=True))
    else:
        print(format_table(summary))
    return 0
