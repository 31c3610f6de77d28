"""Validation during training: KITTI metrics of the model on datasets with ground truth,
and the no-ground-truth score (training.nogt_validation) on sets without."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch

from semarflow_core.flow_resize import resize_flow
from semarflow_core.metrics import aggregate, evaluate_pair, resize_flow_half_pixel
from training.datasets import build_dataset
from training.nogt_validation import NOGT_TYPE, build_nogt_dataset, evaluate_nogt


def build_val_set(spec: dict[str, Any], size: tuple[int, int]) -> Any:
    """A validation set from a ``data.val`` spec (without its name): ground truth from
    training.datasets, or ``type: sequences_nogt`` (no ground truth needed)."""
    if spec.get("type") == NOGT_TYPE:
        return build_nogt_dataset(spec, size)
    return build_dataset(spec, size, "optional", True)


@torch.no_grad()
def evaluate_sets(model: torch.nn.Module, val_sets: list[tuple[str, Any]], device: torch.device,
                  autocast: Callable[[], Any], one_hot: Callable[[Any], Any],
                  limit: int = 0, resize: str = "align_corners",
                  empty_occ: str = "skip") -> dict[str, float]:
    """Per-image-averaged metrics of `model` on each (name, dataset); keys 'name/metric'.

    The prediction (network size) is resized to the ground truth's resolution and scored
    there, as `semarflow eval` scores a written flow file. `limit` > 0 scores only the first
    pairs of each set. `resize` / `empty_occ`: run.val_resize / run.val_empty_occ
    (docs/method.md, "Evaluation", "Release:"). Sets without ground truth get
    `evaluate_nogt`'s keys (census_fb, fb_pass, ...; `limit` pairs spread over the set)."""
    model.eval()
    results: dict[str, float] = {}
    for name, ds in val_sets:
        if getattr(ds, "ground_truth", True) is False:
            res = evaluate_nogt(model, ds, device, one_hot, autocast, limit)
            results.update({f"{name}/{k}": float(v) for k, v in res.items()})
            continue
        per_pair = []
        n = len(ds) if not limit else min(limit, len(ds))
        for i in range(n):
            item = ds[i]
            img1 = item["img1"][None].to(device).float() / 255.0
            img2 = item["img2"][None].to(device).float() / 255.0
            s1, s2 = item["sem1"][None].to(device), item["sem2"][None].to(device)
            with autocast():
                flow = model(img1, img2, one_hot(s1), one_hot(s2))["flows_fw"][0]
            if resize == "half_pixel":
                pred = resize_flow_half_pixel(flow.float()[0].permute(1, 2, 0).cpu().numpy(),
                                              item["flow"].shape[:2])
            else:
                flow = resize_flow(flow.float(), item["flow"].shape[:2])
                pred = flow[0].permute(1, 2, 0).cpu().numpy()
            sem = item.get("sem_orig") if ds.has_semantics else None
            per_pair.append(evaluate_pair(pred, item["flow"], item["valid_occ"],
                                          item.get("valid_noc"), item.get("obj_map"), sem))
        for k, v in aggregate(per_pair, empty_occ=empty_occ).items():
            if isinstance(v, (int, float)):
                results[f"{name}/{k}"] = float(v)
    return results
