"""The data step of `semarflow adapt`: bags -> training and held-out sequences.

The bags are split by bag into training and held-out (validation) bags: the ones given
with ``--val-bag``, else a deterministic share of the bags (`bags.to_dataset.split_sequences`,
by a hash of the bag's name). Each group is converted with bag2dataset's code
(`bags.to_dataset.convert_bags`, resumable) into ``RUN/data/train`` and ``RUN/data/val``;
a rerun with the same bags and options reuses a finished conversion and resumes an
interrupted one. Where a held-out bag records ground-truth flow (``/ground_truth/flow``,
as `semarflow synth --bag` writes it), it is stored beside the frames
(training.nogt_validation.GT_DIR) so validation reports EPE / Fl next to the no-GT score.
See docs/training.md, "Adapting to your camera".
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import pairwise
from pathlib import Path

import numpy as np

from bags.reader import BagReader
from bags.to_dataset import ConvertOptions, convert_bags, sequence_names, split_sequences
from bags.typesys import header_stamp_ns
from semarflow_core.dataset_layout import SequenceLayout
from semarflow_core.errors import InputError
from training.nogt_validation import gt_flow_path

DEFAULT_GT_TOPIC = "/ground_truth/flow"


@dataclass
class AdaptData:
    """Where the converted sequences are and what the data step did."""

    train_root: Path
    val_root: Path
    train_bags: list[Path]
    val_bags: list[Path]
    held_out: bool
    gt_pairs: int = 0
    lines: list[str] = field(default_factory=list)


def split_bags(bags: Sequence[Path], val_bags: Sequence[Path], val_fraction: float
               ) -> tuple[list[Path], list[Path], bool]:
    """(training bags, validation bags, held out?): explicit `val_bags`, else a share of
    `bags` by name hash; a single bag is trained on and validated on (not held out)."""
    bags = [Path(b) for b in bags]
    if val_bags:
        val = [Path(b) for b in val_bags]
        dup = {b.resolve() for b in bags} & {b.resolve() for b in val}
        if dup:
            raise InputError(f"{sorted(dup)[0]}: given both as a training and a --val-bag")
        return bags, val, True
    names = sequence_names(bags)
    split = split_sequences(names, val_fraction)
    by_name = dict(zip(names, bags, strict=True))
    val = [by_name[n] for n in split["val"]]
    if not val:
        return bags, bags, False
    return [by_name[n] for n in split["train"]], val, True


def _same_conversion(meta: dict, bags: list[Path], opts: ConvertOptions) -> bool:
    src = meta.get("source", {})
    return ([b.get("path") for b in src.get("bags", [])] == [str(b) for b in bags]
            and all(src.get(k) == getattr(opts, k) for k in (
                "image_topic", "semantic_topic", "semantic_format", "stride", "min_flow_px")))


def convert_or_reuse(bags: list[Path], out: Path, opts: ConvertOptions, progress: bool
                     ) -> list[str]:
    """Convert `bags` into `out` (resuming an interrupted conversion), or reuse a finished
    one of the same bags and options; returns lines to print."""
    bags = [b.resolve() for b in bags]
    layout = SequenceLayout(out)
    if layout.meta_path.is_file():
        meta = layout.read_meta()
        if _same_conversion(meta, bags, opts):
            n = sum(b.get("frames", 0) for b in meta["source"]["bags"])
            return [f"{out}: {len(bags)} bag(s) already converted ({n} frames), reused"]
        raise InputError(f"{out}: holds a conversion of other bags or topics; give the same "
                         "bags and options as before, or a new --out")
    summary = convert_bags(bags, out, opts, val_fraction=0.0, progress=progress)
    return summary.lines()


def write_ground_truth(bag: Path, root: Path, seq: str, image_topic: str,
                       gt_topic: str = DEFAULT_GT_TOPIC) -> int:
    """Store the bag's ground-truth flow for every pair of consecutive frames of `seq`
    (KITTI 16-bit PNG at training.nogt_validation.gt_flow_path); returns the pair count.

    The bag's flow message stamped like a frame is the flow from the bag's previous image
    to that frame, so it is the pair's ground truth only where the sequence kept both
    (no stride, no dropped frame); files already written are kept (resume)."""
    from semarflow_core import image_msg
    from semarflow_core.flow_io import write_kitti_png

    layout = SequenceLayout(root)
    rows = layout.read_index(seq)
    with BagReader(bag) as reader:
        if reader.topics.get(gt_topic) is None:
            return 0
        images: list[int] = []
        for m in reader.messages([image_topic], decode=True, on_error="skip"):
            images.append(header_stamp_ns(m.msg))
        images.sort()
        prev = dict(zip(images[1:], images[:-1], strict=True))
        wanted = {}
        for (_, sa), (fb, sb) in pairwise(rows):
            path = gt_flow_path(layout.image_path(seq, fb))
            if prev.get(sb) == sa:
                wanted[sb] = path
        if not wanted:
            return 0
        done = 0
        for m in reader.messages([gt_topic], decode=True, on_error="skip"):
            stamp = header_stamp_ns(m.msg)
            path = wanted.get(stamp)
            if path is None:
                continue
            done += 1
            if path.is_file():
                continue
            try:
                flow = image_msg.image_to_flow(m.msg)
            except InputError:
                done -= 1
                continue
            valid = np.isfinite(flow).all(axis=2)
            path.parent.mkdir(parents=True, exist_ok=True)
            write_kitti_png(path, np.nan_to_num(flow), valid)
    return done


def prepare(bags: Sequence[Path], run_dir: Path, opts: ConvertOptions, *,
            val_bags: Sequence[Path] = (), val_fraction: float = 0.2,
            gt_topic: str = DEFAULT_GT_TOPIC, progress: bool = True) -> AdaptData:
    """Convert training and held-out bags under ``run_dir/data`` (see module docstring)."""
    for b in [*bags, *val_bags]:  # a path that is no bag fails before anything is written
        BagReader(b)
    train, val, held_out = split_bags(bags, val_bags, val_fraction)
    data = run_dir / "data"
    train_root = data / "train"
    val_root = data / "val" if held_out else train_root
    data_ = AdaptData(train_root, val_root, train, val, held_out)
    data_.lines += convert_or_reuse(train, train_root, opts, progress)
    if held_out:
        data_.lines += convert_or_reuse(val, val_root, opts, progress)
    else:
        data_.lines.append("no bag held out: the no-GT validation score is measured on the "
                           "training bags themselves (give --val-bag, or more bags)")
    meta = SequenceLayout(val_root).read_meta()
    for entry in meta["source"]["bags"]:
        data_.gt_pairs += write_ground_truth(Path(entry["path"]), val_root, entry["sequence"],
                                             opts.image_topic, gt_topic)
    if data_.gt_pairs:
        data_.lines.append(f"{data_.gt_pairs} held-out pairs have ground truth "
                           f"({gt_topic}): EPE / Fl are logged beside the no-GT score")
    return data_
