"""Flow accuracy exactly as the KITTI devkit defines it: EPE and Fl.

* EPE: mean endpoint error ``|pred - gt|`` over valid pixels, in pixels.
* Fl: share of valid pixels that are outliers, i.e. error > 3 px AND > 5 % of the
  ground-truth magnitude, in percent.

Regions: ``all`` (valid in flow_occ), ``noc`` (valid in flow_noc), ``occ`` (valid in
flow_occ but not in flow_noc), ``fg`` / ``bg`` (split by obj_map), and a per-class
table over a trainId map of frame 1 (as Table 5 of the paper), and a table by
ground-truth magnitude (`MAGNITUDE_BANDS`): where in the range of motions a method is
imprecise, and whether it under- or over-estimates the length of the flow (``scale``).

`evaluate_pair` returns the metrics of one image together with the raw counts, so
that `aggregate` can either average per image (what the paper's code reports) or
pool pixels over the whole set (what the KITTI devkit does, ``pooled=True``).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from semarflow_core.errors import InputError
from semarflow_core.labels import NUM_CLASSES, TRAIN_CLASSES, validate_label_map

OUTLIER_ABS_PX = 3.0
OUTLIER_REL = 0.05
REGIONS = ("all", "noc", "occ", "fg", "bg")
# |gt| bands in pixels (lower bound inclusive), for the table by magnitude
MAGNITUDE_BANDS = ((0.0, 5.0), (5.0, 10.0), (10.0, 20.0), (20.0, 40.0), (40.0, 80.0),
                   (80.0, float("inf")))


def endpoint_error(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Per-pixel endpoint error (H x W float64)."""
    diff = np.asarray(pred, np.float64) - np.asarray(gt, np.float64)
    return np.sqrt(diff[..., 0] ** 2 + diff[..., 1] ** 2)


