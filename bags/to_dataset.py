"""Convert bags into the sequence layout that training reads (`semarflow bag2dataset`).

One bag -> one sequence: synchronized (image, semantic map) frames, decoded and paired by
header stamp by the node's frame stream (`bags.frames.SyncedFrames`), every `stride`-th
kept; with `min_flow_px` a frame is dropped while the mean OpenCV DIS flow magnitude from
the last kept frame stays below that many pixels (ego standing still gives no training
signal). Where the stream breaks a pair (gap, clock jump, new resolution) a new sequence
starts (`bags.segments`).
Images are written as RGB PNG, semantic maps as uint8 trainId PNG (converted from
labelIds if the bag has those), `index.csv` with header stamps, and `meta.json` naming
the source bags and topics plus a deterministic train/val split by sequence.

Crash safety: every file is written to a temporary name and renamed; a sequence's
`index.csv` is written only after all its frames, and `meta.json` only after all
sequences, so nothing half-written is ever listed. A marker file
(`.bag2dataset-progress.json`) lets a rerun with the same arguments resume: finished
sequences are kept, frames already on disk are not rewritten, and the summary reports the
finished sequences' real counts (kept in `<seq>/.convert.json`).

Data safety (docs/data_safety.md): every argument and every bag's topics are checked
before OUT_DIR is created; OUT_DIR must not be, contain or lie inside an input bag;
`--force` replaces only sequences this tool wrote, in a directory this tool wrote; worker
processes (`--jobs`) die with the command.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import re
import shutil
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from bags import topics as bag_topics
from bags.errors import BagError
from bags.frames import SyncedFrames
from bags.reader import BagReader
from bags.segments import SequenceSplitter
from semarflow_core.blank_maps import NO_SEMANTICS, blank_labels
from semarflow_core.dataset_layout import SEQUENCE_FORMAT, SequenceLayout, frame_name
from semarflow_core.errors import InputError
from semarflow_core.fileutil import atomic_write, check_distinct, check_outputs, exclusive_output
from semarflow_core.pipeline import Frame
from semarflow_core.sync import DEFAULT_MAX_FRAME_GAP_S, DEFAULT_SYNC_TOLERANCE_S

MARKER = ".bag2dataset-progress.json"
RESULT_FILE = ".convert.json"  # per sequence: the counts of a finished conversion
TOOL = "semarflow bag2dataset"
DIS_MAX_WIDTH = 320  # the static-frame test runs on images downscaled to this width


@dataclass(frozen=True)
class ConvertOptions:
    """Settings shared by every bag of one conversion."""

    image_topic: str = "/camera/image_raw"
    semantic_topic: str = "/camera/semantic"
    semantic_format: str = "trainid"
    stride: int = 1
    min_flow_px: float = 0.0
    sync_tolerance_s: float = DEFAULT_SYNC_TOLERANCE_S
    png_compression: int = 1
    max_frame_gap_s: float = DEFAULT_MAX_FRAME_GAP_S  # a larger gap starts a new sequence

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class SequenceResult:
    """What one bag produced."""

    bag: str
    sequence: str
    frames: int = 0
    synced: int = 0
    reused: int = 0
    skipped: dict[str, int] = field(default_factory=dict)
    elapsed_s: float = 0.0
    parts: list[str] = field(default_factory=list)  # further sequences (bags/segments.py)


@dataclass
class ConvertSummary:
    """The whole conversion."""

    out_dir: str
    sequences: list[SequenceResult]
    split: dict[str, list[str]]
    elapsed_s: float = 0.0

    @property
    def frames(self) -> int:
        return sum(s.frames for s in self.sequences)

    def lines(self) -> list[str]:
        fps = self.frames / self.elapsed_s if self.elapsed_s > 0 else 0.0
        n_seq = sum(1 + len(s.parts) for s in self.sequences)  # parts: bags/segments.py
        out = [f"wrote {self.frames} frames in {n_seq} sequence(s) to "
               f"{self.out_dir} in {self.elapsed_s:.1f} s ({fps:.1f} frames/s); "
               f"train: {len(self.split['train'])}, val: {len(self.split['val'])}"]
        for s in self.sequences:
            why = ", ".join(f"{k}: {v}" for k, v in sorted(s.skipped.items())) or "none"
            kept = f"; {s.reused} kept from an earlier run" if s.reused else ""
            name = ", ".join([s.sequence, *s.parts])
            out.append(f"  {name} <- {s.bag}: {s.frames} frames of {s.synced} "
                       f"synchronized; dropped: {why}{kept}")
        return out


def sequence_names(bags: Sequence[str | Path]) -> list[str]:
    """A file-system-safe, unique sequence name per bag (from the bag's name)."""
    names: list[str] = []
    for bag in bags:
        p = Path(bag)
        stem = p.stem if p.is_file() else p.name
        base = re.sub(r"[^A-Za-z0-9_.-]+", "_", stem).strip("._") or "bag"
        name, k = base, 2
        while name in names:
            name, k = f"{base}_{k}", k + 1
        names.append(name)
    return names


def split_sequences(names: Sequence[str], val_fraction: float) -> dict[str, list[str]]:
    """Deterministic train/val split by sequence: order by a hash of the name, the first
    round(n * f) go to val (at least one when f > 0 and there are two or more)."""
    if not 0.0 <= val_fraction < 1.0:
        raise InputError(f"--val-fraction must be in [0, 1), got {val_fraction}")
    ranked = sorted(names, key=lambda n: hashlib.sha1(n.encode()).hexdigest())
    n_val = round(len(names) * val_fraction)
    if val_fraction > 0 and len(names) >= 2:
        n_val = max(n_val, 1)
    n_val = min(n_val, len(names) - 1) if names else 0
    val = set(ranked[:n_val])
    return {"train": [n for n in names if n not in val], "val": [n for n in names if n in val]}


class StaticFilter:
    """Mean DIS flow magnitude (in full-resolution pixels) between the last kept frame
    and a candidate; OpenCV's ultrafast preset on a downscaled grey image."""

    def __init__(self) -> None:
        self._dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST)
        self._ref: np.ndarray | None = None
        self._scale = 1.0

    def _grey(self, rgb: np.ndarray) -> np.ndarray:
        g = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        w = g.shape[1]
        if w > DIS_MAX_WIDTH:
            self._scale = w / DIS_MAX_WIDTH
            h = max(8, round(g.shape[0] / self._scale))
            g = cv2.resize(g, (DIS_MAX_WIDTH, h), interpolation=cv2.INTER_AREA)
        else:
            self._scale = 1.0
        return g

    def motion(self, rgb: np.ndarray) -> float | None:
        """Mean flow magnitude from the reference frame to `rgb` (None: no reference)."""
        g = self._grey(rgb)
        if self._ref is None or self._ref.shape != g.shape:
            return None
        flow = self._dis.calc(self._ref, g, None)
        return float(np.linalg.norm(flow, axis=2).mean() * self._scale)

    def keep(self, rgb: np.ndarray) -> None:
        self._ref = self._grey(rgb)


