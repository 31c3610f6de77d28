"""What a replay returns and stores: per-pair results, the summary, ground-truth scoring.

`ReplaySummary` is what `bags.replay.replay_bag` returns and what it stores beside the
output bag (`semarflow_metrics.json`, no arrays); `GroundTruth` scores each prediction
against the bag's ground-truth flow with the same stamp (`semarflow_core.metrics`), on
the replay's output thread (`bags.replay_output`).
"""

from __future__ import annotations

from collections import Counter, OrderedDict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from semarflow_core.errors import InputError


@dataclass
class PairResult:
    """One processed frame pair (kept for previews when `keep_results` > 0)."""

    stamp_ns: int
    prev_stamp_ns: int
    image1: np.ndarray
    image2: np.ndarray
    labels1: np.ndarray | None
    flow: np.ndarray
    flow_color: np.ndarray
    motion_boundary: np.ndarray
    occlusion: np.ndarray | None
    metrics: dict[str, Any] | None = None
    gt_flow: np.ndarray | None = None  # ground truth (invalid pixels zero), when the bag has it
    gt_valid: np.ndarray | None = None


@dataclass
class ReplaySummary:
    """What a replay did: counts, skips by reason, timing and (with ground truth) metrics."""

    in_bag: str
    out_bag: str
    pairs_processed: int = 0
    frames_synced: int = 0
    skipped: dict[str, int] = field(default_factory=dict)
    output_counts: dict[str, int] = field(default_factory=dict)
    copied_messages: int = 0
    elapsed_s: float = 0.0
    model_s: float = 0.0
    post_s: float = 0.0
    metrics: dict[str, Any] | None = None
    pairs_evaluated: int = 0
    per_pair_metrics: list[dict[str, Any]] = field(default_factory=list)
    results: list[PairResult] = field(default_factory=list)
    sync_stats: dict[str, int] = field(default_factory=dict)
    device: str = ""
    precision: str = ""
    engine: str = ""
    refine: str = "none"

    @property
    def fps(self) -> float:
        return self.pairs_processed / self.elapsed_s if self.elapsed_s > 0 else 0.0

    def lines(self) -> list[str]:
        """Human-readable summary lines."""
        out = [
            f"replayed {self.in_bag} -> {self.out_bag}",
            f"pairs processed: {self.pairs_processed} (synchronized frames: "
            f"{self.frames_synced}) in {self.elapsed_s:.1f} s, {self.fps:.2f} pairs/s "
            f"({self.engine} {self.precision} on {self.device}"
            f"{'' if self.refine == 'none' else f', {self.refine} refinement'}; "
            f"model {self.model_s:.1f} s, "
            f"post-processing and writing {self.post_s:.1f} s on a second thread)",
        ]
        if self.skipped:
            why = ", ".join(f"{k}: {v}" for k, v in sorted(self.skipped.items()))
            out.append(f"skipped: {why}")
        else:
            out.append("skipped: none")
        if self.copied_messages:
            out.append(f"copied input messages: {self.copied_messages}")
        if self.metrics is not None:
            m = self.metrics
            out.append(
                f"ground truth ({self.pairs_evaluated} pairs): EPE {m['EPE_all']:.3f} px, "
                f"Fl {m['Fl_all']:.2f} %"
            )
        return out

    def to_json(self) -> dict[str, Any]:
        """The JSON stored beside the output bag (no arrays)."""
        return {
            "in_bag": self.in_bag,
            "out_bag": self.out_bag,
            "pairs_processed": self.pairs_processed,
            "frames_synced": self.frames_synced,
            "pairs_evaluated": self.pairs_evaluated,
            "skipped": dict(self.skipped),
            "metrics": plain(self.metrics),
            "per_pair": plain(self.per_pair_metrics),
            "device": self.device,
            "precision": self.precision,
            "engine": self.engine,
            "refine": self.refine,
            "elapsed_s": self.elapsed_s,
        }


def plain(obj: Any) -> Any:
    """Strip the raw count tables of `metrics` results and make numbers JSON-plain."""
    if isinstance(obj, dict):
        return {k: plain(v) for k, v in obj.items()
                if k not in ("counts", "class_counts", "magnitude_counts")}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def _gt_valid(gt: np.ndarray) -> np.ndarray:
    """Valid ground truth: both components finite (invalid pixels are NaN)."""
    return np.isfinite(gt[..., 0]) & np.isfinite(gt[..., 1])


class GroundTruth:
    """Scores predictions against ground-truth flow with the same stamp; either may come
    first (at most 16 of each wait). Runs on the output thread."""

    def __init__(self, summary: ReplaySummary, skipped: Counter[str]) -> None:
        self.summary = summary
        self.skipped = skipped  # counted on the output thread, merged at the end
        self.evals: list[dict[str, Any]] = []
        self._gt: OrderedDict[int, np.ndarray] = OrderedDict()
        self._pred: OrderedDict[int, tuple[np.ndarray, np.ndarray | None]] = OrderedDict()

    def add_gt(self, stamp: int, gt: np.ndarray) -> None:
        """Ground-truth flow of the pair stamped `stamp` (invalid pixels NaN)."""
        if stamp in self._pred:
            self._evaluate(stamp, *self._pred.pop(stamp), gt)
            return
        self._gt[stamp] = gt
        while len(self._gt) > 16:
            self._gt.popitem(last=False)

    def add_prediction(self, stamp: int, flow: np.ndarray, labels: np.ndarray | None) -> None:
        """The flow of the pair stamped `stamp` and its previous frame's trainIds."""
        if stamp in self._gt:
            self._evaluate(stamp, flow, labels, self._gt.pop(stamp))
            return
        self._pred[stamp] = (flow, labels)
        while len(self._pred) > 16:
            self._pred.popitem(last=False)
            self.skipped["no ground truth for pair"] += 1

    @property
    def unmatched(self) -> int:
        """Predictions still waiting for their ground truth."""
        return len(self._pred)

    def _evaluate(self, stamp: int, pred: np.ndarray, sem1: np.ndarray | None,
                  gt: np.ndarray) -> None:
        from semarflow_core import metrics

        if gt.shape != pred.shape:
            self.skipped["ground truth of wrong size"] += 1
            return
        valid = _gt_valid(gt)
        if not valid.any():
            self.skipped["ground truth without valid pixels"] += 1
            return
        gt_clean = np.where(valid[..., None], gt, np.float32(0.0))
        try:
            res = metrics.evaluate_pair(pred, gt_clean, valid, semantic=sem1)
        except InputError:  # a non-finite prediction: not scored as if it were zero
            self.skipped["non-finite flow (not evaluated)"] += 1
            return
        self.evals.append(res)
        self.summary.per_pair_metrics.append(
            {"stamp_ns": stamp, "EPE_all": res["EPE_all"], "Fl_all": res["Fl_all"]})
        for r in self.summary.results:
            if r.stamp_ns == stamp:
                r.metrics = plain(res)
                r.gt_flow, r.gt_valid = gt_clean, valid
