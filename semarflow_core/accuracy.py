"""Accuracy report on a KITTI-style flow benchmark: methods, evaluation, tables, intervals.

`semarflow eval-synth` is built on this module, and so are the accuracy benchmarks that
score other things on the same pairs (`benchmarks/accuracy_fast_paths.py`, the adapt and
refinement benchmarks): one copy of the benchmark readers, the baseline methods (zero
flow, OpenCV DIS and Farneback), the per-image KITTI metrics (`semarflow_core.metrics`)
and the paired bootstrap. Results are per-image averages; each method's row also keeps
each pair's EPE-all / Fl-all / Fl-fg, so two rows of one report, or of two reports, can be
compared pair by pair (docs/results.md).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from semarflow_core import flow_io, metrics
from semarflow_core.dataset_layout import FlowBenchmarkLayout
from semarflow_core.errors import DatasetError, InputError

FlowFn = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]

SEMANTICS = ("true", "shuffled", "blank")
PER_PAIR = ("EPE_all", "Fl_all", "Fl_fg")
COLUMNS = ("EPE_all", "EPE_noc", "EPE_occ", "Fl_all", "Fl_noc", "Fl_fg", "Fl_bg")
BASELINES = ("zero", "dis_fast", "dis_medium", "farneback")


def _gray(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)


def dis_method(preset: int) -> FlowFn:
    """OpenCV DIS with one of its presets (cv2.DISOPTICAL_FLOW_PRESET_*), on grey frames."""
    dis = cv2.DISOpticalFlow_create(preset)

    def fn(img1, img2, _s1, _s2):
        return dis.calc(_gray(img1), _gray(img2), None)

    return fn


def farneback(img1, img2, _s1, _s2) -> np.ndarray:
    """OpenCV Farneback flow with fixed settings (a classical baseline)."""
    return cv2.calcOpticalFlowFarneback(_gray(img1), _gray(img2), None, 0.5, 4, 21, 3, 5, 1.1, 0)


def zero(img1, _img2, _s1, _s2) -> np.ndarray:
    """Zero flow: the floor every method must beat."""
    return np.zeros((*img1.shape[:2], 2), np.float32)


def baseline_method(name: str) -> tuple[str, FlowFn]:
    """(row name, function) of a baseline in `BASELINES`."""
    if name == "zero":
        return "zero flow", zero
    if name == "dis_fast":
        return "OpenCV DIS (fast)", dis_method(cv2.DISOPTICAL_FLOW_PRESET_FAST)
    if name == "dis_medium":
        return "OpenCV DIS (medium)", dis_method(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    if name == "farneback":
        return "OpenCV Farneback", farneback
    raise InputError(f"unknown method {name!r}: choose from {', '.join((*BASELINES, 'model'))}")


def model_method(checkpoint: str | None, precision: str,
                 input_size: tuple[int, int] | None = None, engine: str = "torch",
                 refine: str = "none") -> FlowFn:
    """A `FlowEstimator` on the CPU as a method (label maps used where the model takes them)."""
    from semarflow_core.estimator import FlowEstimator

    kwargs = {"input_size": input_size} if input_size else {}
    est = FlowEstimator(checkpoint=checkpoint, device="cpu", precision=precision,
                        engine=engine, refine=refine, **kwargs)

    def fn(img1, img2, s1, s2):
        if est.uses_semantics:
            return est.estimate(img1, img2, s1, s2).forward
        return est.estimate(img1, img2).forward

    return fn


def read_rgb(path: Path) -> np.ndarray:
    """A benchmark frame as RGB uint8 (grey frames are given as three equal channels)."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise DatasetError(f"cannot read {path}")
    return img[..., ::-1].copy()


def read_mono(path: Path) -> np.ndarray:
    """A single-channel benchmark file (label map, object map) as stored."""
    arr = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if arr is None:
        raise DatasetError(f"cannot read {path}")
    return arr


def read_labels_or_blank(layout: FlowBenchmarkLayout, pid: str, frame: int,
                         shape: tuple[int, int]) -> np.ndarray:
    """The pair's label map, or all ignore (255) where the benchmark has none (real KITTI)."""
    path = layout.semantic_path(pid, frame)
    if path is None or not path.is_file():
        return np.full(shape, 255, np.uint8)
    return read_mono(path)


