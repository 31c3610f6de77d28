"""The output side of a replay: one thread that owns the output bag, and the pair writer.

`OutputThread` opens the output bag, runs every write (and the derived outputs of each
pair: colour, motion boundaries, occlusion) in order on one background thread, so the
model works on the next pair meanwhile, and closes or aborts the bag. `PairWriter`
writes one pair's outputs under /semarflow/ at the current image's bag time.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from bags.errors import BAG_IO_ERRORS, BagError
from bags.replay_summary import GroundTruth, PairResult, ReplaySummary
from bags.writer import BagWriter
from semarflow_core.pipeline import PairOutputs

OUTPUT_NS = "/semarflow"
OUTPUT_TOPICS = {name: f"{OUTPUT_NS}/{name}"  # the node's output names
                 for name in ("flow", "flow_color", "motion_boundary", "occlusion")}


class PairWriter:
    """Writes one pair's outputs under /semarflow/ at the current image's bag time, keeps
    the first `keep_results` for previews and hands the flow to the ground truth; runs on
    the output thread, where the boundaries, colour and occlusion are derived."""

    def __init__(self, writer: BagWriter, summary: ReplaySummary, gt: GroundTruth | None,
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


def copy_message(writer: BagWriter, spec: Any, m: Any, in_bag: Path) -> None:
    """Copy input message `m` (a `bags.reader.BagMessage`) byte for byte (--copy-input)."""
    try:
        writer.copy(spec, m.topic, m.raw, m.log_time_ns)
    except BAG_IO_ERRORS as exc:
        raise BagError(f"{in_bag}: topic {m.topic} message {m.index}: cannot copy: {exc}") from exc


class OutputThread:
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
        """Run `fn(*args)` on the output thread, after every task submitted before."""
        while self._futures and (self._futures[0].done() or len(self._futures) >= self.depth):
            self._futures.popleft().result()
        self._futures.append(self._pool.submit(fn, *args))

    def drain(self) -> None:
        """Wait for every submitted task (re-raising the first failure)."""
        while self._futures:
            self._futures.popleft().result()

    def __enter__(self) -> OutputThread:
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