def _write_png(path: Path, img: np.ndarray, compression: int) -> None:
    with atomic_write(path) as tmp:
        if not cv2.imwrite(str(tmp), img, [cv2.IMWRITE_PNG_COMPRESSION, compression]):
            raise BagError(f"{path}: cannot write PNG")


def require_topics(reader: BagReader, opts: ConvertOptions) -> None:
    """Raise BagError unless the open bag has the image and semantic topics of `opts`."""
    bag_topics.require_camera_topic(reader, opts.image_topic)
    if opts.semantic_topic == NO_SEMANTICS:  # camera only: blank label maps are written
        return
    bag_topics.require_semantic_topic(reader, opts.semantic_topic)
    bag_topics.check_lossless_semantic(reader, opts.semantic_topic)


def _save_result(layout: SequenceLayout, res: SequenceResult) -> None:
    path = layout.root / res.sequence / RESULT_FILE
    with atomic_write(path) as tmp:
        tmp.write_text(json.dumps({"frames": res.frames, "synced": res.synced,
                                   "skipped": res.skipped, "parts": res.parts}, sort_keys=True))


def _finished_result(layout: SequenceLayout, res: SequenceResult) -> SequenceResult:
    """The result of a sequence finished by an earlier run, with its real counts."""
    res.frames = len(layout.read_index(res.sequence))
    res.reused = res.frames
    with contextlib.suppress(OSError, ValueError, TypeError, AttributeError):
        saved = json.loads((layout.root / res.sequence / RESULT_FILE).read_text())
        res.synced = int(saved["synced"])
        res.skipped = {str(k): int(v) for k, v in dict(saved["skipped"]).items()}
        res.parts = [str(n) for n in saved.get("parts", [])]
        res.frames += sum(len(layout.read_index(n)) for n in res.parts)
        res.reused = res.frames
    return res


