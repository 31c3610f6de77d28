"""Validation datasets with KITTI-format ground truth: ``kitti_flow`` (KITTI 2012 / 2015
flow training sets) and ``benchmark`` (the KITTI-2015-style layout `synth` writes).

Items are those of a `PairDataset` plus the ground truth at the original resolution
(numpy): ``flow`` (h x w x 2), ``valid_occ``, ``valid_noc``, ``obj_map`` (or None) and
``sem_orig``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
from torch.utils.data import Dataset

from semarflow_core.dataset_layout import FlowBenchmarkLayout
from semarflow_core.errors import DatasetError
from training.pair_datasets import PairDataset, require_dir, sem_path, to_item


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
    root = require_dir(Path(spec["root"]), f"KITTI {year} flow training root")
    default_cam = "image_2" if year == 2015 else "colored_0"
    layout = FlowBenchmarkLayout.kitti(root, spec.get("camera", default_cam))
    sem_root = Path(spec["semantic_root"]) if spec.get("semantic_root") else None
    ids = layout.pair_ids()
    if not ids:
        raise DatasetError(f"{root / 'flow_occ'}: no *_10.png ground-truth files")
    pairs, occ, noc, obj = [], [], [], []
    for i in ids:
        pa, pb = layout.image_path(i, 10), layout.image_path(i, 11)
        pairs.append((pa, pb, sem_path(pa, root, sem_root), sem_path(pb, root, sem_root)))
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
