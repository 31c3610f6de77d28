"""Training and validation datasets.

Every training dataset is a list of frame pairs (image paths + optional semantic paths)
that is read, optionally cropped, and resized to the network size (images bilinear,
label maps nearest neighbour; one-hot happens later on the device, after augmentation).
Items are dicts of uint8 tensors: ``img1``, ``img2`` (3 x H x W RGB), ``sem1``, ``sem2``
(H x W trainIds, all 255 when the dataset has no semantic maps).

Validation datasets add the ground truth at the original resolution (numpy):
``flow`` (h x w x 2), ``valid_occ``, ``valid_noc``, ``obj_map`` (or None), ``sem_orig``.

Builders (``type`` in a dataset spec): ``kitti_raw``, ``kitti_multiview``, ``kitti_flow``,
``cityscapes``, ``sequences`` (the layout `bag2dataset` and `synth` write), ``benchmark``
(KITTI-2015-style layout) and ``synthetic`` (pairs rendered on the fly by training.synth).
A missing or malformed dataset raises `DatasetError` naming the path and what was expected.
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

from semarflow_core.dataset_layout import FlowBenchmarkLayout, SequenceLayout
from semarflow_core.errors import DatasetError, InputError
from semarflow_core.labels import IGNORE, LABEL_FORMATS, validate_label_map


# ----------------------------------------------------------------------------- reading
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


def _require_dir(path: Path, what: str) -> Path:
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


def _sem_path(img_path: Path, image_root: Path, semantic_root: Path | None,
              suffix: str = ".png") -> Path | None:
    if semantic_root is None:
        return None
    rel = img_path.relative_to(image_root)
    return (semantic_root / rel).with_suffix(suffix)


def kitti_raw(spec: dict[str, Any], size, semantics: str) -> PairDataset:
    """KITTI raw from a list file: each line = 4 image paths (relative to root) = 2 pairs."""
    root = _require_dir(Path(spec["root"]), "KITTI raw root")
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
            pairs.append((pa, pb, _sem_path(pa, root, sem_root), _sem_path(pb, root, sem_root)))
    return PairDataset(pairs, size, spec.get("label_format", "labelid"),
                       semantics=semantics, name=f"kitti_raw {list_file}")


_MV_RE = re.compile(r"^(\d{6})_(\d{2})\.png$")
EXCLUDED_FRAMES = range(9, 13)


def kitti_multiview(spec: dict[str, Any], size, semantics: str) -> PairDataset:
    """KITTI 2012/2015 multi-view extension: all consecutive pairs of both cameras,
    skipping pairs that touch frames 09-12."""
    year = int(spec.get("year", 2015))
    cams = ("image_2", "image_3") if year == 2015 else ("colored_0", "colored_1")
    root = _require_dir(Path(spec["root"]), f"KITTI {year} multi-view root")
    sem_root = Path(spec["semantic_root"]) if spec.get("semantic_root") else None
    splits = spec.get("splits", ["training", "testing"])
    pairs = []
    for split in splits:
        for cam in cams:
            d = _require_dir(root / split / cam, f"KITTI {year} multi-view '{split}/{cam}'")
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
                    pairs.append((pa, pb, _sem_path(pa, root, sem_root),
                                  _sem_path(pb, root, sem_root)))
    return PairDataset(pairs, size, spec.get("label_format", "labelid"),
                       semantics=semantics, name=f"kitti_multiview {root}")


_CS_RE = re.compile(r"^(.+)_(\d{6})_(\d{6})_leftImg8bit\.png$")


def cityscapes(spec: dict[str, Any], size, semantics: str) -> PairDataset:
    """Cityscapes leftImg8bit_sequence: pairs (f, f + 2), bottom 25 % cropped."""
    root = Path(spec["root"])
    split = spec.get("split", "train")
    seq_dir = root / "leftImg8bit_sequence" / split
    if not seq_dir.is_dir():
        seq_dir = _require_dir(root / split, "Cityscapes leftImg8bit_sequence/<split>")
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
                pairs.append((pa, pb, _sem_path(pa, img_root, sem_root),
                              _sem_path(pb, img_root, sem_root)))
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


# -------------------------------------------------------------------- synthetic pairs
class SyntheticPairs(Dataset):
    """Pairs rendered on the fly by `training.synth.render_pair(seed, size, noise)`.

    Item i uses seed ``seed_offset + i``. Training seeds are checked against the seeds the
    synth package reserves for evaluation (synth-val); validation uses those. With
    `cache_dir`, every rendered pair is stored in its sub-directory of the generator
    version (`GENERATOR_VERSION`; compressed .npz, atomic) and reused
    by later epochs, workers and resumed runs, since rendering costs about a second per
    pair on a CPU.
    """

    def __init__(self, size, num_pairs: int = 100000, seed_offset: int = 0,
                 noise: bool = True, with_gt: bool = False,
                 cache_dir: str | Path | None = None, evaluation: bool | None = None,
                 generator: int = 1, camera: dict[str, float] | None = None) -> None:
        try:
            from training.synth import check_training_seeds, generator_name, render_pair
        except ImportError as exc:
            raise DatasetError(f"synthetic dataset needs training.synth.render_pair ({exc})"
                               ) from None
        self.render = render_pair
        self.size = (int(size[0]), int(size[1]))
        self.num_pairs = int(num_pairs)
        self.seed_offset = int(seed_offset)
        if self.num_pairs < 1:
            raise DatasetError(f"synthetic dataset: num_pairs must be >= 1, got {num_pairs}")
        self.evaluation = with_gt if evaluation is None else bool(evaluation)
        if not self.evaluation:
            try:
                check_training_seeds(range(self.seed_offset, self.seed_offset + self.num_pairs))
            except Exception as exc:
                raise DatasetError(f"synthetic training dataset: {exc}") from None
        self.noise = bool(noise)
        self.with_gt = with_gt
        self.has_semantics = True
        try:  # generator 1, 2 or 3 (training.synth.GENERATORS)
            version = generator_name(generator)
        except Exception as exc:
            raise DatasetError(f"synthetic dataset: {exc}") from None
        self.generator = generator
        self.domain, camera_tag = _camera_domain(camera)
        # one sub-directory per generator version (a changed renderer never reuses old
        # pairs) and per camera geometry
        self.cache_dir = Path(cache_dir) / (version + camera_tag) if cache_dir else None
        if self.cache_dir is not None:
            self.cache_dir.mkdir(parents=True, exist_ok=True)
        self.name = f"synthetic[{seed_offset}:{seed_offset + num_pairs}]"

    def __len__(self) -> int:
        return self.num_pairs

    def cache_path(self, seed: int) -> Path | None:
        """Where the pair of `seed` is cached (None without a cache)."""
        if self.cache_dir is None:
            return None
        h, w = self.size
        return self.cache_dir / f"{seed}_{h}x{w}_{int(self.noise)}.npz"

    def ensure_cached(self, idx: int) -> None:
        """Render item `idx` into the cache unless it is there (training.prerender)."""
        path = self.cache_path(self.seed_offset + int(idx))
        if path is None or not path.is_file():
            self._render(self.seed_offset + int(idx))

    def _render(self, seed: int) -> dict[str, np.ndarray]:
        keys = ("image1", "image2", "sem1", "sem2", "flow_occ", "valid_occ", "valid_noc",
                "obj_map")
        path = self.cache_path(seed)
        if path is not None and path.is_file():
            try:
                with np.load(path) as z:
                    return {k: z[k] for k in keys}
            except (OSError, ValueError, KeyError):
                pass  # a damaged cache entry is rendered again
        d = self.render(seed, size=self.size, noise=self.noise, generator=self.generator,
                        domain=self.domain)
        d = {k: np.asarray(d[k]) for k in keys}
        if path is not None:
            from semarflow_core.fileutil import atomic_write

            with atomic_write(path) as tmp, open(tmp, "wb") as fh:
                np.savez_compressed(fh, **d)
        return d

    def __getitem__(self, idx: int) -> dict[str, Any]:
        d = self._render(self.seed_offset + int(idx))
        item: dict[str, Any] = to_item(d["image1"], d["image2"], d["sem1"], d["sem2"])
        if self.with_gt:
            item.update(flow=d["flow_occ"].astype(np.float32),
                        valid_occ=d["valid_occ"].astype(bool),
                        valid_noc=d["valid_noc"].astype(bool),
                        obj_map=d["obj_map"] > 0, sem_orig=d["sem1"])
        return item


CAMERA_KEYS = ("focal_scale", "camera_height", "pitch_deg")  # the rig's geometry
LIGHT_KEYS = ("color_cast", "exposure", "dusk")  # the sensor's colours and the light


def _camera_domain(camera: dict[str, Any] | None) -> tuple[Any, str]:
    """The capture domain of a synthetic set's ``camera`` option and the cache sub-directory
    suffix that keeps its pairs apart; (None, "") for the default camera.

    The rig's geometry (`focal_scale` = fx / (0.58 W), `camera_height` in metres,
    `pitch_deg` nose down) and, optionally, its light (`color_cast` R, G, B gains,
    `exposure`, `dusk` 0..1); see training.synth.domain. Geometry-only cameras keep the
    suffix they always had (``-cam-F-H-P``), so existing caches stay valid."""
    if not camera:
        return None, ""
    from training.synth import CaptureDomain

    allowed = (*CAMERA_KEYS, *LIGHT_KEYS)
    if not isinstance(camera, dict) or set(camera) - set(allowed):
        raise DatasetError(f"synthetic dataset: camera takes {', '.join(allowed)}, "
                           f"got {camera!r}")
    try:
        dom = CaptureDomain.from_dict(camera)
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"synthetic dataset: camera {camera!r}: {exc}") from None
    except InputError as exc:  # a value out of its range
        raise DatasetError(f"synthetic dataset: {exc}") from None
    if dom.is_default:
        return None, ""
    tag = "-cam-" + "-".join(f"{getattr(dom, k):g}" for k in CAMERA_KEYS)
    neutral = CaptureDomain()
    if any(getattr(dom, k) != getattr(neutral, k) for k in LIGHT_KEYS):
        cast = "-".join(f"{c:g}" for c in dom.color_cast)
        tag += f"-light-{cast}-{dom.exposure:g}-{dom.dusk:g}"
    return dom, tag


# -------------------------------------------------------------- validation datasets
class FlowGTDataset(Dataset):
    """Pairs with KITTI-format ground truth (flow_occ, optional flow_noc / obj_map)."""

    def __init__(self, base: PairDataset, flow_occ: list[Path], flow_noc: list[Path | None],
                 obj_map: list[Path | None]) -> None:
        self.base = base
        self.flow_occ, self.flow_noc, self.obj_map = flow_occ, flow_noc, obj_map
        self.has_semantics = base.has_semantics
        self.name = base.name

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, idx: int) -> dict[str, Any]:
        from semarflow_core.flow_io import read_flow

        i1, i2, l1, l2 = self.base.load_raw(idx)
        sem_orig = l1
        a, s1 = self.base.resize(i1, l1)
        b, s2 = self.base.resize(i2, l2)
        item: dict[str, Any] = to_item(a, b, s1, s2)
        try:
            flow, valid_occ = read_flow(self.flow_occ[idx])
            valid_noc = read_flow(self.flow_noc[idx])[1] if self.flow_noc[idx] else None
        except Exception as exc:  # FlowIOError and friends: name the file
            raise DatasetError(f"{self.flow_occ[idx]}: cannot read ground truth ({exc})"
                               ) from None
        obj = None
        if self.obj_map[idx]:
            o = cv2.imread(str(self.obj_map[idx]), cv2.IMREAD_UNCHANGED)
            if o is None:
                raise DatasetError(f"{self.obj_map[idx]}: cannot read obj_map")
            obj = (o if o.ndim == 2 else o[..., 0]) > 0
        item.update(flow=flow, valid_occ=valid_occ, valid_noc=valid_noc, obj_map=obj,
                    sem_orig=sem_orig)
        return item


def kitti_flow(spec: dict[str, Any], size, semantics: str) -> FlowGTDataset:
    """KITTI 2012 / 2015 flow training set with ground truth (``camera``: auto, image_2,
    colored_0 or the grey image_0; pairs with only flow_noc are scored on it)."""
    year = int(spec.get("year", 2015))
    root = _require_dir(Path(spec["root"]), f"KITTI {year} flow training root")
    default_cam = "image_2" if year == 2015 else "colored_0"
    layout = FlowBenchmarkLayout.kitti(root, spec.get("camera", default_cam))
    sem_root = Path(spec["semantic_root"]) if spec.get("semantic_root") else None
    ids = layout.pair_ids()
    if not ids:
        raise DatasetError(f"{root / 'flow_occ'}: no *_10.png ground-truth files")
    pairs, occ, noc, obj = [], [], [], []
    for i in ids:
        pa, pb = layout.image_path(i, 10), layout.image_path(i, 11)
        pairs.append((pa, pb, _sem_path(pa, root, sem_root), _sem_path(pb, root, sem_root)))
        o, n = layout.flow_occ_path(i), layout.flow_noc_path(i)
        occ.append(o if o.is_file() else n)
        noc.append(n if n.is_file() else None)
        m = layout.obj_map_path(i)
        obj.append(m if m.is_file() else None)
    base = PairDataset(pairs, size, spec.get("label_format", "labelid"), semantics=semantics,
                       name=f"kitti{year} {root}")
    return FlowGTDataset(base, occ, noc, obj)


def benchmark(spec: dict[str, Any], size, semantics: str) -> FlowGTDataset:
    """A directory in the KITTI-2015-style benchmark layout (`synth` writes it)."""
    layout = FlowBenchmarkLayout(spec["root"])
    ids = layout.pair_ids()
    if not ids:
        raise DatasetError(f"{layout.root / 'flow_occ'}: no *_10.png ground-truth files")
    pairs = [(layout.image_path(i, 10), layout.image_path(i, 11), layout.semantic_path(i, 10),
              layout.semantic_path(i, 11)) for i in ids]
    occ = [layout.flow_occ_path(i) for i in ids]
    noc = [p if p.is_file() else None for p in (layout.flow_noc_path(i) for i in ids)]
    obj = [p if p.is_file() else None for p in (layout.obj_map_path(i) for i in ids)]
    fmt = spec.get("label_format", "trainid")
    base = PairDataset(pairs, size, fmt, semantics=semantics, name=f"benchmark {layout.root}")
    return FlowGTDataset(base, occ, noc, obj)


TRAIN_BUILDERS = {
    "kitti_raw": kitti_raw,
    "kitti_multiview": kitti_multiview,
    "cityscapes": cityscapes,
    "sequences": sequences,
}
VAL_BUILDERS = {"kitti_flow": kitti_flow, "benchmark": benchmark}


def build_dataset(spec: dict[str, Any], size, semantics: str = "optional",
                  validation: bool = False, flow_gt: bool = False) -> Dataset:
    """Build a dataset from a config spec (``type`` + options). `flow_gt`: a training set
    whose items carry dense ground truth (``flow``, ``valid_occ``) for the supervised loss."""
    kind = spec.get("type")
    try:
        if kind == "concat" and not validation:
            return _build_concat(spec, size, semantics, flow_gt)
        if kind == "synthetic":
            return SyntheticPairs(size, num_pairs=int(spec.get("num_pairs", 100000)),
                                  seed_offset=int(spec.get("seed_offset", 0)),
                                  noise=bool(spec.get("noise", not validation)),
                                  with_gt=validation or flow_gt, cache_dir=spec.get("cache_dir"),
                                  evaluation=validation, generator=spec.get("generator", 1),
                                  camera=spec.get("camera"))
        if flow_gt:
            raise DatasetError(f"dataset {kind!r} has no dense ground truth for training: "
                               "loss.supervised needs a 'synthetic' training dataset")
        builders = VAL_BUILDERS if validation else {**TRAIN_BUILDERS, **VAL_BUILDERS}
        if kind not in builders:
            raise DatasetError(f"unknown dataset type {kind!r} "
                               f"(choose from {sorted([*builders, 'synthetic', 'concat'])})")
        return builders[kind](spec, size, semantics)
    except KeyError as exc:
        raise DatasetError(f"dataset {kind!r}: missing option {exc}") from None


GT_TRAIN_TYPES = ("synthetic",)  # training datasets that carry dense ground truth


def _build_concat(spec: dict[str, Any], size, semantics: str, flow_gt: bool) -> Dataset:
    """``type: concat``: the parts one after the other, or mixed in the shares of
    ``fractions``. With the supervised loss on (`flow_gt`), parts without dense ground truth
    are allowed beside at least one that has it (the synthetic anchor of an adaptation to
    unlabelled frames): their pairs carry an all-invalid ground truth, so only the
    unsupervised terms learn from them."""
    specs = spec["datasets"]
    if not isinstance(specs, list) or not specs:
        raise DatasetError("dataset 'concat': datasets must be a non-empty list")
    labelled = [isinstance(d, dict) and d.get("type") in GT_TRAIN_TYPES for d in specs]
    if flow_gt and not any(labelled):
        raise DatasetError("dataset 'concat': loss.supervised needs at least one part with "
                           f"dense ground truth (type {' or '.join(GT_TRAIN_TYPES)})")
    built = [build_dataset(d, size, semantics, flow_gt=flow_gt and has_gt)
             for d, has_gt in zip(specs, labelled)]
    if spec.get("match_appearance", False):
        built = _match_appearance(built, labelled)
    parts = [Unlabelled(part) if flow_gt and not has_gt else part
             for part, has_gt in zip(built, labelled)]
    fractions = spec.get("fractions")
    if fractions is None:
        return ConcatPairs(parts)
    return MixedPairs(parts, fractions)


def _match_appearance(parts: list[Dataset], labelled: list[bool]) -> list[Dataset]:
    """``match_appearance: true``: the labelled (synthetic) parts colour-matched to the
    statistics of the other parts' frames (training/appearance_match.py)."""
    from training.appearance_match import AppearanceMatched, target_stats

    targets = [p for p, has_gt in zip(parts, labelled) if not has_gt]
    if not targets or len(targets) == len(parts):
        raise DatasetError("dataset 'concat': match_appearance needs both a synthetic part "
                           "and a part of other frames whose colours it is matched to")
    mean, std = target_stats(targets)
    return [AppearanceMatched(p, mean, std) if has_gt else p
            for p, has_gt in zip(parts, labelled)]


