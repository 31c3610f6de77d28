"""Offline replay: run the flow model over a recorded bag and write its outputs to a bag.

The same code as the live node: `semarflow_core.sync.StampSynchronizer` pairs images with
semantic maps by header stamp, `semarflow_core.estimator.FlowEstimator` estimates the flow
from the previous synchronized frame to the current one, and `semarflow_core.boundaries`
derives motion boundaries (and occlusion from forward-backward consistency). Outputs are
stamped with the current frame's header and written at the current image's bag time:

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
from bags.errors import BagError
from bags.reader import BagReader
from bags.typesys import header_stamp_ns
from bags.writer import BagWriter, check_bag_output
from semarflow_core.errors import InputError
from semarflow_core.fileutil import exclusive_output
from semarflow_core.sync import DEFAULT_MAX_FRAME_GAP_S, DEFAULT_SYNC_TOLERANCE_S

DEFAULT_IMAGE_TOPIC = "/camera/image_raw"
DEFAULT_SEMANTIC_TOPIC = "/camera/semantic"
DEFAULT_GT_TOPIC = "/ground_truth/flow"
OUTPUT_NS = "/semarflow"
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

    @property
    def fps(self) -> float:
        return self.pairs_processed / self.elapsed_s if self.elapsed_s > 0 else 0.0

    def lines(self) -> list[str]:
        """Human-readable summary lines."""
        out = [
            f"replayed {self.in_bag} -> {self.out_bag}",
            f"pairs processed: {self.pairs_processed} (synchronized frames: "
            f"{self.frames_synced}) in {self.elapsed_s:.1f} s, {self.fps:.2f} pairs/s "
            f"({self.engine} {self.precision} on {self.device}; model {self.model_s:.1f} s, "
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
            "elapsed_s": self.elapsed_s,
        }


def _plain(obj: Any) -> Any:
    """Strip the raw count tables of `metrics` results and make numbers JSON-plain."""
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items() if k not in ("counts", "class_counts")}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


@dataclass
class _Frame:
    stamp_ns: int
    log_time_ns: int
    frame_id: str
    rgb: np.ndarray
    labels: np.ndarray | None


def _check_seconds(**values: float | None) -> None:
    for name, value in values.items():
        if value is not None and not (math.isfinite(value) and value >= 0):
            flag = "--" + name.removesuffix("_s").replace("_", "-")
            raise BagError(f"{flag} must be a finite number of seconds >= 0, got {value}")


def _gt_valid(gt: np.ndarray) -> np.ndarray:
    """Valid ground truth: both components finite (invalid pixels are NaN)."""
    return np.isfinite(gt[..., 0]) & np.isfinite(gt[..., 1])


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
    boundary_kwargs: dict[str, Any] | None = None,
    overwrite: bool = False,
    progress: bool = True,
    keep_results: int = 0,
    on_pair: Callable[[PairResult], None] | None = None,
) -> ReplaySummary:
    """Replay `in_bag` through the flow model and write the outputs to `out_bag`.

    Either pass a ready `estimator` (a `FlowEstimator`) or the arguments to build one.
    `start_s` / `end_s` are offsets in seconds from the start of the bag. The first
    `keep_results` pairs are returned in `summary.results` (for previews); `on_pair` is
    called with every pair. Raises `BagError` for unusable input; no output bag is left
    behind on failure.
    """
    from semarflow_core import boundaries, compressed_image, flow_viz, image_msg, metrics
    from semarflow_core.labels import labelid_to_trainid
    from semarflow_core.sync import StampSynchronizer, pair_break

    in_bag, out_bag = Path(in_bag), Path(out_bag)
    check_bag_output([in_bag], out_bag, overwrite)
    _check_seconds(start_s=start_s, end_s=end_s, sync_tolerance_s=sync_tolerance_s,
                   max_frame_gap_s=max_frame_gap_s)
    if max_frame_gap_s <= 0:
        raise BagError(f"--max-frame-gap must be > 0 seconds, got {max_frame_gap_s}")
    summary = ReplaySummary(str(in_bag), str(out_bag))
    skipped: Counter[str] = Counter()
    boundary_kwargs = dict(boundary_kwargs or {})

    with BagReader(in_bag) as reader:
        bag_topics.require_camera_topic(reader, image_topic)
        has_gt = bag_topics.require_gt_topic(reader, gt_topic or DEFAULT_GT_TOPIC,
                                             given=gt_topic is not None)
        gt_topic = gt_topic or DEFAULT_GT_TOPIC
        if estimator is None:
            estimator = _build_estimator(checkpoint, device, precision, input_size,
                                         semantic_format, engine)
        uses_sem = bool(estimator.uses_semantics)
        topics = reader.topics
        if uses_sem:
            bag_topics.require_semantic_topic(reader, semantic_topic, model_optional=True)
            bag_topics.check_lossless_semantic(reader, semantic_topic)
        wanted = {image_topic} | ({semantic_topic} if uses_sem else set())
        if has_gt:
            wanted.add(gt_topic)
        read_topics = None if copy_input else wanted
        start_ns = None if start_s is None else reader.start_ns + round(start_s * 1e9)
        stop_ns = None if end_s is None else reader.start_ns + round(end_s * 1e9)
        if start_ns is not None and stop_ns is not None and stop_ns <= start_ns:
            raise BagError(f"--end ({end_s} s) must be after --start ({start_s} s)")
        specs = {t: reader.copy_spec(t) for t in topics} if copy_input else {}

        sync = StampSynchronizer(sync_tolerance_s, sync_queue_size, require_semantic=uses_sem,
                                 jump_reset_s=max_frame_gap_s)
        total = reader.counts.get(image_topic, 0) if start_s is None and end_s is None else None
        bar = _progress(total, progress)
        gt_pending: OrderedDict[int, np.ndarray] = OrderedDict()
        pred_pending: OrderedDict[int, tuple[np.ndarray, np.ndarray | None]] = OrderedDict()
        evals: list[dict[str, Any]] = []
        prev: _Frame | None = None
        t_start = time.perf_counter()
        summary.device = str(getattr(estimator, "device", ""))
        summary.precision = str(getattr(estimator, "precision", ""))
        summary.engine = str(getattr(estimator, "engine", ""))
        out_names = {
            "flow": f"{OUTPUT_NS}/flow",
            "color": f"{OUTPUT_NS}/flow_color",
            "boundary": f"{OUTPUT_NS}/motion_boundary",
            "occlusion": f"{OUTPUT_NS}/occlusion",
        }
        if copy_input and set(out_names.values()) & set(topics):
            raise BagError(
                f"{in_bag}: already has {OUTPUT_NS}/ topics; cannot --copy-input into the same "
                "topic names"
            )

        post_skipped: Counter[str] = Counter()  # counted on the output thread

        def evaluate(stamp: int, pred: np.ndarray, sem1: np.ndarray | None,
                     gt: np.ndarray) -> None:
            if gt.shape != pred.shape:
                post_skipped["ground truth of wrong size"] += 1
                return
            valid = _gt_valid(gt)
            if not valid.any():
                post_skipped["ground truth without valid pixels"] += 1
                return
            gt_clean = np.where(valid[..., None], gt, np.float32(0.0))
            try:
                res = metrics.evaluate_pair(pred, gt_clean, valid, semantic=sem1)
            except InputError:  # a non-finite prediction: not scored as if it were zero
                post_skipped["non-finite flow (not evaluated)"] += 1
                return
            evals.append(res)
            summary.per_pair_metrics.append(
                {"stamp_ns": stamp, "EPE_all": res["EPE_all"], "Fl_all": res["Fl_all"]}
            )
            for r in list(summary.results):
                if r.stamp_ns == stamp:
                    r.metrics = _plain(res)
                    r.gt_flow, r.gt_valid = gt_clean, valid

        def on_gt(stamp: int, gt: np.ndarray) -> None:
            if stamp in pred_pending:
                flow, sem1 = pred_pending.pop(stamp)
                evaluate(stamp, flow, sem1, gt)
            else:
                gt_pending[stamp] = gt
                while len(gt_pending) > 16:
                    gt_pending.popitem(last=False)

        def post(cur: _Frame, p: _Frame, res: Any, writer: BagWriter) -> None:
            """Everything after the model, on the output thread (overlaps the next pair)."""
            t0 = time.perf_counter()
            flow = res.forward
            occ = (boundaries.occlusion_from_fb(flow, res.backward)
                   if occlusion and res.backward is not None else None)
            train1 = p.labels
            if train1 is not None and semantic_format == "labelid":
                train1 = labelid_to_trainid(train1)
            bnd = boundaries.motion_boundaries(flow, labels=train1, **boundary_kwargs)
            color = flow_viz.flow_to_color(flow)
            lt, fid = cur.log_time_ns, cur.frame_id
            writer.write_image(out_names["flow"], cur.stamp_ns, fid, flow, "32FC2", lt)
            writer.write_image(out_names["color"], cur.stamp_ns, fid, color, "rgb8", lt)
            writer.write_image(out_names["boundary"], cur.stamp_ns, fid,
                               bnd.astype(np.uint8) * np.uint8(255), "mono8", lt)
            if occ is not None:
                writer.write_image(out_names["occlusion"], cur.stamp_ns, fid,
                                   occ.astype(np.uint8) * np.uint8(255), "mono8", lt)
            summary.pairs_processed += 1
            result = PairResult(cur.stamp_ns, p.stamp_ns, p.rgb, cur.rgb, p.labels, flow,
                                color, bnd, occ)
            if len(summary.results) < keep_results:
                summary.results.append(result)
            if has_gt:
                if cur.stamp_ns in gt_pending:
                    evaluate(cur.stamp_ns, flow, train1, gt_pending.pop(cur.stamp_ns))
                else:
                    pred_pending[cur.stamp_ns] = (flow, train1)
                    while len(pred_pending) > 16:
                        pred_pending.popitem(last=False)
                        post_skipped["no ground truth for pair"] += 1
            if on_pair is not None:
                on_pair(result)
            summary.post_s += time.perf_counter() - t0

        def process(cur: _Frame, out: _Output) -> None:
            nonlocal prev
            p, prev = prev, cur
            if p is None:
                skipped["first frame (no previous frame)"] += 1
                return
            broken = pair_break(p.stamp_ns, cur.stamp_ns, max_frame_gap_s)  # the node's rule
            if broken is not None:
                skipped["clock jumped backwards" if broken.kind == "backwards"
                        else "frame gap > max_frame_gap"] += 1
                return
            if p.rgb.shape != cur.rgb.shape:
                skipped["image size changed"] += 1
                return
            t0 = time.perf_counter()
            try:
                res = estimator.estimate(p.rgb, cur.rgb, p.labels, cur.labels, backward=occlusion)
            except InputError as exc:
                skipped["rejected by the estimator"] += 1
                reader.note_skip(image_topic, f"{in_bag}: pair at {cur.stamp_ns} ns: {exc}")
                return
            summary.model_s += time.perf_counter() - t0
            out.submit(post, cur, p, res, out.writer)

        def take(pairs: list[Any], out: _Output) -> None:
            for pair in pairs:
                frame: _Frame = pair.image
                if pair.semantic is not None:
                    if pair.semantic.shape != frame.rgb.shape[:2]:
                        skipped["semantic map size differs from image"] += 1
                        continue
                    frame.labels = pair.semantic
                summary.frames_synced += 1
                process(frame, out)

        writer = BagWriter(out_bag, storage, overwrite=overwrite)
        with exclusive_output(out_bag), _Output(writer) as out:
            for m in reader.messages(read_topics, start_ns=start_ns, stop_ns=stop_ns,
                                     decode=False):
                if copy_input:
                    spec = specs[m.topic]
                    out.submit(_copy, writer, spec, m, in_bag)
                    summary.copied_messages += 1
                if m.topic not in wanted:
                    continue
                where = f"{in_bag}: topic {m.topic} message {m.index}"
                try:
                    msg = reader.decode(m.raw, m.msgtype)
                except Exception as exc:
                    skipped[f"undecodable {m.topic} message"] += 1
                    reader.note_skip(m.topic, f"{where}: cannot decode: {exc}")
                    continue
                try:
                    stamp = header_stamp_ns(msg)
                    if m.topic == gt_topic:
                        out.submit(on_gt, stamp, image_msg.image_to_flow(msg))
                        continue
                    if m.topic == image_topic:
                        item = _Frame(stamp, m.log_time_ns, str(msg.header.frame_id),
                                      compressed_image.to_rgb(msg), None)
                        pairs = sync.add("image", stamp, item)
                    else:
                        labels = compressed_image.to_labels(msg, semantic_format)
                        pairs = sync.add("semantic", stamp, labels)
                except InputError as exc:
                    kind = "ground-truth flow" if m.topic == gt_topic else (
                        "image" if m.topic == image_topic else "semantic map")
                    skipped[bag_topics.skip_reason(kind, exc)] += 1
                    reader.note_skip(m.topic, f"{where}: {exc}")
                    continue
                if sync.last_rejected:
                    skipped[f"out-of-order {m.topic} stamp"] += 1
                take(pairs, out)
                if m.topic == image_topic:
                    bar.update(1)
            take(sync.flush(), out)  # an image whose map came first waits for the next map
            out.drain()
            bar.close()
            summary.elapsed_s = time.perf_counter() - t_start
            stats = sync.stats()
            summary.sync_stats = stats
            if stats.get("dropped_image", 0):
                skipped["image without matching semantic map"] += stats["dropped_image"]
            pending_images = sync.pending("image") if uses_sem else 0
            if pending_images:
                skipped["image without matching semantic map"] += pending_images
            if pred_pending and has_gt:
                skipped["no ground truth for pair"] += len(pred_pending)
            skipped.update(post_skipped)
            summary.skipped = dict(skipped)
            if evals:
                summary.metrics = _plain(metrics.aggregate(evals))
                summary.pairs_evaluated = len(evals)
            if summary.pairs_processed == 0:
                why = ", ".join(f"{k}: {v}" for k, v in sorted(skipped.items())) or "no frames"
                raise BagError(f"{in_bag}: no frame pairs could be processed ({why})")
            summary.output_counts = dict(writer.counts)
            text = json.dumps(summary.to_json(), indent=2, sort_keys=True) + "\n"
            writer.add_file(METRICS_FILE, text)
            if summary.metrics is not None:
                writer.set_metadata("semarflow.metrics", json.dumps(
                    {k: v for k, v in summary.metrics.items() if k != "per_class"}))
            writer.set_metadata("semarflow.source_bag", str(in_bag))
            writer.set_metadata("semarflow.pairs", str(summary.pairs_processed))
    return summary


def _copy(writer: BagWriter, spec: Any, m: Any, in_bag: Path) -> None:
    try:
        writer.copy(spec, m.topic, m.raw, m.log_time_ns)
    except Exception as exc:
        raise BagError(f"{in_bag}: topic {m.topic} message {m.index}: cannot copy: {exc}") from None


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
                     input_size: tuple[int, int] | None, semantic_format: str,
                     engine: str = "auto") -> Any:
    from semarflow_core.estimator import FlowEstimator

    kwargs: dict[str, Any] = {"checkpoint": checkpoint, "device": device,
                              "precision": precision, "label_format": semantic_format,
                              "engine": engine}
    if input_size is not None:
        kwargs["input_size"] = tuple(input_size)
    return FlowEstimator(**kwargs)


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
