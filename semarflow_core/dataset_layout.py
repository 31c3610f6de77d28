"""On-disk layouts shared by the synthetic generator, `bag2dataset` and training.

Sequence layout (training sequences, converted bags)::

    ROOT/meta.json                      {"format": "semarflow-sequences", "version": 1,
                                         "label_format": "trainid", "sequences": [...],
                                         "split": {"train": [...], "val": [...]},
                                         "source": {...}}
    ROOT/<seq>/image/NNNNNN.png         RGB frames
    ROOT/<seq>/semantic/NNNNNN.png      uint8 Cityscapes trainIds (255 = ignore)
    ROOT/<seq>/index.csv                header ``frame,stamp_ns``; one row per frame

Flow benchmark layout (KITTI 2015 style, what `semarflow eval` reads)::

    ROOT/image_2/NNNNNN_10.png, NNNNNN_11.png    frame pair
    ROOT/flow_occ/NNNNNN_10.png                  KITTI 16-bit flow, all defined pixels
    ROOT/flow_noc/NNNNNN_10.png                  only pixels visible in both frames
    ROOT/obj_map/NNNNNN_10.png                   uint8, > 0 = moving object
    ROOT/semantic/NNNNNN_10.png, NNNNNN_11.png   trainIds of both frames
    ROOT/meta.json
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path
from typing import Any

from semarflow_core.errors import DatasetError
from semarflow_core.fileutil import atomic_write

SEQUENCE_FORMAT = "semarflow-sequences"
BENCHMARK_FORMAT = "semarflow-flow-benchmark"
LAYOUT_VERSION = 1
FRAME_DIGITS = 6


def frame_name(index: int) -> str:
    """Zero-padded file stem of frame `index` (``000042``)."""
    return f"{index:0{FRAME_DIGITS}d}"


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write `data` as indented JSON, atomically."""
    with atomic_write(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")


def read_json(path: Path, what: str) -> dict[str, Any]:
    """Read a JSON object, raising `DatasetError` that names `what` was expected."""
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise DatasetError(f"{path}: missing ({what} expected)") from None
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise DatasetError(f"{path}: expected a JSON object ({what})")
    return data


class SequenceLayout:
    """Paths and index files of a directory of driving sequences."""

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = Path(root)

    @property
    def meta_path(self) -> Path:
        return self.root / "meta.json"

    def image_path(self, seq: str, frame: str) -> Path:
        return self.root / seq / "image" / f"{frame}.png"

    def semantic_path(self, seq: str, frame: str) -> Path:
        return self.root / seq / "semantic" / f"{frame}.png"

    def index_path(self, seq: str) -> Path:
        return self.root / seq / "index.csv"

    def write_index(self, seq: str, rows: list[tuple[str, int]]) -> None:
        """Write ``index.csv`` of `seq` (rows of (frame, stamp_ns)), atomically."""
        with atomic_write(self.index_path(seq)) as tmp, open(tmp, "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(["frame", "stamp_ns"])
            writer.writerows((frame, int(stamp)) for frame, stamp in rows)

    def read_index(self, seq: str) -> list[tuple[str, int]]:
        """Rows (frame, stamp_ns) of `seq`, in file order."""
        path = self.index_path(seq)
        try:
            with open(path, newline="") as fh:
                reader = csv.reader(fh)
                header = next(reader, None)
                if header != ["frame", "stamp_ns"]:
                    raise DatasetError(f"{path}: expected header 'frame,stamp_ns', got {header}")
                return [(row[0], int(row[1])) for row in reader if row]
        except FileNotFoundError:
            raise DatasetError(f"{path}: missing (sequence index expected)") from None
        except (ValueError, IndexError) as exc:
            raise DatasetError(f"{path}: malformed row ({exc})") from None

    def write_meta(self, meta: dict[str, Any]) -> None:
        """Write ``meta.json``, filling in format and version."""
        data = {"format": SEQUENCE_FORMAT, "version": LAYOUT_VERSION, "label_format": "trainid"}
        data.update(meta)
        write_json(self.meta_path, data)

    def read_meta(self) -> dict[str, Any]:
        """Read and check ``meta.json``."""
        meta = read_json(self.meta_path, "semarflow sequence meta.json")
        if meta.get("format") != SEQUENCE_FORMAT:
            raise DatasetError(
                f"{self.meta_path}: format {meta.get('format')!r}, expected {SEQUENCE_FORMAT!r}"
            )
        return meta

    def sequences(self) -> list[str]:
        """Sequence names listed in ``meta.json``."""
        return list(self.read_meta().get("sequences", []))


KITTI_CAMERAS = ("image_2", "colored_0", "image_0")  # 2015 colour, 2012 colour, 2012 grey


class FlowBenchmarkLayout:
    """Paths of a KITTI-style flow benchmark directory (KITTI 2015 layout by default).

    `image_dir` is the camera directory (``image_2``; KITTI 2012: ``colored_0`` or the grey
    ``image_0``); `gt_dirs` the ground-truth directories whose files define the pairs."""

    def __init__(self, root: str | os.PathLike[str], image_dir: str = "image_2",
                 gt_dirs: tuple[str, ...] = ("flow_occ",)) -> None:
        self.root = Path(root)
        self.image_dir = image_dir
        self.gt_dirs = gt_dirs

    @classmethod
    def kitti(cls, root: str | os.PathLike[str], camera: str = "auto") -> FlowBenchmarkLayout:
        """A KITTI 2012 / 2015 training folder: pairs with ``flow_occ`` or ``flow_noc``;
        camera ``auto`` = the first of image_2, colored_0, image_0 holding every pair."""
        root = Path(root)
        probe = cls(root, gt_dirs=("flow_occ", "flow_noc"))
        ids = probe.pair_ids()
        if camera == "auto":
            for cam in KITTI_CAMERAS:
                if ids and all((root / cam / f"{i}_{f}.png").is_file()
                               for i in ids for f in (10, 11)):
                    camera = cam
                    break
            else:
                raise DatasetError(f"{root}: no camera directory ({', '.join(KITTI_CAMERAS)}) "
                                   "holds both frames of every ground-truth pair")
        elif camera not in KITTI_CAMERAS:
            raise DatasetError(f"camera must be auto or one of {KITTI_CAMERAS}, got {camera!r}")
        return cls(root, camera, ("flow_occ", "flow_noc"))

    @property
    def meta_path(self) -> Path:
        return self.root / "meta.json"

    def image_path(self, pair_id: str, frame: int) -> Path:
        """Frame 10 (first) or 11 (second) of pair `pair_id` (e.g. ``000003``)."""
        return self.root / self.image_dir / f"{pair_id}_{frame}.png"

    def flow_occ_path(self, pair_id: str) -> Path:
        return self.root / "flow_occ" / f"{pair_id}_10.png"

    def flow_noc_path(self, pair_id: str) -> Path:
        return self.root / "flow_noc" / f"{pair_id}_10.png"

    def obj_map_path(self, pair_id: str) -> Path:
        return self.root / "obj_map" / f"{pair_id}_10.png"

    def semantic_path(self, pair_id: str, frame: int) -> Path:
        return self.root / "semantic" / f"{pair_id}_{frame}.png"

    def pair_ids(self) -> list[str]:
        """Sorted ids of the pairs that have ground truth (``flow_occ/*_10.png``, or in any
        of `gt_dirs`)."""
        dirs = [self.root / d for d in self.gt_dirs if (self.root / d).is_dir()]
        if not dirs:
            raise DatasetError(f"{self.root / self.gt_dirs[0]}: missing (KITTI-style "
                               f"{'/'.join(self.gt_dirs)} directory expected)")
        return sorted({p.name[: -len("_10.png")] for d in dirs for p in d.glob("*_10.png")})

    def write_meta(self, meta: dict[str, Any]) -> None:
        data = {"format": BENCHMARK_FORMAT, "version": LAYOUT_VERSION, "label_format": "trainid"}
        data.update(meta)
        write_json(self.meta_path, data)

    def read_meta(self) -> dict[str, Any]:
        return read_json(self.meta_path, "flow benchmark meta.json")