def convert_bag(bag: str | Path, out_dir: str | Path, sequence: str,
                opts: ConvertOptions) -> SequenceResult:
    """Convert one bag into sequence `sequence` under `out_dir` (see module docstring)."""
    cv2.setNumThreads(1)
    t0 = time.perf_counter()
    layout = SequenceLayout(out_dir)
    res = SequenceResult(str(bag), sequence)
    skipped: Counter[str] = Counter()
    if layout.index_path(sequence).exists():  # finished by an earlier, interrupted run
        return _finished_result(layout, res)
    split = SequenceSplitter(sequence, skipped)
    static = StaticFilter() if opts.min_flow_px > 0 else None
    in_part = 0  # synchronized frames of the current part (for --stride)

    with BagReader(bag) as reader:
        require_topics(reader, opts)
        semantic = None if opts.semantic_topic == NO_SEMANTICS else opts.semantic_topic
        frames = SyncedFrames(reader, opts.image_topic, semantic, skipped,
                              semantic_format=opts.semantic_format,
                              sync_tolerance_s=opts.sync_tolerance_s, queue_size=60,
                              max_frame_gap_s=opts.max_frame_gap_s)
        for event in frames:
            frame = event.frame
            short = split.next_frame(event.broken)  # the node's pairing rule
            if short is not None:  # a new sequence starts here
                _delete_frames(layout, split.name, short)
                in_part = 0
                if static is not None:
                    static = StaticFilter()
            in_part += 1
            if (in_part - 1) % opts.stride:
                skipped["stride"] += 1
                continue
            if static is not None:
                motion = static.motion(frame.rgb)
                if motion is not None and motion < opts.min_flow_px:
                    skipped["near-static (below --min-flow-px)"] += 1
                    continue
                static.keep(frame.rgb)
            _write_frame(layout, split, frame, opts.png_compression, res)
        res.synced = frames.synced
    parts, short = split.finish()
    _delete_frames(layout, split.name, short)
    if not parts:
        why = ", ".join(f"{k}: {v}" for k, v in sorted(skipped.items())) or "no frames"
        raise BagError(f"{bag}: fewer than 2 usable frames for a training sequence ({why})")
    res.frames = sum(len(rows) for _, rows in parts)
    res.skipped = dict(skipped)
    res.parts = [name for name, _ in parts[1:]]
    for name, rows in parts[1:]:
        layout.write_index(name, rows)
    _save_result(layout, res)
    layout.write_index(sequence, parts[0][1])  # last: a listed sequence is complete
    res.elapsed_s = time.perf_counter() - t0
    return res


def _write_frame(layout: SequenceLayout, split: SequenceSplitter, frame: Frame,
                 compression: int, res: SequenceResult) -> None:
    """Write a kept frame (RGB PNG, trainId PNG) into the current part, unless an earlier
    run already did."""
    name = frame_name(len(split.rows))
    img_path = layout.image_path(split.name, name)
    sem_path = layout.semantic_path(split.name, name)
    if img_path.exists() and sem_path.exists():
        res.reused += 1
    else:
        _write_png(img_path, cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR), compression)
        labels = blank_labels(frame.rgb.shape) if frame.labels is None else frame.labels
        _write_png(sem_path, labels, compression)
    split.rows.append((name, frame.stamp_ns))


def _delete_frames(layout: SequenceLayout, sequence: str, rows: list[tuple[str, int]]) -> None:
    """Remove the files of frames that form no sequence (a part of a single frame)."""
    for frame, _ in rows:
        for path in (layout.image_path(sequence, frame), layout.semantic_path(sequence, frame)):
            path.unlink(missing_ok=True)


def _convert_job(args: tuple[str, str, str, ConvertOptions]) -> SequenceResult:
    return convert_bag(*args)