def read_gt(layout: FlowBenchmarkLayout,
            pid: str) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(flow, valid, valid_noc): flow_occ when the pair has it, else flow_noc for both."""
    occ_path, noc_path = layout.flow_occ_path(pid), layout.flow_noc_path(pid)
    noc_flow, noc = (flow_io.read_flow(noc_path) if noc_path is not None and noc_path.is_file()
                     else (None, None))
    if occ_path is not None and occ_path.is_file():
        gt, valid = flow_io.read_flow(occ_path)
        return gt, valid, noc
    if noc_flow is None:
        raise DatasetError(f"pair {pid}: no flow_occ or flow_noc ground truth")
    return noc_flow, noc, noc


def _given_labels(layout: FlowBenchmarkLayout, all_ids: list[str], n: int,
                  own: tuple[np.ndarray, np.ndarray], semantics: str) -> tuple:
    """The label maps a method is given in mode `semantics` (see `evaluate`)."""
    if semantics == "shuffled":
        other = all_ids[(n + 1) % len(all_ids)]
        shape = own[0].shape
        return tuple(cv2.resize(read_labels_or_blank(layout, other, f, shape), shape[::-1],
                                interpolation=cv2.INTER_NEAREST) for f in (10, 11))
    if semantics == "blank":
        return tuple(np.full_like(s, 255) for s in own)
    return own


def evaluate(layout: FlowBenchmarkLayout, fn: FlowFn, limit: int | None = None,
             semantics: str = "true") -> dict:
    """Run `fn` over the benchmark pairs and aggregate the KITTI metrics (per image).

    `semantics` is what the method is given as label maps: the pair's own ("true"), those
    of the next pair ("shuffled": real-looking maps that do not match the images), or
    all-ignore maps ("blank", 255 everywhere). Per-class metrics always use the true map.
    """
    results, seconds = [], []
    all_ids = layout.pair_ids()
    ids = all_ids[:limit]
    for n, pid in enumerate(ids):
        img1 = read_rgb(layout.image_path(pid, 10))
        img2 = read_rgb(layout.image_path(pid, 11))
        own = tuple(read_labels_or_blank(layout, pid, f, img1.shape[:2]) for f in (10, 11))
        given = _given_labels(layout, all_ids, n, own, semantics)
        gt, valid, noc = read_gt(layout, pid)
        obj_path = layout.obj_map_path(pid)
        obj = read_mono(obj_path) if obj_path is not None and obj_path.is_file() else None
        t0 = time.perf_counter()
        pred = fn(img1, img2, *given)
        seconds.append(time.perf_counter() - t0)
        results.append(metrics.evaluate_pair(pred, gt, valid, noc, obj, own[0]))
    summary = metrics.aggregate(results)
    summary["seconds_per_pair"] = float(np.median(seconds))
    summary["per_pair"] = {pid: {k: r.get(k) for k in PER_PAIR} for pid, r in zip(ids, results)}
    return summary


def markdown_table(rows: dict[str, dict]) -> str:
    """The main metrics, one row per method (EPE px, Fl %, median seconds per pair)."""
    head = "| method | " + " | ".join(COLUMNS) + " | s/pair |"
    lines = [head, "|---" * (len(COLUMNS) + 2) + "|"]
    for name, res in rows.items():
        cells = []
        for col in COLUMNS:
            val = res.get(col)
            fmt = "{:.2f}" if col.startswith("Fl") else "{:.3f}"
            cells.append("-" if val is None else fmt.format(val))
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {res['seconds_per_pair']:.3f} |")
    return "\n".join(lines)


def per_class_table(rows: dict[str, dict], metric: str = "EPE") -> str:
    """Classes (rows, by pixel share in the first method) x methods, one `metric` each."""
    names = [n for n in rows if rows[n].get("per_class")]
    if not names:
        return ""
    first = rows[names[0]]["per_class"]
    classes = sorted(first, key=lambda c: -first[c]["share"])
    lines = ["| class | share % | " + " | ".join(names) + " |",
             "|---" * (len(names) + 2) + "|"]
    fmt = "{:.2f}" if metric == "EPE" else "{:.1f}"
    for cls in classes:
        cells = [fmt.format(rows[n]["per_class"][cls][metric])
                 if cls in rows[n]["per_class"] else "-" for n in names]
        lines.append(f"| {cls} | {first[cls]['share']:.2f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def magnitude_table(rows: dict[str, dict]) -> str:
    """|gt| bands (rows) x methods: EPE / Fl / scale per cell (metrics.MAGNITUDE_BANDS).

    scale = mean length of the prediction along the true direction over the mean true
    length: under 1 the method shortens the flow of that band, over 1 it lengthens it."""
    names = [n for n in rows if rows[n].get("by_magnitude")]
    if not names:
        return ""
    bands = [metrics.band_name(lo, hi) for lo, hi in metrics.MAGNITUDE_BANDS]
    first = rows[names[0]]["by_magnitude"]
    lines = ["| true flow px | share % | " + " | ".join(names) + " |",
             "|---" * (len(names) + 2) + "|"]
    for band in bands:
        if band not in first:
            continue
        cells = []
        for n in names:
            b = rows[n]["by_magnitude"].get(band)
            scale = "-" if b is None or b["scale"] is None else f"{b['scale']:.3f}"
            cells.append("-" if b is None else f"{b['EPE']:.2f} / {b['Fl']:.1f} / {scale}")
        lines.append(f"| {band} | {first[band]['share']:.1f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def paired_difference(a: dict, b: dict, key: str, resamples: int = 10000,
                      seed: int = 0) -> dict[str, float] | None:
    """Mean of a - b over the pairs both report, with a 95 % bootstrap interval."""
    pa, pb = a.get("per_pair") or {}, b.get("per_pair") or {}
    ids = [i for i in pa if i in pb and pa[i].get(key) is not None
           and pb[i].get(key) is not None]
    if not ids:
        return None
    d = np.array([pa[i][key] - pb[i][key] for i in ids], float)
    rng = np.random.default_rng(seed)
    boot = d[rng.integers(0, len(d), (resamples, len(d)))].mean(1)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return {"mean": float(d.mean()), "lo": float(lo), "hi": float(hi), "pairs": len(ids)}


def check_compare_names(names: list[str], specs: list[str]) -> None:
    """InputError with the valid names when an 'A:B' spec names a method that is not there."""
    for spec in specs:
        a, sep, b = spec.partition(":")
        if not sep or a not in names or b not in names:
            raise InputError(f"--compare {spec!r}: want 'A:B' with A and B among "
                             f"{sorted(names)}")


def compare_lines(rows: dict[str, dict], specs: list[str]) -> list[str]:
    """One line per 'A:B' spec: paired differences with bootstrap intervals."""
    check_compare_names(list(rows), specs)
    out = []
    for spec in specs:
        a, _, b = spec.partition(":")
        parts = []
        for key in PER_PAIR:
            r = paired_difference(rows[a], rows[b], key)
            if r is not None:
                parts.append(f"{key} {r['mean']:+.2f} [{r['lo']:+.2f}, {r['hi']:+.2f}]")
        out.append(f"{a} - {b}: " + ("; ".join(parts) or "no per-pair numbers") +
                   " (mean, 95 % bootstrap interval over pairs)")
    return out


def merged_reports(paths: list[Path]) -> dict[str, dict]:
    """The `results` of several reports (`--out`), later files winning on equal names."""
    rows: dict[str, dict] = {}
    for path in paths:
        try:
            rows.update(json.loads(Path(path).read_text())["results"])
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise InputError(f"{path}: not an accuracy report ({exc})") from None
    return rows


def report_text(rows: dict[str, dict], per_class: bool = False, compare: list[str] = (),
                by_magnitude: bool = False) -> str:
    """The Markdown tables of a report (and the paired differences of `compare`)."""
    parts = [markdown_table(rows)]
    if per_class:
        for metric in ("EPE", "Fl"):
            parts.append(f"\nPer class, {metric} ({'px' if metric == 'EPE' else '%'}):\n")
            parts.append(per_class_table(rows, metric))
    if by_magnitude:
        parts.append("\nBy ground-truth magnitude (visible pixels where the benchmark marks "
                     "them), EPE px / Fl % / scale (flow length along the true direction over "
                     "the true length; 1 = unbiased):\n")
        parts.append(magnitude_table(rows))
    parts.extend(compare_lines(rows, list(compare)))
    return "\n".join(parts)


def open_benchmark(bench: Path, kitti: bool = False, camera: str = "auto") -> FlowBenchmarkLayout:
    """The benchmark's layout, checked now: a wrong folder is a DatasetError with the reason
    (and the likely right folder), not a failure after the models have loaded."""
    try:
        layout = (FlowBenchmarkLayout.kitti(bench, camera) if kitti
                  else FlowBenchmarkLayout(bench))
        if not layout.pair_ids():
            raise DatasetError(f"{bench}: no frame pairs with ground truth")
    except DatasetError as exc:
        hint = (f" (did you mean {Path(bench) / 'training'}?)"
                if (Path(bench) / "training").is_dir() else "")
        raise DatasetError(f"{exc}{hint}") from None
    return layout


def parse_input_sizes(text: str) -> list[tuple[int, int]]:
    """'HxW,HxW' as network sizes (multiples of 64), checked before any model is built."""
    from semarflow_core.estimator import check_input_size

    sizes = []
    for token in filter(None, text.split(",")):
        try:
            sizes.append(check_input_size(tuple(int(v) for v in token.split("x"))))
        except (ValueError, InputError) as exc:
            msg = exc if isinstance(exc, InputError) else "want HxW, e.g. 256x832"
            raise InputError(f"--input-sizes {token!r}: {msg}") from None
    return sizes
