"""Figure for the README: a few synth-val pairs, bundled SemARFlow next to OpenCV DIS.

Columns: image, semantics, ground truth, SemARFlow flow, its error map and motion
boundaries, DIS (medium) flow and its error map.

    python benchmarks/figure_synth_val.py BENCH_DIR OUT_PNG [--pairs 0,5,9] [--checkpoint C]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from semarflow_core import flow_io, metrics
from semarflow_core.boundaries import motion_boundaries
from semarflow_core.dataset_layout import FlowBenchmarkLayout
from semarflow_core.errors import DatasetError
from semarflow_core.fileutil import atomic_write
from semarflow_core.flow_viz import error_image, flow_to_color
from semarflow_core.labels import colorize
from semarflow_ros.demo_preview import labeled_tile


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("bench", type=Path, help="benchmark directory (semarflow synth output)")
    parser.add_argument("out", type=Path, help="output PNG")
    parser.add_argument("--pairs", default="0,3,7", help="comma-separated pair indices")
    parser.add_argument("--checkpoint", help="model checkpoint (default: the bundled model)")
    args = parser.parse_args()
    try:
        picks = [int(i) for i in args.pairs.split(",")]
    except ValueError:
        parser.error(f"--pairs: comma-separated integers, got {args.pairs!r}")
    try:
        layout = FlowBenchmarkLayout(args.bench)
        ids = layout.pair_ids()
    except DatasetError as exc:
        parser.error(str(exc))
    if not ids or not all(0 <= i < len(ids) for i in picks):
        parser.error(f"--pairs {args.pairs}: {args.bench} has {len(ids)} pairs")

    from semarflow_core.estimator import FlowEstimator

    est = FlowEstimator(checkpoint=args.checkpoint, device="cpu")
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    rows = []
    for idx in picks:
        pid = ids[idx]
        img1 = cv2.imread(str(layout.image_path(pid, 10)))[..., ::-1].copy()
        img2 = cv2.imread(str(layout.image_path(pid, 11)))[..., ::-1].copy()
        sem1 = cv2.imread(str(layout.semantic_path(pid, 10)), cv2.IMREAD_UNCHANGED)
        sem2 = cv2.imread(str(layout.semantic_path(pid, 11)), cv2.IMREAD_UNCHANGED)
        gt, valid = flow_io.read_flow(layout.flow_occ_path(pid))
        ours = est.estimate(img1, img2, sem1, sem2).forward
        g1, g2 = (cv2.cvtColor(i, cv2.COLOR_RGB2GRAY) for i in (img1, img2))
        theirs = dis.calc(g1, g2, None)
        scale = float(np.abs(gt[valid]).max()) if valid.any() else None
        bnd = img1.copy()
        bnd[motion_boundaries(ours, labels=sem1)] = (255, 0, 255)
        e_ours = metrics.evaluate_pair(ours, gt, valid)["EPE_all"]
        e_dis = metrics.evaluate_pair(theirs, gt, valid)["EPE_all"]
        tiles = [
            labeled_tile(img1, f"synth-val {pid}"),
            labeled_tile(colorize(sem1), "semantics"),
            labeled_tile(flow_to_color(np.where(valid[..., None], gt, 0), scale), "ground truth"),
            labeled_tile(flow_to_color(ours, scale), "SemARFlow"),
            labeled_tile(error_image(ours, gt, valid), f"SemARFlow error, EPE {e_ours:.2f}"),
            labeled_tile(bnd, "SemARFlow motion boundaries"),
            labeled_tile(flow_to_color(theirs, scale), "DIS medium"),
            labeled_tile(error_image(theirs, gt, valid), f"DIS error, EPE {e_dis:.2f}"),
        ]
        half = len(tiles) // 2
        rows.append(np.concatenate(tiles[:half], axis=1))
        rows.append(np.concatenate(tiles[half:], axis=1))
    grid = np.concatenate(rows, axis=0)
    with atomic_write(args.out) as tmp:
        cv2.imwrite(str(tmp), grid[..., ::-1])
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