def _is_sequence_dir(path: Path) -> bool:
    """Does `path` hold only what this tool writes into a sequence folder?"""
    try:
        entries = list(path.iterdir())
    except OSError:
        return False
    return all(e.name in ("image", "semantic", "index.csv") or e.name.startswith(".")
               for e in entries)


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _remove_stale_temporaries(out: Path) -> None:
    """Remove the hidden `.NAME.*.tmp.png` files a killed run left in its sequences
    (`atomic_write` temporaries; no other run writes `out` while its lock is held)."""
    for pattern in (".*.tmp.*", "*/.*.tmp.*", "*/image/.*.tmp.*", "*/semantic/.*.tmp.*"):
        for stale in out.glob(pattern):
            if stale.is_file() and not stale.is_symlink():
                stale.unlink()


def _prepare_out_dir(out: Path, marker_data: dict[str, Any], names: list[str],
                     force: bool) -> None:
    """Create OUT_DIR, resume it, or (with --force) clear the sequences this tool wrote.

    Only sequence folders of a dataset this tool wrote (our meta.json or progress
    marker) are ever removed; everything is checked before anything is deleted."""
    marker = out / MARKER
    if out.exists() and not out.is_dir():
        raise BagError(f"{out}: exists and is not a directory")
    if out.is_dir() and any(out.iterdir()):
        previous = _read_json(marker) if marker.exists() else None
        if not isinstance(previous, dict):
            previous = None
        same = previous is not None and all(
            previous.get(k) == marker_data[k] for k in ("bags", "options"))
        if same and not force:
            _remove_stale_temporaries(out)
            return  # resume
        old_names = set(names)
        if previous is not None:
            listed = previous.get("sequences")
            if not isinstance(listed, list):  # a marker of an older version
                listed = sequence_names([str(b) for b in previous.get("bags") or []])
            previous_names = {str(n) for n in listed}
            old_names |= previous_names
        if previous is not None and not force:
            if any((out / n / "index.csv").exists() for n in previous_names):
                raise BagError(
                    f"{out}: holds an interrupted conversion with other arguments; rerun with "
                    "the same arguments to resume, or pass --force to start over")
            # an earlier run with other arguments finished no sequence: start over
        elif previous is None and not force:
            raise BagError(f"{out}: output directory is not empty (pass --force to overwrite)")
        meta = _read_json(out / "meta.json")
        ours = previous is not None or (isinstance(meta, dict)
                                        and meta.get("format") == SEQUENCE_FORMAT)
        if not ours:
            raise BagError(f"{out}: not empty and not a dataset written by semarflow; refusing "
                           "to replace anything in it even with --force")
        if isinstance(meta, dict) and isinstance(meta.get("sequences"), list):
            old_names |= {str(n) for n in meta["sequences"]}
        old_names |= {d.name for n in list(old_names) for d in out.glob(f"{n}.part[0-9]*")}
        doomed = []
        for name in sorted(old_names):
            d = out / name
            if not re.fullmatch(r"[A-Za-z0-9_][A-Za-z0-9_.-]*", name) or not d.is_dir():
                continue
            if not _is_sequence_dir(d):
                raise BagError(f"{d}: not a sequence written by this tool; refusing to "
                               "replace it (move it away or choose another OUT_DIR)")
            doomed.append(d)
        for d in doomed:
            shutil.rmtree(d)
        with contextlib.suppress(FileNotFoundError):
            (out / "meta.json").unlink()
    else:
        out.mkdir(parents=True, exist_ok=True)
    with atomic_write(marker) as tmp:
        tmp.write_text(json.dumps(marker_data, sort_keys=True))


