"""Offline replay: run the flow model over a recorded bag and write its outputs to a bag.

The same code as the live node: `bags.frames.SyncedFrames` decodes and synchronizes the
frames with `semarflow_core.pipeline` (labelIds become trainIds on decoding), and the
pipeline's `PairGate` and `process_pair` pair each frame with the previous one, run the
`FlowEstimator` and derive colour, motion boundaries and occlusion (forward-backward
consistency). The model runs on the calling thread; the derived outputs and every write
on one output thread. Outputs are stamped with the current frame's header and written at
the current image's bag time:

    /semarflow/flow (32FC2)  /semarflow/flow_color (rgb8)
    /semarflow/motion_boundary (mono8 0/255)  /semarflow/occlusion (mono8, on request)

If the bag has ground-truth flow (`/ground_truth/flow`, 32FC2, previous -> current,
stamped with the current frame), EPE / Fl are computed with `semarflow_core.metrics` and
stored in the output bag (`semarflow_metrics.json` in the bag directory and metadata
custom_data `semarflow.metrics`).
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections import Counter, OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bags import topics as bag_topics
from bags.errors import BAG_IO_ERRORS, BagError
from bags.frames import SyncedFrames
from bags.reader import BagReader
from bags.writer import BagWriter, check_bag_output
from semarflow_core import image_msg
from semarflow_core.blank_maps import NO_SEMANTICS, BlankMapModel
from semarflow_core.boundaries import BoundarySettings
from semarflow_core.errors import InputError
from semarflow_core.fileutil import exclusive_output
from semarflow_core.pipeline import OutputOptions, PairGate, PairOutputs, process_pair
from semarflow_core.sync import DEFAULT_MAX_FRAME_GAP_S, DEFAULT_SYNC_TOLERANCE_S

DEFAULT_IMAGE_TOPIC = "/camera/image_raw"
DEFAULT_SEMANTIC_TOPIC = "/camera/semantic"
DEFAULT_GT_TOPIC = "/ground_truth/flow"
OUTPUT_NS = "/semarflow"
OUTPUT_TOPICS = {name: f"{OUTPUT_NS}/{name}"  # the node's output names
                 for name in ("flow", "flow_color", "motion_boundary", "occlusion")}
METRICS_FILE = "semarflow_metrics.json"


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
            "metrics": _plain(self.metrics),
            "per_pair": _plain(self.per_pair_metrics),
            "device": self.device,
            "precision": self.precision,
            "engine": self.engine,
            "refine": self.refine,
            "elapsed_s": self.elapsed_s,
        }


def _plain(obj: Any) -> Any:
    """Strip the raw count tables of `metrics` results and make numbers JSON-plain."""
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()
                if k not in ("counts", "class_counts", "magnitude_counts")}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def _check_seconds(**values: float | None) -> None:
    for name, value in values.items():
        if value is not None and not (math.isfinite(value) and value >= 0):
            flag = "--" + name.removesuffix("_s").replace("_", "-")
            raise BagError(f"{flag} must be a finite number of seconds >= 0, got {value}")


def _gt_valid(gt: np.ndarray) -> np.ndarray:
    """Valid ground truth: both components finite (invalid pixels are NaN)."""
    return np.isfinite(gt[..., 0]) & np.isfinite(gt[..., 1])


class _GroundTruth:
    """Scores predictions against ground-truth flow with the same stamp; either may come
    first (at most 16 of each wait). Runs on the output thread."""

    def __init__(self, summary: ReplaySummary, skipped: Counter[str]) -> None:
        self.summary = summary
        self.skipped = skipped  # counted on the output thread, merged at the end
        self.evals: list[dict[str, Any]] = []
        self._gt: OrderedDict[int, np.ndarray] = OrderedDict()
        self._pred: OrderedDict[int, tuple[np.ndarray, np.ndarray | None]] = OrderedDict()

    def add_gt(self, stamp: int, gt: np.ndarray) -> None:
        if stamp in self._pred:
            self._evaluate(stamp, *self._pred.pop(stamp), gt)
            return
        self._gt[stamp] = gt
        while len(self._gt) > 16:
            self._gt.popitem(last=False)

    def add_prediction(self, stamp: int, flow: np.ndarray, labels: np.ndarray | None) -> None:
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
                r.metrics = _plain(res)
                r.gt_flow, r.gt_valid = gt_clean, valid


class _PairWriter:
    """Writes one pair's outputs under /semarflow/ at the current image's bag time, keeps
    the first `keep_results` for previews and hands the flow to the ground truth; runs on
    the output thread, where the boundaries, colour and occlusion are derived."""

    def __init__(self, writer: BagWriter, summary: ReplaySummary, gt: _GroundTruth | None,
                 keep_results: int, on_pair: Callable[[PairResult], None] | None) -> None:
        self.writer, self.summary, self.gt = writer, summary, gt
        self.keep_results, self.on_pair = keep_results, on_pair

    def __call__(self, out: PairOutputs) -> None:
        t0 = time.perf_counter()
        p, cur = out.pair.prev, out.pair.cur
        flow, bnd, color, occ = out.forward, out.motion_boundary, out.flow_color, out.occlusion
        w, stamp, fid, lt = self.writer, cur.stamp_ns, cur.header.frame_id, cur.header.log_time_ns
        w.write_image(OUTPUT_TOPICS["flow"], stamp, fid, flow, "32FC2", lt)
        w.write_image(OUTPUT_TOPICS["flow_color"], stamp, fid, color, "rgb8", lt)
        w.write_image(OUTPUT_TOPICS["motion_boundary"], stamp, fid,
                      bnd.astype(np.uint8) * np.uint8(255), "mono8", lt)
        if occ is not None:
            w.write_image(OUTPUT_TOPICS["occlusion"], stamp, fid,
                          occ.astype(np.uint8) * np.uint8(255), "mono8", lt)
        self.summary.pairs_processed += 1
        result = PairResult(stamp, p.stamp_ns, p.rgb, cur.rgb, p.labels, flow, color, bnd, occ)
        if len(self.summary.results) < self.keep_results:
            self.summary.results.append(result)
        if self.gt is not None:
            self.gt.add_prediction(stamp, flow, p.labels)
        if self.on_pair is not None:
            self.on_pair(result)
        self.summary.post_s += time.perf_counter() - t0


def replay_bag(
    in_bag: str | Path,
    out_bag: str | Path,
    *,
    estimator: Any = None,
    checkpoint: str | Path | None = None,
    device: str = "auto",
    precision: str = "auto",
    input_size: tuple[int, int] | None = None,
    engine: str = "auto",
    refine: str = "none",
    image_topic: str = DEFAULT_IMAGE_TOPIC,
    semantic_topic: str = DEFAULT_SEMANTIC_TOPIC,
    gt_topic: str | None = None,
    semantic_format: str = "trainid",
    storage: str = "mcap",
    copy_input: bool = False,
    occlusion: bool = False,
    start_s: float | None = None,
    end_s: float | None = None,
    sync_tolerance_s: float = DEFAULT_SYNC_TOLERANCE_S,
    sync_queue_size: int = 30,
    max_frame_gap_s: float = DEFAULT_MAX_FRAME_GAP_S,
    boundary: BoundarySettings | None = None,
    overwrite: bool = False,
    progress: bool = True,
    keep_results: int = 0,
    on_pair: Callable[[PairResult], None] | None = None,
) -> ReplaySummary:
    """Replay `in_bag` through the flow model and write the outputs to `out_bag`.

    Either pass a ready `estimator` (a `FlowEstimator` taking trainIds) or the arguments
    to build one. `start_s` / `end_s` are offsets in seconds from the start of the bag.
    The first `keep_results` pairs are returned in `summary.results` (for previews);
    `on_pair` is called with every pair. Raises `BagError` for unusable input; no output
    bag is left behind on failure.
    """
    in_bag, out_bag = Path(in_bag), Path(out_bag)
    check_bag_output([in_bag], out_bag, overwrite)
    _check_seconds(start_s=start_s, end_s=end_s, sync_tolerance_s=sync_tolerance_s,
                   max_frame_gap_s=max_frame_gap_s)
    if max_frame_gap_s <= 0:
        raise BagError(f"--max-frame-gap must be > 0 seconds, got {max_frame_gap_s}")
    if estimator is not None and getattr(estimator, "label_format", "trainid") != "trainid":
        # labels become trainIds when decoded (semarflow_core.pipeline): a labelId
        # estimator would convert them a second time
        raise BagError("replay_bag needs an estimator taking trainIds (label_format "
                       "'trainid'); give the bag's label format as semantic_format")
    summary = ReplaySummary(str(in_bag), str(out_bag))
    skipped: Counter[str] = Counter()
    post_skipped: Counter[str] = Counter()  # counted on the output thread
    options = OutputOptions(boundary or BoundarySettings(), occlusion)

    with BagReader(in_bag) as reader:
        has_gt, gt_topic = _check_topics(reader, image_topic, gt_topic, copy_input)
        if estimator is None:
            estimator = _build_estimator(checkpoint, device, precision, input_size, engine,
                                         refine)
        uses_sem = bool(estimator.uses_semantics)
        if uses_sem and semantic_topic == NO_SEMANTICS:  # camera only: blank label maps
            uses_sem, estimator = False, BlankMapModel(estimator)
        elif uses_sem:
            bag_topics.require_semantic_topic(reader, semantic_topic, model_optional=True)
            bag_topics.check_lossless_semantic(reader, semantic_topic)
        start_ns = None if start_s is None else reader.start_ns + round(start_s * 1e9)
        stop_ns = None if end_s is None else reader.start_ns + round(end_s * 1e9)
        if start_ns is not None and stop_ns is not None and stop_ns <= start_ns:
            raise BagError(f"--end ({end_s} s) must be after --start ({start_s} s)")
        specs = {t: reader.copy_spec(t) for t in reader.topics} if copy_input else {}
        total = reader.counts.get(image_topic, 0) if start_s is None and end_s is None else None
        bar = _progress(total, progress)
        for key in ("device", "precision", "engine"):
            setattr(summary, key, str(getattr(estimator, key, "")))
        summary.refine = str(getattr(estimator, "refine", "none"))
        gt = _GroundTruth(summary, post_skipped) if has_gt else None
        writer = BagWriter(out_bag, storage, overwrite=overwrite)
        t_start = time.perf_counter()
        with exclusive_output(out_bag), _Output(writer) as out:
            def on_raw(m: Any) -> None:  # copy every message, count camera frames
                if copy_input:
                    out.submit(_copy, writer, specs[m.topic], m, in_bag)
                    summary.copied_messages += 1
                if m.topic == image_topic:
                    bar.update(1)

            def on_gt(topic: str, stamp: int, msg: Any) -> None:
                out.submit(gt.add_gt, stamp, image_msg.image_to_flow(msg))

            frames = SyncedFrames(
                reader, image_topic, semantic_topic if uses_sem else None, skipped,
                semantic_format=semantic_format, sync_tolerance_s=sync_tolerance_s,
                queue_size=sync_queue_size, max_frame_gap_s=max_frame_gap_s,
                other_topics={gt_topic: "ground-truth flow"} if has_gt else None,
                on_other=on_gt, read_all=copy_input, on_raw=on_raw, start_ns=start_ns,
                stop_ns=stop_ns)
            write_pair = _PairWriter(writer, summary, gt, keep_results, on_pair)
            gate = PairGate(max_frame_gap_s)  # the node's pairing rules
            for frame in frames:
                summary.frames_synced += 1
                pair, broken = gate.push(frame)
                if pair is None:
                    skipped[broken.label if broken else "first frame (no previous frame)"] += 1
                    continue
                try:
                    res = process_pair(estimator, pair, options)
                except InputError as exc:
                    skipped["rejected by the estimator"] += 1
                    reader.note_skip(image_topic, f"{in_bag}: pair at {frame.stamp_ns} ns: {exc}")
                    continue
                summary.model_s += res.model_s
                out.submit(write_pair, res)
            out.drain()
            bar.close()
            summary.elapsed_s = time.perf_counter() - t_start
            summary.sync_stats = frames.sync.stats()
            if gt is not None and gt.unmatched:
                skipped["no ground truth for pair"] += gt.unmatched
            skipped.update(post_skipped)
            _finish(writer, summary, skipped, gt, in_bag)
    return summary


def _check_topics(reader: BagReader, image_topic: str, gt_topic: str | None,
                  copy_input: bool) -> tuple[bool, str]:
    """Check the camera and ground-truth topics (and, with copy_input, that the bag has
    no outputs of ours); returns (has ground truth, ground-truth topic)."""
    bag_topics.require_camera_topic(reader, image_topic)
    has_gt = bag_topics.require_gt_topic(reader, gt_topic or DEFAULT_GT_TOPIC,
                                         given=gt_topic is not None)
    if copy_input and set(OUTPUT_TOPICS.values()) & set(reader.topics):
        raise BagError(f"{reader.path}: already has {OUTPUT_NS}/ topics; cannot --copy-input "
                       "into the same topic names")
    return has_gt, gt_topic or DEFAULT_GT_TOPIC


def _finish(writer: BagWriter, summary: ReplaySummary, skipped: Counter[str],
            gt: _GroundTruth | None, in_bag: Path) -> None:
    """Summary, metrics and metadata into the output bag (or BagError: no pair at all)."""
    from semarflow_core import metrics

    summary.skipped = dict(skipped)
    if gt is not None and gt.evals:
        summary.metrics = _plain(metrics.aggregate(gt.evals))
        summary.pairs_evaluated = len(gt.evals)
    if summary.pairs_processed == 0:
        why = ", ".join(f"{k}: {v}" for k, v in sorted(skipped.items())) or "no frames"
        raise BagError(f"{in_bag}: no frame pairs could be processed ({why})")
    summary.output_counts = dict(writer.counts)
    writer.add_file(METRICS_FILE, json.dumps(summary.to_json(), indent=2, sort_keys=True) + "\n")
    if summary.metrics is not None:
        writer.set_metadata("semarflow.metrics", json.dumps(
            {k: v for k, v in summary.metrics.items() if k != "per_class"}))
    writer.set_metadata("semarflow.source_bag", str(in_bag))
    writer.set_metadata("semarflow.pairs", str(summary.pairs_processed))


def _copy(writer: BagWriter, spec: Any, m: Any, in_bag: Path) -> None:
    try:
        writer.copy(spec, m.topic, m.raw, m.log_time_ns)
    except BAG_IO_ERRORS as exc:
        raise BagError(f"{in_bag}: topic {m.topic} message {m.index}: cannot copy: {exc}") from exc


class _Output:
    """One background thread that owns the output bag: it opens it, runs post-processing
    and every write in order (so the model works on the next pair meanwhile), and closes
    or aborts it (sqlite3 connections must stay on the thread that opened them). At most
    `depth` tasks are queued; a task's exception is re-raised at the next submit or drain."""

    def __init__(self, writer: BagWriter, depth: int = 4) -> None:
        from concurrent.futures import ThreadPoolExecutor

        self.writer = writer
        self.depth = depth
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="replay-out")
        self._futures: deque[Any] = deque()

    def submit(self, fn: Callable[..., None], *args: Any) -> None:
        while self._futures and (self._futures[0].done() or len(self._futures) >= self.depth):
            self._futures.popleft().result()
        self._futures.append(self._pool.submit(fn, *args))

    def drain(self) -> None:
        while self._futures:
            self._futures.popleft().result()

    def __enter__(self) -> _Output:
        try:
            self._pool.submit(self.writer.__enter__).result()
        except BaseException:
            self._pool.shutdown(wait=True)
            raise
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        try:
            if exc_type is None:
                try:
                    self.drain()
                except BaseException as err:
                    exc_type, exc, tb = type(err), err, err.__traceback__
                    self._pool.submit(self.writer.__exit__, exc_type, exc, tb).result()
                    raise
            else:
                for f in self._futures:
                    f.cancel()
            self._pool.submit(self.writer.__exit__, exc_type, exc, tb).result()
        finally:
            self._pool.shutdown(wait=True)
            self._futures.clear()


def _build_estimator(checkpoint: Any, device: str, precision: str,
                     input_size: tuple[int, int] | None, engine: str = "auto",
                     refine: str = "none") -> Any:
    from semarflow_core.estimator import FlowEstimator

    kwargs: dict[str, Any] = {"checkpoint": checkpoint, "device": device,
                              "precision": precision, "engine": engine, "refine": refine}
    if input_size is not None:
        kwargs["input_size"] = tuple(input_size)
    return FlowEstimator(**kwargs)  # trainIds: labelIds are converted on decoding


class _NoBar:
    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(total: int | None, enabled: bool) -> Any:
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, unit="frame", desc="replay", file=sys.stderr, dynamic_ncols=True,
                smoothing=0.1)
