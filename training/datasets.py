"""Training and validation datasets, built from a config spec (`build_dataset`).

Every training dataset is a list of frame pairs (image paths + optional semantic paths)
that is read, optionally cropped, and resized to the network size (images bilinear,
label maps nearest neighbour; one-hot happens later on the device, after augmentation).
Items are dicts of uint8 tensors: ``img1``, ``img2`` (3 x H x W RGB), ``sem1``, ``sem2``
(H x W trainIds, all 255 when the dataset has no semantic maps).

Validation datasets add the ground truth at the original resolution (numpy):
``flow`` (h x w x 2), ``valid_occ``, ``valid_noc``, ``obj_map`` (or None), ``sem_orig``.

Builders (``type`` in a dataset spec): ``kitti_raw``, ``kitti_multiview``, ``kitti_flow``,
``cityscapes``, ``sequences`` (the layout `bag2dataset` and `synth` write), ``benchmark``
(KITTI-2015-style layout), ``synthetic`` (pairs rendered on the fly by training.synth) and
``concat`` (several of them). A missing or malformed dataset raises `DatasetError` naming
the path and what was expected. The datasets live in one module per kind:
pair_datasets.py (file layouts), synthetic_dataset.py, flow_gt_datasets.py (ground truth
for validation) and dataset_mixtures.py (``concat``); their names are importable from here.
"""

from __future__ import annotations

from typing import Any

from torch.utils.data import Dataset

from semarflow_core.errors import DatasetError
from training.dataset_mixtures import ConcatPairs, MixedPairs, Unlabelled
from training.flow_gt_datasets import FlowGTDataset, benchmark, kitti_flow
from training.pair_datasets import (
    EXCLUDED_FRAMES,
    PairDataset,
    cityscapes,
    kitti_multiview,
    kitti_raw,
    read_labels,
    read_rgb,
    sequences,
    to_item,
)
from training.synthetic_dataset import CAMERA_KEYS, LIGHT_KEYS, SyntheticPairs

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


__all__ = [
    "CAMERA_KEYS", "EXCLUDED_FRAMES", "GT_TRAIN_TYPES", "LIGHT_KEYS", "TRAIN_BUILDERS",
    "VAL_BUILDERS", "ConcatPairs", "FlowGTDataset", "MixedPairs", "PairDataset",
    "SyntheticPairs", "Unlabelled", "benchmark", "build_dataset", "cityscapes",
    "kitti_flow", "kitti_multiview", "kitti_raw", "read_labels", "read_rgb", "sequences",
    "to_item",
]