def convert_bags(
    bags: Sequence[str | Path],
    out_dir: str | Path,
    opts: ConvertOptions | None = None,
    *,
    val_fraction: float = 0.0,
    jobs: int = 1,
    force: bool = False,
    progress: bool = True,
) -> ConvertSummary:
    """Convert `bags` (one sequence each) into the sequence layout at `out_dir`."""
    opts = opts or ConvertOptions()
    if not bags:
        raise InputError("no input bags given")
    if opts.stride < 1:
        raise InputError(f"--stride must be >= 1, got {opts.stride}")
    if opts.min_flow_px < 0:
        raise InputError(f"--min-flow-px must be >= 0, got {opts.min_flow_px}")
    if opts.semantic_format not in ("trainid", "labelid"):
        raise InputError(f"--semantic-format must be trainid or labelid, got "
                         f"{opts.semantic_format!r}")
    if jobs < 1:
        raise InputError(f"--jobs must be >= 1, got {jobs}")
    if not math.isfinite(opts.min_flow_px):
        raise InputError(f"--min-flow-px must be a finite number, got {opts.min_flow_px}")
    if not (math.isfinite(opts.max_frame_gap_s) and opts.max_frame_gap_s > 0):
        raise InputError(f"--max-frame-gap must be a finite number of seconds > 0, got "
                         f"{opts.max_frame_gap_s}")
    if not (math.isfinite(opts.sync_tolerance_s) and opts.sync_tolerance_s >= 0):
        raise InputError(f"--sync-tolerance must be a finite number of seconds >= 0, got "
                         f"{opts.sync_tolerance_s}")
    t0 = time.perf_counter()
    out = Path(out_dir)
    bag_paths = [Path(b) for b in bags]
    check_outputs(bag_paths, [out], kind="dir")
    check_distinct(bag_paths, "input bag", error=BagError)  # one bag twice: two sequences
    names = sequence_names(bag_paths)
    split = split_sequences(names, val_fraction)
    for b in bag_paths:  # every bag opens and has the topics, before OUT_DIR is touched
        with BagReader(b) as reader:
            require_topics(reader, opts)
    marker_data = {"bags": [str(b.resolve()) for b in bag_paths], "options": opts.as_dict(),
                   "sequences": names}
    with exclusive_output(out):  # a second conversion into OUT_DIR meanwhile is refused
        _prepare_out_dir(out, marker_data, names, force)
        results = _convert_all(bag_paths, out, names, opts, jobs, progress)
        return _finish(out, names, split, results, opts, time.perf_counter() - t0)


def _convert_all(bag_paths: list[Path], out: Path, names: list[str], opts: ConvertOptions,
                 jobs: int, progress: bool) -> list[SequenceResult]:
    """Convert every bag into its sequence of `out` (in `jobs` worker processes)."""
    job_args = [(str(b), str(out), n, opts) for b, n in zip(bag_paths, names)]
    results: list[SequenceResult] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(job_args), unit="bag", desc="bag2dataset")
    if jobs == 1 or len(job_args) == 1:
        for a in job_args:
            results.append(_convert_job(a))
            if bar is not None:
                bar.update(1)
    else:
        from semarflow_core.workers import worker_pool

        with worker_pool(min(jobs, len(job_args))) as pool:  # workers die with this process
            for r in pool.imap(_convert_job, job_args):
                results.append(r)
                if bar is not None:
                    bar.update(1)
    if bar is not None:
        bar.close()
    return results


def _finish(out: Path, names: list[str], split: dict[str, list[str]],
            results: list[SequenceResult], opts: ConvertOptions,
            elapsed_s: float) -> ConvertSummary:
    """Write meta.json (sequences, split, sources) and drop the progress marker."""
    layout = SequenceLayout(out)
    parts = {r.sequence: r.parts for r in results}  # clock breaks (bags/segments.py)
    split = {k: [p for n in v for p in (n, *parts.get(n, []))] for k, v in split.items()}
    layout.write_meta({
        "label_format": "trainid",
        "sequences": [p for n in names for p in (n, *parts.get(n, []))],
        "split": split,
        "source": {
            "tool": "semarflow bag2dataset",
            "image_topic": opts.image_topic,
            "semantic_topic": opts.semantic_topic,
            "semantic_format": opts.semantic_format,
            "stride": opts.stride,
            "min_flow_px": opts.min_flow_px,
            "max_frame_gap_s": opts.max_frame_gap_s,
            "bags": [{"path": r.bag, "sequence": r.sequence, "parts": r.parts,
                      "frames": r.frames, "synchronized": r.synced, "dropped": r.skipped}
                     for r in results],
        },
    })
    with_marker = out / MARKER
    if with_marker.exists():
        os.unlink(with_marker)
    return ConvertSummary(str(out), results, split, elapsed_s)
