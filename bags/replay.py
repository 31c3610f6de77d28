"""Offline replay: run the flow model over a recorded bag and write its outputs to a bag.

The same code as the live node: `bags.frames.SyncedFrames` decodes the frames (labelIds
become trainIds) and pairs them with the node's frame stream
(`semarflow_core.frame_stream`: synchronizer, pair gate, clock jumps), and
`semarflow_core.pipeline.process_pair` runs the `FlowEstimator` on each pair and derives
colour, motion boundaries and occlusion (forward-backward consistency). The model runs on
the calling thread; the derived outputs and every write on one output thread
(`bags.replay_output`). Outputs are stamped with the current frame's header and written
at the current image's bag time:

    /semarflow/flow (32FC2)  /semarflow/flow_color (rgb8)
    /semarflow/motion_boundary (mono8 0/255)  /semarflow/occlusion (mono8, on request)

If the bag has ground-truth flow (`/ground_truth/flow`, 32FC2, previous -> current,
stamped with the current frame), EPE / Fl are computed with `semarflow_core.metrics` and
stored in the output bag (`semarflow_metrics.json` in the bag directory and metadata
custom_data `semarflow.metrics`; `bags.replay_summary`).
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bags import topics as bag_topics
from bags.errors import BagError
from bags.frames import SyncedFrames
from bags.reader import BagReader
from bags.replay_output import OUTPUT_NS, OUTPUT_TOPICS, OutputThread, PairWriter, copy_message
from bags.replay_summary import GroundTruth, PairResult, ReplaySummary, plain
from bags.writer import BagWriter, check_bag_output
from semarflow_core import image_msg
from semarflow_core.blank_maps import NO_SEMANTICS, BlankMapModel
from semarflow_core.boundaries import BoundarySettings
from semarflow_core.errors import InputError
from semarflow_core.fileutil import exclusive_output
from semarflow_core.pipeline import OutputOptions, process_pair
from semarflow_core.sync import DEFAULT_MAX_FRAME_GAP_S, DEFAULT_SYNC_TOLERANCE_S

__all__ = ["METRICS_FILE", "OUTPUT_NS", "OUTPUT_TOPICS", "PairResult", "ReplayOptions",
           "ReplaySummary", "replay_bag"]

DEFAULT_IMAGE_TOPIC = "/camera/image_raw"
DEFAULT_SEMANTIC_TOPIC = "/camera/semantic"
DEFAULT_GT_TOPIC = "/ground_truth/flow"
METRICS_FILE = "semarflow_metrics.json"
FIRST_FRAME = "first frame (no previous frame)"


@dataclass(frozen=True)
class ReplayOptions:
    """Settings of one replay (the flags of `semarflow replay`).

    The model settings (`checkpoint` ... `refine`) are used only when `replay_bag` gets
    no ready estimator. `semantic_topic` "none" runs camera only (blank label maps);
    `gt_topic` None uses /ground_truth/flow when the bag has it. `start_s` / `end_s` are
    offsets in seconds from the start of the bag. Pairing defaults are the node's."""

    checkpoint: str | Path | None = None
    device: str = "auto"
    precision: str = "auto"
    input_size: tuple[int, int] | None = None
    engine: str = "auto"
    refine: str = "none"
    image_topic: str = DEFAULT_IMAGE_TOPIC
    semantic_topic: str = DEFAULT_SEMANTIC_TOPIC
    gt_topic: str | None = None
    semantic_format: str = "trainid"
    sync_tolerance_s: float = DEFAULT_SYNC_TOLERANCE_S
    sync_queue_size: int = 30
    max_frame_gap_s: float = DEFAULT_MAX_FRAME_GAP_S
    start_s: float | None = None
    end_s: float | None = None
    storage: str = "mcap"
    copy_input: bool = False
    occlusion: bool = False
    boundary: BoundarySettings | None = None


