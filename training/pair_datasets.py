"""Frame-pair training datasets read from files: the reading of images and label maps, the
`PairDataset` every file layout becomes (pairs resized to the network size, label maps
nearest neighbour), and the layouts: ``kitti_raw``, ``kitti_multiview``, ``cityscapes``,
``sequences`` (the layout `bag2dataset` and `synth` write).

Items are dicts of uint8 tensors: ``img1``, ``img2`` (3 x H x W RGB), ``sem1``, ``sem2``
(H x W trainIds, all 255 when the dataset has no semantic maps). A missing or malformed
dataset raises `DatasetError` naming the path and what was expected.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from semarflow_core.dataset_layout import SequenceLayout
from semarflow_core.errors import DatasetError, InputError
from semarflow_core.labels import IGNORE, LABEL_FORMATS, validate_label_map


def read_rgb(path: str | Path) -> np.ndarray:
    """H x W x 3 uint8 RGB; DatasetError when unreadable."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise DatasetError(f"{path}: cannot read image (RGB PNG/JPEG expected)")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def read_labels(path: str | Path, label_format: str = "trainid") -> np.ndarray:
    """H x W uint8 trainIds from a single-channel label PNG (labelIds converted)."""
    lab = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if lab is None:
        raise DatasetError(f"{path}: cannot read semantic map (single-channel PNG expected)")
    if lab.ndim != 2:
        raise DatasetError(f"{path}: semantic map has {lab.shape[2]} channels, expected 1")
    try:  # the one label validator: labelIds read as trainIds train road as traffic light
        return validate_label_map(lab, label_format, source=str(path),
                                  hint="label_format: labelid in the dataset config")
    except InputError as exc:
        raise DatasetError(str(exc)) from None


def require_dir(path: Path, what: str) -> Path:
    """`path`, or DatasetError saying it is missing and what it should hold."""
    if not path.is_dir():
        raise DatasetError(f"{path}: missing ({what} expected)")
    return path


def _check_label_format(fmt: str) -> str:
    if fmt not in LABEL_FORMATS:
        raise DatasetError(f"label_format must be {' or '.join(LABEL_FORMATS)}, got {fmt!r}")
    return fmt


