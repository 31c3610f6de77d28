"""Where the network loses precision on small motions: one measurement per candidate cause,
split by the length of the true flow (docs/results.md, "Precision on small motions").

For every pair of a KITTI-style benchmark (synth-val, or a KITTI 2012/2015 training folder
with --kitti), per |gt| band (0-2, 2-5, 5-10, 10-20, 20-40, > 40 px, in the benchmark's
own pixels, over the visible pixels where the benchmark marks them):

* ``network``: the checkpoint at the network input size (default 256 x 832);
* ``network_large``: the same at a larger input (--large, default 384 x 1216);
* ``decoder_level``: the last decoder level's flow (1/4 of the network input, before the
  output upsampler) against the ground truth block-averaged onto that grid;
* ``floor_convex`` / ``floor_bilinear``: the ground truth itself, block-averaged onto the
  decoder's grid and brought back with the model's own learned upsampler (fed with the
  pair's real upsampler features) or bilinearly: the error an exact last level would
  still have;
* ``dis_medium``: OpenCV DIS (medium preset) at the full resolution;
* ``shares``: how the |gt| of the benchmark falls into the bands, in network-input pixels,
  so that benchmarks and the training stream (``--train-config``) compare.

    python benchmarks/small_motion_diagnosis.py BENCH [--kitti] [--checkpoint PATH]
        [--limit N] [--train-config training/configs/synth_v2.yaml --train-samples 200]
        --out report.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import torch

from semarflow_core import flow_io
from semarflow_core.checkpoint import load_checkpoint
from semarflow_core.dataset_layout import FlowBenchmarkLayout
from semarflow_core.fileutil import atomic_write
from semarflow_core.flow_resize import resize_flow
from semarflow_core.model.semarflow import one_hot_labels
from semarflow_core.model.upsampler import bilinear_upsample

BANDS = ((0.0, 2.0), (2.0, 5.0), (5.0, 10.0), (10.0, 20.0), (20.0, 40.0), (40.0, float("inf")))
BAND_NAMES = [f"{lo:g}-{hi:g}" if np.isfinite(hi) else f">{lo:g}" for lo, hi in BANDS]


# ------------------------------------------------------------------------- band counting
class BandStats:
    """Sums of EPE and KITTI outliers per |gt| band (pooled over pixels of all pairs)."""

    def __init__(self) -> None:
        self.epe = np.zeros(len(BANDS))
        self.out = np.zeros(len(BANDS))
        self.n = np.zeros(len(BANDS))

    def add(self, pred: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> None:
        """pred, gt: H x W x 2 in the same pixels; mask: H x W bool of scored pixels."""
        mag = np.linalg.norm(gt, axis=-1)
        err = np.linalg.norm(pred.astype(np.float64) - gt, axis=-1)
        bad = (err > 3.0) & (err > 0.05 * mag)
        for i, (lo, hi) in enumerate(BANDS):
            m = mask & (mag >= lo) & (mag < hi)
            self.epe[i] += err[m].sum()
            self.out[i] += bad[m].sum()
            self.n[i] += m.sum()

    def table(self) -> dict[str, dict[str, float]]:
        total = max(self.n.sum(), 1.0)
        rows = {}
        for i, name in enumerate(BAND_NAMES):
            if self.n[i]:
                rows[name] = {"share": 100 * self.n[i] / total, "EPE": self.epe[i] / self.n[i],
                              "Fl": 100 * self.out[i] / self.n[i]}
        rows["all"] = {"share": 100.0, "EPE": self.epe.sum() / total,
                       "Fl": 100 * self.out.sum() / total}
        return rows


def magnitude_shares(mags: np.ndarray) -> dict[str, float]:
    """Percent of the given |flow| values in each band."""
    counts = [((mags >= lo) & (mags < hi)).sum() for lo, hi in BANDS]
    total = max(sum(counts), 1)
    return {name: 100.0 * c / total for name, c in zip(BAND_NAMES, counts)}


# --------------------------------------------------------------------- grids and floors
def block_average(flow: np.ndarray, valid: np.ndarray, size: tuple[int, int]
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Masked area-average of an H x W x 2 flow (values unchanged) onto an h x w grid.

    Returns (h x w x 2 flow, h x w fraction of valid pixels per cell)."""
    h, w = size
    v = valid.astype(np.float32)
    num = cv2.resize(flow * v[..., None], (w, h), interpolation=cv2.INTER_AREA)
    den = cv2.resize(v, (w, h), interpolation=cv2.INTER_AREA)
    return num / np.maximum(den, 1e-6)[..., None], den