def replay_bag(
    in_bag: str | Path,
    out_bag: str | Path,
    opts: ReplayOptions | None = None,
    *,
    estimator: Any = None,
    overwrite: bool = False,
    progress: bool = True,
    keep_results: int = 0,
    on_pair: Callable[[PairResult], None] | None = None,
) -> ReplaySummary:
    """Replay `in_bag` through the flow model and write the outputs to `out_bag`.

    Either pass a ready `estimator` (a `FlowEstimator` taking trainIds) or the model
    settings in `opts`. The first `keep_results` pairs are returned in `summary.results`
    (for previews); `on_pair` is called with every pair. Raises `BagError` for unusable
    input; no output bag is left behind on failure.
    """
    opts = opts or ReplayOptions()
    in_bag, out_bag = Path(in_bag), Path(out_bag)
    check_bag_output([in_bag], out_bag, overwrite)
    _check_options(opts, estimator)
    summary = ReplaySummary(str(in_bag), str(out_bag))
    with BagReader(in_bag) as reader:
        gt_topic = _check_topics(reader, opts)
        estimator, uses_semantics = _prepare_model(reader, opts, estimator)
        window = _window(reader, opts)
        for key in ("device", "precision", "engine"):
            setattr(summary, key, str(getattr(estimator, key, "")))
        summary.refine = str(getattr(estimator, "refine", "none"))
        replay = _Replay(reader, in_bag, opts, estimator, summary, progress)
        gt = GroundTruth(summary, replay.post_skipped) if gt_topic else None
        writer = BagWriter(out_bag, opts.storage, overwrite=overwrite)
        t_start = time.perf_counter()
        with exclusive_output(out_bag), OutputThread(writer) as out:
            frames = replay.frames(out, writer, gt, gt_topic, window, uses_semantics)
            replay.run(frames, out, PairWriter(writer, summary, gt, keep_results, on_pair))
            out.drain()
            replay.bar.close()
            summary.elapsed_s = time.perf_counter() - t_start
            summary.sync_stats = frames.stream.sync.stats()
            if gt is not None and gt.unmatched:
                replay.skipped["no ground truth for pair"] += gt.unmatched
            replay.skipped.update(replay.post_skipped)
            _finish(writer, summary, replay.skipped, gt, in_bag)
    return summary


class _Replay:
    """One replay over an open bag: its frame stream, the model loop and the counts."""

    def __init__(self, reader: BagReader, in_bag: Path, opts: ReplayOptions, estimator: Any,
                 summary: ReplaySummary, progress: bool) -> None:
        self.reader, self.in_bag, self.opts = reader, in_bag, opts
        self.estimator, self.summary = estimator, summary
        self.skipped: Counter[str] = Counter()
        self.post_skipped: Counter[str] = Counter()  # counted on the output thread
        unwindowed = opts.start_s is None and opts.end_s is None
        self.bar = _progress(reader.counts.get(opts.image_topic, 0) if unwindowed else None,
                             progress)

    def frames(self, out: OutputThread, writer: BagWriter, gt: GroundTruth | None,
               gt_topic: str | None, window: tuple[int | None, int | None],
               uses_semantics: bool) -> SyncedFrames:
        """The bag's frame events; with --copy-input every message read is copied, camera
        frames move the progress bar, ground truth goes to the scorer (output thread)."""
        opts, reader, summary = self.opts, self.reader, self.summary
        specs = {t: reader.copy_spec(t) for t in reader.topics} if opts.copy_input else {}

        def on_raw(m: Any) -> None:  # copy every message, count camera frames
            if opts.copy_input:
                out.submit(copy_message, writer, specs[m.topic], m, self.in_bag)
                summary.copied_messages += 1
            if m.topic == opts.image_topic:
                self.bar.update(1)

        def on_gt(topic: str, stamp: int, msg: Any) -> None:
            out.submit(gt.add_gt, stamp, image_msg.image_to_flow(msg))

        return SyncedFrames(
            reader, opts.image_topic, opts.semantic_topic if uses_semantics else None,
            self.skipped, semantic_format=opts.semantic_format,
            sync_tolerance_s=opts.sync_tolerance_s, queue_size=opts.sync_queue_size,
            max_frame_gap_s=opts.max_frame_gap_s,
            other_topics={gt_topic: "ground-truth flow"} if gt is not None else None,
            on_other=on_gt, read_all=opts.copy_input, on_raw=on_raw,
            start_ns=window[0], stop_ns=window[1])

    def run(self, frames: SyncedFrames, out: OutputThread, write_pair: PairWriter) -> None:
        """Each frame pair through the model; its outputs to the output thread."""
        options = OutputOptions(self.opts.boundary or BoundarySettings(), self.opts.occlusion)
        for event in frames:
            self.summary.frames_synced += 1
            if event.pair is None:  # the first frame, or a break (gap, clock jump, size)
                self.skipped[event.broken.label if event.broken else FIRST_FRAME] += 1
                continue
            try:
                res = process_pair(self.estimator, event.pair, options)
            except InputError as exc:
                self.skipped["rejected by the estimator"] += 1
                self.reader.note_skip(self.opts.image_topic,
                                      f"{self.in_bag}: pair at {event.stamp_ns} ns: {exc}")
                continue
            self.summary.model_s += res.model_s
            out.submit(write_pair, res)