# ------------------------------------------------------------------------ pair datasets
class PairDataset(Dataset):
    """Frame pairs from files, resized to the network size.

    pairs: list of (image1, image2, semantic1 | None, semantic2 | None) paths.
    crop_bottom: fraction of rows removed at the bottom before resizing (Cityscapes 0.25).
    """

    def __init__(self, pairs: list[tuple[Any, Any, Any, Any]], size: tuple[int, int],
                 label_format: str = "trainid", crop_bottom: float = 0.0,
                 semantics: str = "optional", name: str = "pairs") -> None:
        if not pairs:
            raise DatasetError(f"{name}: no frame pairs found")
        self.pairs = [tuple(None if p is None else str(p) for p in pr) for pr in pairs]
        self.size = (int(size[0]), int(size[1]))
        self.label_format = _check_label_format(label_format)
        self.crop_bottom = float(crop_bottom)
        self.name = name
        self._check_files(semantics)

    def _check_files(self, semantics: str) -> None:
        for pr in self.pairs:
            for p in pr[:2]:
                if not os.path.isfile(p):
                    raise DatasetError(f"{p}: missing (image of dataset {self.name} expected)")
        has = [pr[2] is not None and os.path.isfile(pr[2]) and os.path.isfile(pr[3])
               for pr in self.pairs]
        if semantics == "required" and not all(has):
            bad = next(pr for pr, ok in zip(self.pairs, has) if not ok)
            raise DatasetError(f"{bad[2] or bad[0]}: semantic map missing (dataset {self.name}; "
                               "this config needs semantic maps in a parallel tree)")
        self.has_semantics = all(has) and semantics != "none"

    def __len__(self) -> int:
        return len(self.pairs)

    def _crop(self, arr: np.ndarray) -> np.ndarray:
        if self.crop_bottom > 0:
            keep = round(arr.shape[0] * (1 - self.crop_bottom))
            return arr[:keep]
        return arr

    def load_raw(self, idx: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None,
                                          np.ndarray | None]:
        """Images and label maps of pair `idx` at their original size (after cropping)."""
        p1, p2, s1, s2 = self.pairs[idx]
        i1, i2 = self._crop(read_rgb(p1)), self._crop(read_rgb(p2))
        if self.has_semantics:
            l1 = self._crop(read_labels(s1, self.label_format))
            l2 = self._crop(read_labels(s2, self.label_format))
        else:
            l1 = l2 = None
        return i1, i2, l1, l2

    def resize(self, img: np.ndarray, labels: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        h, w = self.size
        if img.shape[:2] != (h, w):
            img = cv2.resize(img, (w, h), interpolation=cv2.INTER_LINEAR)
        if labels is None:
            labels = np.full((h, w), IGNORE, np.uint8)
        elif labels.shape != (h, w):
            labels = cv2.resize(labels, (w, h), interpolation=cv2.INTER_NEAREST)
        return img, labels

    def __getitem__(self, idx: int) -> dict[str, torch.Tensor]:
        i1, i2, l1, l2 = self.load_raw(idx)
        i1, l1 = self.resize(i1, l1)
        i2, l2 = self.resize(i2, l2)
        return to_item(i1, i2, l1, l2)


def to_item(i1: np.ndarray, i2: np.ndarray, l1: np.ndarray, l2: np.ndarray
            ) -> dict[str, torch.Tensor]:
    """Numpy HWC images / HW labels -> the item dict of uint8 tensors."""
    return {
        "img1": torch.from_numpy(np.ascontiguousarray(i1.transpose(2, 0, 1))),
        "img2": torch.from_numpy(np.ascontiguousarray(i2.transpose(2, 0, 1))),
        "sem1": torch.from_numpy(np.ascontiguousarray(l1)),
        "sem2": torch.from_numpy(np.ascontiguousarray(l2)),
    }


def sem_path(img_path: Path, image_root: Path, semantic_root: Path | None,
             suffix: str = ".png") -> Path | None:
    """The label map of an image in the parallel tree `semantic_root` (None without one)."""
    if semantic_root is None:
        return None
    rel = img_path.relative_to(image_root)
    return (semantic_root / rel).with_suffix(suffix)


def kitti_raw(spec: dict[str, Any], size, semantics: str) -> PairDataset:
    """KITTI raw from a list file: each line = 4 image paths (relative to root) = 2 pairs."""
    root = require_dir(Path(spec["root"]), "KITTI raw root")
    list_file = Path(spec["list_file"])
    if not list_file.is_absolute() and not list_file.exists():
        list_file = root / list_file
    if not list_file.is_file():
        raise DatasetError(f"{list_file}: missing (KITTI raw list file expected)")
    sem_root = Path(spec["semantic_root"]) if spec.get("semantic_root") else None
    suffix = spec.get("image_suffix")
    pairs = []
    for n, line in enumerate(list_file.read_text().splitlines(), 1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) % 2:
            raise DatasetError(f"{list_file}:{n}: expected an even number of image paths "
                               f"(4 = two pairs), got {len(parts)}")
        for a, b in zip(parts[0::2], parts[1::2]):
            pa, pb = root / a, root / b
            if suffix:  # e.g. ".jpg" for a raw set converted to JPEG, list still says .png
                pa, pb = pa.with_suffix(suffix), pb.with_suffix(suffix)
            pairs.append((pa, pb, sem_path(pa, root, sem_root), sem_path(pb, root, sem_root)))
    return PairDataset(pairs, size, spec.get("label_format", "labelid"),
                       semantics=semantics, name=f"kitti_raw {list_file}")


_MV_RE = re.compile(r"^(\d{6})_(\d{2})\.png$")
EXCLUDED_FRAMES = range(9, 13)


def kitti_multiview(spec: dict[str, Any], size, semantics: str) -> PairDataset:
    """KITTI 2012/2015 multi-view extension: all consecutive pairs of both cameras,
    skipping pairs that touch frames 09-12."""
    year = int(spec.get("year", 2015))
    cams = ("image_2", "image_3") if year == 2015 else ("colored_0", "colored_1")
    root = require_dir(Path(spec["root"]), f"KITTI {year} multi-view root")
    sem_root = Path(spec["semantic_root"]) if spec.get("semantic_root") else None
    splits = spec.get("splits", ["training", "testing"])
    pairs = []
    for split in splits:
        for cam in cams:
            d = require_dir(root / split / cam, f"KITTI {year} multi-view '{split}/{cam}'")
            frames: dict[str, set[int]] = {}
            for p in d.iterdir():
                m = _MV_RE.match(p.name)
                if m:
                    frames.setdefault(m.group(1), set()).add(int(m.group(2)))
            for sid in sorted(frames):
                for k in sorted(frames[sid]):
                    if k + 1 not in frames[sid]:
                        continue
                    if k in EXCLUDED_FRAMES or k + 1 in EXCLUDED_FRAMES:
                        continue
                    pa, pb = d / f"{sid}_{k:02d}.png", d / f"{sid}_{k + 1:02d}.png"
                    pairs.append((pa, pb, sem_path(pa, root, sem_root),
                                  sem_path(pb, root, sem_root)))
    return PairDataset(pairs, size, spec.get("label_format", "labelid"),
                       semantics=semantics, name=f"kitti_multiview {root}")


_CS_RE = re.compile(r"^(.+)_(\d{6})_(\d{6})_leftImg8bit\.png$")


def cityscapes(spec: dict[str, Any], size, semantics: str) -> PairDataset:
    """Cityscapes leftImg8bit_sequence: pairs (f, f + 2), bottom 25 % cropped."""
    root = Path(spec["root"])
    split = spec.get("split", "train")
    seq_dir = root / "leftImg8bit_sequence" / split
    if not seq_dir.is_dir():
        seq_dir = require_dir(root / split, "Cityscapes leftImg8bit_sequence/<split>")
    img_root = seq_dir.parent.parent if seq_dir.parent.name == "leftImg8bit_sequence" else root
    sem_root = Path(spec["semantic_root"]) if spec.get("semantic_root") else None
    step = int(spec.get("frame_step", 2))
    pairs = []
    for city in sorted(p for p in seq_dir.iterdir() if p.is_dir()):
        index = {}
        for p in city.iterdir():
            m = _CS_RE.match(p.name)
            if m:
                index[(m.group(1), m.group(2), int(m.group(3)))] = p
        for (c, s, f), pa in sorted(index.items()):
            pb = index.get((c, s, f + step))
            if pb is not None:
                pairs.append((pa, pb, sem_path(pa, img_root, sem_root),
                              sem_path(pb, img_root, sem_root)))
    return PairDataset(pairs, size, spec.get("label_format", "labelid"),
                       crop_bottom=float(spec.get("crop_bottom", 0.25)),
                       semantics=semantics, name=f"cityscapes {seq_dir}")


def sequences(spec: dict[str, Any], size, semantics: str) -> PairDataset:
    """A directory in the semarflow sequence layout: consecutive frames of each sequence."""
    layout = SequenceLayout(spec["root"])
    meta = layout.read_meta()
    split = spec.get("split", "train")
    names = meta.get("split", {}).get(split) if split != "all" else None
    if names is None:
        if split not in ("all", "train"):
            raise DatasetError(f"{layout.meta_path}: no split {split!r} in meta.json")
        names = meta.get("sequences", [])
    step = int(spec.get("frame_step", 1))
    pairs = []
    for seq in names:
        frames = [f for f, _ in layout.read_index(seq)]
        for a, b in zip(frames, frames[step:]):
            pairs.append((layout.image_path(seq, a), layout.image_path(seq, b),
                          layout.semantic_path(seq, a), layout.semantic_path(seq, b)))
    fmt = spec.get("label_format", meta.get("label_format", "trainid"))
    return PairDataset(pairs, size, fmt, semantics=semantics, name=f"sequences {layout.root}")