def fill_holes(flow: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Fill cells without ground truth by normalised convolution at growing widths, so a
    sparse (LiDAR) ground truth can be upsampled; cells with data keep their values."""
    out = flow.copy()
    have = weight > 0.5
    for sigma in (1.0, 2.0, 4.0, 8.0, 16.0, 64.0):
        if have.all():
            break
        wts = have.astype(np.float32)
        num = cv2.GaussianBlur(out * wts[..., None], (0, 0), sigma)
        den = cv2.GaussianBlur(wts, (0, 0), sigma)
        fill = ~have & (den > 1e-3)
        out[fill] = num[fill] / den[fill, None]
        have = have | fill
    return out


def to_native(flow_net: torch.Tensor, native: tuple[int, int]) -> np.ndarray:
    """1 x 2 x h x w flow in network pixels -> H x W x 2 numpy in native pixels."""
    return resize_flow(flow_net.float(), native)[0].permute(1, 2, 0).numpy()


# ------------------------------------------------------------------------------- model
class ProbedModel:
    """The checkpoint's network in fp32 with the output upsampler's inputs (the last
    decoder level's flow and features) captured on every forward pass."""

    def __init__(self, checkpoint: str | None) -> None:
        if checkpoint is None:
            from semarflow_core.estimator import DEFAULT_CHECKPOINT
            checkpoint = str(DEFAULT_CHECKPOINT)
        self.model = load_checkpoint(checkpoint).build_model()
        self.captured: tuple[torch.Tensor, torch.Tensor] | None = None
        up = getattr(self.model, "output_flow_upsampler", None)
        if up is not None:
            up.register_forward_pre_hook(self._capture)

    def _capture(self, _module, args) -> None:
        self.captured = (args[0].detach(), args[1].detach())

    @torch.no_grad()
    def run(self, img1: np.ndarray, img2: np.ndarray, lab1: np.ndarray, lab2: np.ndarray,
            size: tuple[int, int]) -> torch.Tensor:
        """Forward flow at the network size (1 x 2 x h x w, network pixels)."""
        h, w = size

        def image(x):
            x = cv2.resize(x, (w, h), interpolation=cv2.INTER_LINEAR) if x.shape[:2] != size else x
            return torch.from_numpy(np.ascontiguousarray(x)).permute(2, 0, 1)[None].float() / 255

        def labels(x):
            x = cv2.resize(x, (w, h), interpolation=cv2.INTER_NEAREST) if x.shape != size else x
            return one_hot_labels(torch.from_numpy(np.ascontiguousarray(x))[None])

        sem = (labels(lab1), labels(lab2)) if self.model.config.uses_semantics else (None, None)
        return self.model(image(img1), image(img2), *sem, finest_only=True)["flows_fw"][0]

    @torch.no_grad()
    def upsample(self, coarse: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
        return self.model.output_flow_upsampler(coarse, feat)


# --------------------------------------------------------------------------- benchmark
def read_pair(layout: FlowBenchmarkLayout, pid: str, grey: bool = False):
    """(img1, img2 RGB uint8, lab1, lab2 trainIds or all-ignore, gt, mask of scored px);
    `grey`: the frames as grey images (replicated to three channels), as a grey camera's."""
    imgs = []
    for frame in (10, 11):
        arr = cv2.imread(str(layout.image_path(pid, frame)),
                         cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR)
        if arr is None:
            raise SystemExit(f"error: cannot read frame {frame} of pair {pid}")
        imgs.append(np.repeat(arr[..., None], 3, axis=2) if grey else arr[..., ::-1].copy())
    labs = []
    for frame in (10, 11):
        path = layout.semantic_path(pid, frame)
        lab = cv2.imread(str(path), cv2.IMREAD_UNCHANGED) if path and path.is_file() else None
        labs.append(lab if lab is not None else np.full(imgs[0].shape[:2], 255, np.uint8))
    occ, noc = layout.flow_occ_path(pid), layout.flow_noc_path(pid)
    path = noc if noc is not None and noc.is_file() else occ
    gt, valid = flow_io.read_flow(path)
    return imgs[0], imgs[1], labs[0], labs[1], gt.astype(np.float64), valid.astype(bool)


def diagnose_pair(probe: ProbedModel, stats: dict[str, BandStats], pair, size, large,
                  dis) -> np.ndarray:
    """Add one pair to every measurement; returns its |gt| in network pixels (visible)."""
    img1, img2, lab1, lab2, gt, mask = pair
    native = gt.shape[:2]
    net = probe.run(img1, img2, lab1, lab2, size)
    stats["network"].add(to_native(net, native), gt, mask)
    coarse, feat = probe.captured
    ch, cw = coarse.shape[-2:]
    sx, sy = native[1] / cw, native[0] / ch  # native pixels per coarse cell
    gt_c, frac = block_average(gt.astype(np.float32), mask, (ch, cw))
    pred_c = coarse[0].permute(1, 2, 0).numpy().astype(np.float64) * (sx, sy)
    stats["decoder_level"].add(pred_c, gt_c.astype(np.float64), frac > 0.5)
    gt_coarse_units = fill_holes(gt_c, frac) / np.array([sx, sy], np.float32)
    gt_t = torch.from_numpy(gt_coarse_units).permute(2, 0, 1)[None].float()
    stats["floor_bilinear"].add(to_native(bilinear_upsample(gt_t), native), gt, mask)
    stats["floor_convex"].add(to_native(probe.upsample(gt_t, feat), native), gt, mask)
    if large is not None:
        stats["network_large"].add(to_native(probe.run(img1, img2, lab1, lab2, large), native),
                                   gt, mask)
    grey = [cv2.cvtColor(i, cv2.COLOR_RGB2GRAY) for i in (img1, img2)]
    stats["dis_medium"].add(dis.calc(grey[0], grey[1], None).astype(np.float64), gt, mask)
    scale = np.array([size[1] / native[1], size[0] / native[0]])
    return np.linalg.norm(gt[mask] * scale, axis=-1)


def training_shares(config_path: str, samples: int) -> dict[str, float]:
    """|gt| shares of the training stream (crops and scale augmentation included), in
    network-input pixels, from the first stage's synthetic dataset of a config."""
    from training.config import load_config
    from training.datasets import SyntheticPairs
    from training.train_stream import StreamAugment, TrainView

    cfg = load_config(config_path)
    spec = dict(cfg["data"]["stages"][0]["dataset"])
    if spec.get("type") != "synthetic":
        raise SystemExit("error: --train-config: the first stage is not a synthetic dataset")
    ds = SyntheticPairs(cfg["data"]["size"], num_pairs=int(spec["num_pairs"]),
                        seed_offset=int(spec.get("seed_offset", 0)), noise=False, with_gt=True,
                        cache_dir=spec.get("cache_dir"), evaluation=False,
                        generator=int(spec.get("generator", 1)))
    d = cfg["data"]
    aug = StreamAugment(hflip=True, swap=False, crop=tuple(d["crop"]) if d.get("crop") else None,
                        scale=tuple(d.get("scale", (1.0, 1.0))), flow_gt=True)
    view = TrainView(ds, seed=int(cfg["seed"]) * 7919, augment=aug)
    mags = []
    for n in range(samples):
        item = view[n]
        flow = item["flow"].numpy()
        valid = item["valid"].numpy().reshape(flow.shape[1:])
        mags.append(np.linalg.norm(flow.transpose(1, 2, 0)[valid], axis=-1))
    return magnitude_shares(np.concatenate(mags))


def known_motion_pairs(frame: np.ndarray):
    """(name, frame 2, exact flow) for real `frame` moved by known motions (no occlusion
    but at the border): none, sub-pixel to 8 px shifts and a 1 % zoom about the centre (the
    expanding field of a car driving ahead). Frame 2 is frame 1 resampled (bicubic)."""
    h, w = frame.shape[:2]
    out = [("none (identical frames)", np.float32([[1, 0, 0], [0, 1, 0]]))]
    for dx in (0.25, 0.5, 1.0, 2.0, 4.0, 8.0):
        m = np.float32([[1, 0, dx], [0, 1, 0.4 * dx]])
        out.append((f"shift {dx:g},{0.4 * dx:g}", m))
    zoom = 1.01
    out.append(("zoom 1 %", np.float32([[zoom, 0, (1 - zoom) * (w - 1) / 2],
                                        [0, zoom, (1 - zoom) * (h - 1) / 2]])))
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    for name, m in out:
        img2 = cv2.warpAffine(frame, m, (w, h), flags=cv2.INTER_CUBIC,
                              borderMode=cv2.BORDER_REFLECT)
        fx = m[0, 0] * xs + m[0, 1] * ys + m[0, 2] - xs
        fy = m[1, 0] * xs + m[1, 1] * ys + m[1, 2] - ys
        yield name, img2, np.stack((fx, fy), axis=-1)


def known_motion_test(probe: ProbedModel, frames: list[Path], size, dis) -> dict:
    """EPE of the network and DIS medium on real frames moved by known motions (pixels
    more than 16 px from the border), averaged over the frames."""
    rows: dict[str, dict[str, list[float]]] = {}
    for path in frames:
        arr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if arr is None:
            raise SystemExit(f"error: cannot read {path}")
        img1 = arr[..., ::-1].copy()
        blank = np.full(img1.shape[:2], 255, np.uint8)
        inner = np.zeros(img1.shape[:2], bool)
        inner[16:-16, 16:-16] = True
        for name, img2, gt in known_motion_pairs(img1):
            net = to_native(probe.run(img1, img2, blank, blank, size), img1.shape[:2])
            g1, g2 = (cv2.cvtColor(i, cv2.COLOR_RGB2GRAY) for i in (img1, img2))
            d = dis.calc(g1, g2, None)
            row = rows.setdefault(name, {"network": [], "dis_medium": []})
            for key, pred in (("network", net), ("dis_medium", d)):
                row[key].append(float(np.linalg.norm(pred - gt, axis=-1)[inner].mean()))
    return {name: {k: float(np.mean(v)) for k, v in r.items()} for name, r in rows.items()}


def markdown(report: dict) -> str:
    lines = []
    for bench, res in report["benchmarks"].items():
        lines.append(f"\n### {bench} ({res['pairs']} pairs), EPE px / Fl % per |gt| band\n")
        methods = [m for m in res["bands"] if res["bands"][m]]
        lines.append("| band | share % | " + " | ".join(methods) + " |")
        lines.append("|---|---|" + "---|" * len(methods))
        for band in [*BAND_NAMES, "all"]:
            first = res["bands"]["network"].get(band)
            if first is None:
                continue
            cells = []
            for m in methods:
                c = res["bands"][m].get(band)
                cells.append(f"{c['EPE']:.2f} / {c['Fl']:.1f}" if c else "-")
            lines.append(f"| {band} | {first['share']:.1f} | " + " | ".join(cells) + " |")
    if report.get("known_motion"):
        lines.append("\n### Real frames moved by known motions (EPE px, no label maps)\n")
        lines.append("| motion (px) | network | DIS medium |")
        lines.append("|---|---|---|")
        for name, r in report["known_motion"].items():
            lines.append(f"| {name} | {r['network']:.3f} | {r['dis_medium']:.3f} |")
    lines.append("\n### |gt| shares per band, network-input pixels (%)\n")
    lines.append("| source | " + " | ".join(BAND_NAMES) + " |")
    lines.append("|---|" + "---|" * len(BAND_NAMES))
    for name, shares in report["shares"].items():
        lines.append(f"| {name} | " + " | ".join(f"{shares[b]:.1f}" for b in BAND_NAMES) + " |")
    return "\n".join(lines)


def parse_size(text: str) -> tuple[int, int]:
    h, w = (int(v) for v in text.lower().split("x"))
    if h % 64 or w % 64 or not (64 <= h <= 1024 and 64 <= w <= 2048):
        raise argparse.ArgumentTypeError(f"size must be HxW, multiples of 64, got {text!r}")
    return h, w


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("bench", nargs="*", type=Path, help="benchmark folders")
    p.add_argument("--kitti", action="append", type=Path, default=[],
                   help="a KITTI 2012/2015 training folder (repeatable)")
    p.add_argument("--checkpoint", default=None)
    p.add_argument("--size", type=parse_size, default=(256, 832))
    p.add_argument("--large", type=parse_size, default=(384, 1216))
    p.add_argument("--no-large", action="store_true")
    p.add_argument("--limit", type=int, default=None)
    p.add_argument("--grey", action="store_true",
                   help="feed the frames as grey images (a colour benchmark seen by a grey camera)")
    p.add_argument("--known-motion", nargs="+", type=Path, default=[], metavar="FRAME",
                   help="real frames to move by known shifts and a zoom (see known_motion_pairs)")
    p.add_argument("--train-config", default=None)
    p.add_argument("--train-samples", type=int, default=200)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    probe = ProbedModel(args.checkpoint)
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    report = {"checkpoint": args.checkpoint or "bundled", "size": args.size, "grey": args.grey,
              "large": None if args.no_large else args.large, "benchmarks": {}, "shares": {}}
    benches = [(b.name, FlowBenchmarkLayout(b)) for b in args.bench]
    benches += [(f"{k.parent.name}/{k.name}", FlowBenchmarkLayout.kitti(k)) for k in args.kitti]
    for name, layout in benches:
        t0 = time.perf_counter()
        stats = {k: BandStats() for k in ("network", "network_large", "decoder_level",
                                          "floor_convex", "floor_bilinear", "dis_medium")}
        mags = []
        ids = layout.pair_ids()[: args.limit]
        for pid in ids:
            mags.append(diagnose_pair(probe, stats, read_pair(layout, pid, args.grey), args.size,
                                      None if args.no_large else args.large, dis))
        report["benchmarks"][name] = {"pairs": len(ids),
                                      "bands": {k: s.table() if s.n.sum() else {}
                                                for k, s in stats.items()}}
        report["shares"][name] = magnitude_shares(np.concatenate(mags))
        print(f"{name}: {len(ids)} pairs in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    if args.known_motion:
        report["known_motion"] = known_motion_test(probe, args.known_motion, args.size, dis)
    if args.train_config:
        report["shares"]["training stream"] = training_shares(args.train_config,
                                                              args.train_samples)
    with atomic_write(args.out) as tmp:
        tmp.write_text(json.dumps(report, indent=1))
    print(markdown(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