def outliers(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """KITTI outlier map: error > 3 px and > 5 % of |gt| (H x W bool)."""
    err = endpoint_error(pred, gt)
    mag = np.sqrt(np.asarray(gt, np.float64)[..., 0] ** 2 + np.asarray(gt, np.float64)[..., 1] ** 2)
    return (err > OUTLIER_ABS_PX) & (err > OUTLIER_REL * mag)


def _size(shape: tuple[int, ...]) -> str:
    return f"{shape[1]}x{shape[0]}"


def _mask(name: str, arr: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray | None:
    if arr is None:
        return None
    m = np.asarray(arr)
    if m.shape[:2] != shape:
        raise InputError(f"{name} has size {_size(m.shape)}, flow has {_size(shape)}")
    return m.astype(bool) if m.dtype == bool else m > 0


def _counts(err: np.ndarray, out: np.ndarray, mask: np.ndarray) -> list[float]:
    return [int(mask.sum()), float(err[mask].sum()), int(out[mask].sum())]


def band_name(lo: float, hi: float) -> str:
    return f"{lo:g}-{hi:g}" if np.isfinite(hi) else f"{lo:g}+"


def _magnitude_counts(pred: np.ndarray, gt: np.ndarray, err: np.ndarray, out: np.ndarray,
                      mask: np.ndarray) -> dict[str, list[float]]:
    """Per |gt| band: [pixels, EPE sum, outliers, sum of the prediction's component along
    the true direction, sum of |gt|] over `mask` (their ratio is the band's ``scale``)."""
    g = np.asarray(gt, np.float64)
    mag = np.sqrt(g[..., 0] ** 2 + g[..., 1] ** 2)
    along = (np.asarray(pred, np.float64) * g).sum(axis=2) / np.maximum(mag, 1e-9)
    counts = {}
    for lo, hi in MAGNITUDE_BANDS:
        m = mask & (mag >= lo) & (mag < hi)
        if m.any():
            counts[band_name(lo, hi)] = [*_counts(err, out, m), float(along[m].sum()),
                                         float(mag[m].sum())]
    return counts


def _magnitude_table(counts: dict[str, list[float]]) -> dict[str, dict[str, float]]:
    total = sum(c[0] for c in counts.values())
    ordered = [band_name(lo, hi) for lo, hi in MAGNITUDE_BANDS]
    return {name: {"share": 100.0 * counts[name][0] / max(total, 1),
                   "EPE": counts[name][1] / counts[name][0],
                   "Fl": 100.0 * counts[name][2] / counts[name][0],
                   # None where every true flow of the band is zero (no direction)
                   "scale": counts[name][3] / counts[name][4] if counts[name][4] > 0
                   else None,
                   "pixels": int(counts[name][0])}
            for name in ordered if name in counts}


def _metrics_from_counts(counts: dict[str, list[float]]) -> dict[str, float]:
    result: dict[str, float] = {}
    for region, (n, epe_sum, n_out) in counts.items():
        if n > 0:
            result[f"EPE_{region}"] = epe_sum / n
            result[f"Fl_{region}"] = 100.0 * n_out / n
    return result


def evaluate_pair(
    pred: np.ndarray,
    gt: np.ndarray,
    valid_occ: np.ndarray,
    valid_noc: np.ndarray | None = None,
    obj_map: np.ndarray | None = None,
    semantic: np.ndarray | None = None,
) -> dict[str, Any]:
    """Metrics of one flow field against KITTI-style ground truth.

    pred, gt: H x W x 2; valid_occ: H x W (valid in flow_occ); valid_noc: H x W (flow_noc
    valid), obj_map: H x W (> 0 = moving object), semantic: H x W trainIds of frame 1.
    Returns ``EPE_*``/``Fl_*`` for every region the inputs allow, ``per_class`` when a
    semantic map is given, ``by_magnitude`` (per |gt| band, over the visible pixels where
    valid_noc is given, else all valid ones: share, EPE, Fl and ``scale`` = the mean length
    of the prediction along the true direction over the mean true length, 1 = unbiased),
    and ``counts`` / ``magnitude_counts`` (raw sums used by `aggregate`).
    """
    pred = np.asarray(pred)
    gt = np.asarray(gt)
    if pred.ndim != 3 or pred.shape[2] != 2 or gt.ndim != 3 or gt.shape[2] != 2:
        raise InputError(f"flow must be H x W x 2, got {pred.shape} and {gt.shape}")
    if pred.shape != gt.shape:
        raise InputError(
            f"prediction is {_size(pred.shape)}, ground truth {_size(gt.shape)}"
        )
    shape = gt.shape[:2]
    occ = _mask("valid_occ", valid_occ, shape)
    noc = _mask("valid_noc", valid_noc, shape)
    obj = _mask("obj_map", obj_map, shape)
    assert occ is not None
    nonfinite = ~np.isfinite(pred).all(axis=2) & occ
    if nonfinite.any():  # NaN would silently score as an inlier of zero error
        raise InputError(f"prediction is NaN or Inf at {int(nonfinite.sum())} of "
                         f"{int(occ.sum())} evaluated pixels; a prediction must be finite "
                         "wherever there is ground truth")
    err = endpoint_error(pred, gt)
    out = outliers(pred, gt)
    counts = {"all": _counts(err, out, occ)}
    if noc is not None:
        noc = noc & occ
        counts["noc"] = _counts(err, out, noc)
        counts["occ"] = _counts(err, out, occ & ~noc)
    if obj is not None:
        counts["fg"] = _counts(err, out, occ & obj)
        counts["bg"] = _counts(err, out, occ & ~obj)
    result: dict[str, Any] = _metrics_from_counts(counts)
    result["counts"] = counts
    mag_counts = _magnitude_counts(pred, gt, err, out, noc if noc is not None else occ)
    result["magnitude_counts"] = mag_counts
    result["by_magnitude"] = _magnitude_table(mag_counts)
    if semantic is not None:
        sem = validate_label_map(semantic, "trainid", source="semantic map",
                                 hint="trainIds (convert labelIds first)")
        if sem.shape[:2] != shape:
            raise InputError(f"semantic map has size {_size(sem.shape)}, flow has {_size(shape)}")
        class_counts = {}
        for cls in range(NUM_CLASSES):
            mask = occ & (sem == cls)
            if mask.any():
                class_counts[TRAIN_CLASSES[cls]] = _counts(err, out, mask)
        result["class_counts"] = class_counts
        result["per_class"] = _per_class_table(class_counts, int(occ.sum()))
    return result


def _per_class_table(
    class_counts: dict[str, list[float]], total: int
) -> dict[str, dict[str, float]]:
    table = {}
    for name, (n, epe_sum, n_out) in class_counts.items():
        table[name] = {
            "share": 100.0 * n / max(total, 1),
            "EPE": epe_sum / n,
            "Fl": 100.0 * n_out / n,
            "pixels": int(n),
        }
    return table


def _sum_counts(per_image: Iterable[dict[str, list[float]]]) -> dict[str, list[float]]:
    """Add up the count lists ([pixels, EPE sum, outliers, ...]) per key over images."""
    totals: dict[str, list[float]] = {}
    for counts in per_image:
        for key, c in counts.items():
            t = totals.setdefault(key, [0] * len(c))
            for i, v in enumerate(c):
                t[i] += v
    return totals


EMPTY_OCC = ("skip", "zero")
RESIZE_MODES = ("align_corners", "half_pixel")


def resize_flow_half_pixel(pred: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """The release's resize of a prediction (h x w x 2) to the ground truth's H x W:
    u x W / w, v x H / h, then OpenCV's bilinear resize (half-pixel centres)
    (docs/method.md, "Evaluation", "Release:"; `run.val_resize: half_pixel`)."""
    import cv2

    h, w = pred.shape[:2]
    big_h, big_w = int(shape[0]), int(shape[1])
    scaled = np.array(pred, dtype=np.float32, copy=True)
    scaled[..., 0] = scaled[..., 0] / w * big_w
    scaled[..., 1] = scaled[..., 1] / h * big_h
    return cv2.resize(scaled, (big_w, big_h), interpolation=cv2.INTER_LINEAR)


def _per_image_means(results: list[dict[str, Any]], empty_occ: str) -> dict[str, float]:
    """Means of the per-image values; with `empty_occ` "zero" (the release) an image whose
    occ region is empty counts as EPE_occ = 0 instead of being left out."""
    if empty_occ not in EMPTY_OCC:
        raise InputError(f"empty_occ must be one of {', '.join(EMPTY_OCC)}, got {empty_occ!r}")
    out: dict[str, float] = {}
    for region in REGIONS:
        for key in (f"EPE_{region}", f"Fl_{region}"):
            if key == "EPE_occ" and empty_occ == "zero":
                values = [r.get(key, 0.0) for r in results if "occ" in r["counts"]]
            else:
                values = [r[key] for r in results if key in r]
            if values:
                out[key] = float(np.mean(values))
    return out


def aggregate(results: list[dict[str, Any]], pooled: bool = False,
              empty_occ: str = "skip") -> dict[str, Any]:
    """Combine `evaluate_pair` results over a set of images.

    Per image (default, as the paper's code): each metric is the mean of the per-image
    values over the images where that region is non-empty (`empty_occ` "zero": images
    without occluded pixels count as EPE_occ 0, as the release counts them). ``pooled=True``
    (KITTI devkit): errors and outliers summed over all pixels of all images.
    Per-class and per-magnitude rows are always pooled (shares are meaningless per image).
    """
    if not results:
        raise InputError("nothing to aggregate: no evaluated pairs")
    summary: dict[str, Any] = {"pairs": len(results)}
    totals = _sum_counts(r["counts"] for r in results)
    if pooled:
        summary.update(_metrics_from_counts(totals))
    else:
        summary.update(_per_image_means(results, empty_occ))
    if all("class_counts" in r for r in results):
        class_totals = _sum_counts(r["class_counts"] for r in results)
        ordered = {n: class_totals[n] for n in TRAIN_CLASSES if n in class_totals}
        summary["per_class"] = _per_class_table(ordered, int(totals["all"][0]))
    if all("magnitude_counts" in r for r in results):
        summary["by_magnitude"] = _magnitude_table(
            _sum_counts(r["magnitude_counts"] for r in results))
    return summary