class Unlabelled(Dataset):
    """A training set without ground truth inside a supervised mixture: its items get zero
    flow marked invalid everywhere (``flow``, ``valid_occ``), which the supervised loss
    ignores (it averages over valid pixels)."""

    def __init__(self, dataset: Dataset) -> None:
        self.dataset = dataset
        self.has_semantics = getattr(dataset, "has_semantics", False)
        self.name = getattr(dataset, "name", "?")

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, idx: int) -> dict[str, Any]:
        item = dict(self.dataset[idx])
        h, w = item["img1"].shape[-2:]
        item.update(flow=np.zeros((h, w, 2), np.float32), valid_occ=np.zeros((h, w), bool))
        return item


class ConcatPairs(torch.utils.data.ConcatDataset):
    """Several training datasets as one (``type: concat``, ``datasets: [...]``)."""

    def __init__(self, parts: list[Dataset]) -> None:
        super().__init__(parts)
        self.has_semantics = all(getattr(p, "has_semantics", False) for p in parts)
        self.name = "+".join(getattr(p, "name", "?") for p in parts)


class MixedPairs(Dataset):
    """Several training datasets drawn in fixed shares (``concat`` with ``fractions``).

    An epoch of the training stream is a permutation of this set, so part i supplies
    ``fractions[i]`` of every epoch whatever its length: each part gets a virtual length
    in proportion to its share, long enough that the part whose pairs run out first is
    seen whole once, and virtual index j of part i is its pair ``j % len(part)``.
    """

    def __init__(self, parts: list[Dataset], fractions: list[float]) -> None:
        try:
            shares = [float(f) for f in fractions]
        except (TypeError, ValueError):
            raise DatasetError(f"dataset 'concat': fractions must be numbers, got {fractions!r}"
                               ) from None
        if len(shares) != len(parts) or any(f <= 0 for f in shares):
            raise DatasetError(f"dataset 'concat': fractions needs one positive share per "
                               f"dataset ({len(parts)}), got {fractions!r}")
        total = sum(shares)
        shares = [f / total for f in shares]
        epoch = max(len(p) / f for p, f in zip(parts, shares))
        self.parts = parts
        self.lengths = [max(1, round(f * epoch)) for f in shares]
        self.offsets = np.cumsum([0, *self.lengths])
        self.has_semantics = all(getattr(p, "has_semantics", False) for p in parts)
        self.name = "+".join(f"{getattr(p, 'name', '?')} ({f:.0%})"
                             for p, f in zip(parts, shares))

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def part_of(self, idx: int) -> tuple[int, int]:
        """(part, index within the part) of virtual index `idx`."""
        if not 0 <= idx < len(self):
            raise IndexError(idx)
        part = int(np.searchsorted(self.offsets, idx, side="right")) - 1
        return part, (idx - int(self.offsets[part])) % len(self.parts[part])

    def __getitem__(self, idx: int) -> dict[str, Any]:
        part, j = self.part_of(int(idx))
        return self.parts[part][j]