def _check_options(opts: ReplayOptions, estimator: Any) -> None:
    """BagError for settings no replay can use (before the bag is opened)."""
    for name in ("start_s", "end_s", "sync_tolerance_s", "max_frame_gap_s"):
        value = getattr(opts, name)
        if value is not None and not (math.isfinite(value) and value >= 0):
            flag = "--" + name.removesuffix("_s").replace("_", "-")
            raise BagError(f"{flag} must be a finite number of seconds >= 0, got {value}")
    if opts.max_frame_gap_s <= 0:
        raise BagError(f"--max-frame-gap must be > 0 seconds, got {opts.max_frame_gap_s}")
    if estimator is not None and getattr(estimator, "label_format", "trainid") != "trainid":
        # labels become trainIds when decoded (semarflow_core.pipeline): a labelId
        # estimator would convert them a second time
        raise BagError("replay_bag needs an estimator taking trainIds (label_format "
                       "'trainid'); give the bag's label format as semantic_format")


def _check_topics(reader: BagReader, opts: ReplayOptions) -> str | None:
    """Check the camera and ground-truth topics (and, with copy_input, that the bag has
    no outputs of ours); returns the ground-truth topic (None: the bag has none)."""
    bag_topics.require_camera_topic(reader, opts.image_topic)
    gt_topic = opts.gt_topic or DEFAULT_GT_TOPIC
    has_gt = bag_topics.require_gt_topic(reader, gt_topic, given=opts.gt_topic is not None)
    if opts.copy_input and set(OUTPUT_TOPICS.values()) & set(reader.topics):
        raise BagError(f"{reader.path}: already has {OUTPUT_NS}/ topics; cannot --copy-input "
                       "into the same topic names")
    return gt_topic if has_gt else None


def _prepare_model(reader: BagReader, opts: ReplayOptions, estimator: Any
                   ) -> tuple[Any, bool]:
    """(the estimator, whether it gets label maps from the bag): built from `opts` unless
    given; camera only (semantic topic "none") wraps it in blank label maps."""
    if estimator is None:
        estimator = _build_estimator(opts)
    uses_semantics = bool(estimator.uses_semantics)
    if uses_semantics and opts.semantic_topic == NO_SEMANTICS:  # camera only
        return BlankMapModel(estimator), False
    if uses_semantics:
        bag_topics.require_semantic_topic(reader, opts.semantic_topic, model_optional=True)
        bag_topics.check_lossless_semantic(reader, opts.semantic_topic)
    return estimator, uses_semantics


def _window(reader: BagReader, opts: ReplayOptions) -> tuple[int | None, int | None]:
    """(start, stop) bag times in ns of --start / --end (None: the bag's own)."""
    start_ns = None if opts.start_s is None else reader.start_ns + round(opts.start_s * 1e9)
    stop_ns = None if opts.end_s is None else reader.start_ns + round(opts.end_s * 1e9)
    if start_ns is not None and stop_ns is not None and stop_ns <= start_ns:
        raise BagError(f"--end ({opts.end_s} s) must be after --start ({opts.start_s} s)")
    return start_ns, stop_ns


def _finish(writer: BagWriter, summary: ReplaySummary, skipped: Counter[str],
            gt: GroundTruth | None, in_bag: Path) -> None:
    """Summary, metrics and metadata into the output bag (or BagError: no pair at all)."""
    from semarflow_core import metrics

    summary.skipped = dict(skipped)
    if gt is not None and gt.evals:
        summary.metrics = plain(metrics.aggregate(gt.evals))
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


def _build_estimator(opts: ReplayOptions) -> Any:
    """A `FlowEstimator` from the model settings of `opts` (trainIds: labelIds are
    converted on decoding)."""
    from semarflow_core.estimator import FlowEstimator

    kwargs: dict[str, Any] = {"checkpoint": opts.checkpoint, "device": opts.device,
                              "precision": opts.precision, "engine": opts.engine,
                              "refine": opts.refine}
    if opts.input_size is not None:
        kwargs["input_size"] = tuple(opts.input_size)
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
