"""How much texture do the generator's frames have, next to real camera frames?

Low-level statistics of first frames, each resized to the network size (bilinear, as
FlowEstimator resizes its inputs): brightness mean / std, gradient magnitude (mean, median), the
fraction of nearly flat pixels (gradient under 4 grey levels), the slope of the radially
averaged power spectrum (natural images: about -2), local contrast (std in 9 x 9
windows) and chroma (max - min channel). A flow network learns matching from texture, so
a generator whose frames are flatter than the real ones teaches a precision that does not
transfer (docs/history.md, "Why the real pairs stall").

    python benchmarks/image_statistics.py ../shared/data/kitti2012_flow_sample/training/image_0 \
        runs/synth_cache/semarflow-synth-2 runs/synth-val/image_2 --limit 40

Each source is a folder of `*_10.png` first frames (KITTI layout) or of the training
cache's `*.npz` pairs (`image1`). Prints a Markdown table, one column per source.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

from semarflow_core.errors import DatasetError
from training.datasets import read_rgb

STATS = ("mean", "std", "grad_mean", "grad_median", "flat_fraction", "psd_slope",
         "local_std", "chroma")
FLAT_GRADIENT = 4.0  # Sobel magnitude (grey levels) under which a pixel counts as flat


def frame_statistics(rgb: np.ndarray, size: tuple[int, int] = (256, 832)) -> dict[str, float]:
    """The statistics of one RGB uint8 frame, resized to `size` (h, w)."""
    h, w = size
    im = cv2.resize(rgb.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
    grey = im.mean(axis=2)
    mag = np.hypot(cv2.Sobel(grey, cv2.CV_32F, 1, 0), cv2.Sobel(grey, cv2.CV_32F, 0, 1))
    power = np.abs(np.fft.fft2(grey - grey.mean())) ** 2
    fy, fx = np.meshgrid(np.fft.fftfreq(h) * h, np.fft.fftfreq(w) * w, indexing="ij")
    radius = np.hypot(fy, fx).astype(int).ravel()
    radial = np.bincount(radius, power.ravel()) / np.maximum(np.bincount(radius), 1)
    k = np.arange(4, min(h, w) // 2)  # mid to high frequencies, clear of the DC peak
    slope = float(np.polyfit(np.log(k), np.log(radial[k] + 1e-12), 1)[0])
    mean9 = cv2.blur(grey, (9, 9))
    local_std = np.sqrt(np.maximum(cv2.blur(grey * grey, (9, 9)) - mean9 * mean9, 0))
    return {"mean": float(grey.mean()), "std": float(grey.std()),
            "grad_mean": float(mag.mean()), "grad_median": float(np.median(mag)),
            "flat_fraction": float((mag < FLAT_GRADIENT).mean()), "psd_slope": slope,
            "local_std": float(local_std.mean()),
            "chroma": float((im.max(axis=2) - im.min(axis=2)).mean())}


def source_frames(folder: Path, limit: int) -> list[np.ndarray]:
    """Up to `limit` first frames (RGB uint8) of a KITTI-layout image folder or a cache."""
    cached = sorted(folder.glob("*.npz"))[:limit]
    if cached:
        return [np.load(p)["image1"] for p in cached]
    pngs = sorted(folder.glob("*_10.png"))[:limit]
    return [read_rgb(p) for p in pngs]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("sources", nargs="+", type=Path, help="image folders or cache folders")
    p.add_argument("--limit", type=int, default=40, help="frames per source")
    p.add_argument("--size", default="256x832", help="network size HxW the frames are resized to")
    args = p.parse_args()
    size = tuple(int(v) for v in args.size.split("x"))
    columns = []
    for src in args.sources:
        try:
            frames = source_frames(src, args.limit)
        except DatasetError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        if not frames:
            print(f"error: {src}: no *_10.png or *.npz frames", file=sys.stderr)
            return 2
        rows = [frame_statistics(f, size) for f in frames]
        columns.append({k: float(np.mean([r[k] for r in rows])) for k in STATS} | {"n": len(rows)})
    heads = [f"{s} ({c['n']})" for s, c in zip(args.sources, columns)]
    print("| statistic | " + " | ".join(heads) + " |")
    print("|---" * (len(columns) + 1) + "|")
    for k in STATS:
        print(f"| {k} | " + " | ".join(f"{c[k]:.3f}" for c in columns) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
