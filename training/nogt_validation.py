"""Validation without ground truth: how well the predicted flow explains held-out frames.

For a user's own recordings there is no ground-truth flow, so `semarflow adapt` scores a
checkpoint by the same two quantities its unsupervised loss is built from
(docs/training.md, "Adapting to your camera"), measured on held-out sequences:

- ``census_fb``: the soft census distance (training.losses.census_distance) between frame 1
  and frame 2 warped back by the forward flow, averaged over the pixels that pass the
  forward-backward consistency check (training.losses.occlusion_fb) — lower is better;
- ``fb_pass``: the fraction of pixels that pass that check — higher is better (a model
  cannot lower ``census_fb`` by declaring hard pixels occluded without lowering it).

- ``hidden_epe``: how far the flow moves when its match is hidden. Rectangles of frame 2
  are covered by patches cut from elsewhere in it (an occluder passing in front); on the
  frame-1 pixels that pass the check and whose match now lies under a patch, the endpoint
  distance (network pixels) between the flow with and without the patches — lower is
  better. The first two only see pixels whose match is visible; this one scores what a
  model predicts where it is not, which the unsupervised terms give no signal for
  (docs/training.md, "Adapting to your camera").

They are pooled over all pixels of all scored pairs (1-pixel image border excluded: census
is undefined there), at the network input size. Where a sequence carries ground truth
(``<seq>/flow_gt/<frame>.png``, KITTI 16-bit, flow from the previous frame to `frame`,
written by `semarflow adapt` from a bag's ``/ground_truth/flow``), ``EPE_all`` / ``Fl_all``
of the same pairs are reported beside, so the score can be checked against the real one.

A validation set of this kind is ``{type: sequences_nogt, root: DIR, split: val}`` in a
config's ``data.val`` (any option of the ``sequences`` dataset); the trainer logs
``<name>/census_fb`` etc. per validation step, and ``run.best_metric: census_fb`` picks
``best.pt`` by it.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import Dataset

from semarflow_core.errors import DatasetError
from semarflow_core.flow_resize import resize_flow
from training.datasets import sequences
from training.losses import census_distance, occlusion_fb, resize_area, warp

NOGT_TYPE = "sequences_nogt"
GT_DIR = "flow_gt"
SCORE_KEYS = ("census_fb", "fb_pass", "hidden_epe")
HIDDEN_PATCHES = 4  # per pair; each 1/5 of the height and 1/8 of the width


def gt_flow_path(image_path: str | Path) -> Path:
    """Where the ground truth of the pair ending at `image_path` lives (sequence layout)."""
    p = Path(image_path)
    return p.parent.parent / GT_DIR / p.name


class NoGTSequences(Dataset):
    """Frame pairs of a sequence-layout directory (default split ``val``) for validation
    without ground truth; items as training items (network size) plus, where a
    ``flow_gt`` file exists for the pair, ``flow`` / ``valid_occ`` at the original size."""

    ground_truth = False  # the trainer scores this set with `evaluate_nogt`

    def __init__(self, spec: dict[str, Any], size: tuple[int, int]) -> None:
        spec = {k: v for k, v in spec.items() if k != "type"}
        spec.setdefault("split", "val")
        self.base = sequences(spec, size, "optional")
        self.has_semantics = self.base.has_semantics
        self.name = f"{NOGT_TYPE} {spec['root']}:{spec['split']}"
        step = int(spec.get("frame_step", 1))
        # ground truth holds for consecutive frames only
        self.gt_paths = [gt_flow_path(pr[1]) if step == 1 else None for pr in self.base.pairs]

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, idx: int) -> dict[str, Any]:
        item: dict[str, Any] = self.base[idx]
        gt = self.gt_paths[idx]
        if gt is not None and gt.is_file():
            from semarflow_core.flow_io import read_flow

            try:
                flow, valid = read_flow(gt)
            except Exception as exc:  # FlowIOError and friends: name the file
                raise DatasetError(f"{gt}: cannot read ground truth ({exc})") from None
            item.update(flow=flow, valid_occ=valid)
        return item


def build_nogt_dataset(spec: dict[str, Any], size: tuple[int, int]) -> NoGTSequences:
    """The validation set of a ``type: sequences_nogt`` spec."""
    try:
        return NoGTSequences(spec, size)
    except KeyError as exc:
        raise DatasetError(f"dataset {NOGT_TYPE!r}: missing option {exc}") from None


@torch.no_grad()
def pair_score(img1: torch.Tensor, img2: torch.Tensor, flow12: torch.Tensor,
               flow21: torch.Tensor, passing: torch.Tensor | None = None
               ) -> tuple[float, float, float]:
    """Sums over one batch: (census distance on passing pixels, passing pixels, pixels).

    img1, img2: B x 3 x H x W in [0, 1]; flow12, flow21: B x 2 x h x w (the images are
    area-resized to the flow's size, as the photometric loss does); `passing`: the
    forward-backward check's pass mask of these flows when the caller has it already."""
    flow12, flow21 = flow12.float(), flow21.float()
    size = tuple(flow12.shape[-2:])
    i1, i2 = resize_area(img1.float(), size), resize_area(img2.float(), size)
    if passing is None:
        passing = 1.0 - occlusion_fb(flow12, flow21)
    interior = torch.zeros_like(passing)
    interior[..., 1:-1, 1:-1] = 1.0
    mask = passing * interior
    dist = census_distance(warp(i2, flow12), i1)
    return float((dist * mask).sum()), float(mask.sum()), float(interior.sum())


def hide_patches(img2: torch.Tensor, sem2: torch.Tensor, seed: int,
                 patches: int = HIDDEN_PATCHES) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Frame 2 (B x 3 x H x W) and its labels (B x H x W) with `patches` rectangles covered
    by patches of the same frame cut half a frame width away, and the covered mask
    (B x 1 x H x W, 1 = covered); positions drawn from `seed` (the same for every model)."""
    rng = np.random.default_rng([seed, 23])
    _, _, h, w = img2.shape
    ph, pw = max(1, h // 5), max(1, w // 8)
    img, sem = img2.clone(), sem2.clone()
    covered = torch.zeros_like(img2[:, :1])
    for _ in range(patches):
        y, x = int(rng.integers(0, h - ph + 1)), int(rng.integers(0, w - pw + 1))
        sx = (x + w // 2) % (w - pw + 1)
        img[..., y:y + ph, x:x + pw] = img2[..., y:y + ph, sx:sx + pw]
        sem[..., y:y + ph, x:x + pw] = sem2[..., y:y + ph, sx:sx + pw]
        covered[..., y:y + ph, x:x + pw] = 1.0
    return img, sem, covered


@torch.no_grad()
def hidden_match_sums(flow12: torch.Tensor, hidden12: torch.Tensor, passing: torch.Tensor,
                      covered: torch.Tensor) -> tuple[float, float]:
    """(sum of |hidden12 - flow12| over frame-1 pixels that pass the check and whose match
    under `flow12` falls on a covered pixel, their count); all at the flow's size."""
    size = tuple(flow12.shape[-2:])
    cov = F.interpolate(covered, size=size, mode="nearest")
    target = warp(cov, flow12.float(), padding="zeros")  # ~1: the match is under a patch
    mask = passing * (target > 0.5).float()
    dist = (hidden12.float() - flow12.float()).pow(2).sum(1, keepdim=True).sqrt()
    return float((dist * mask).sum()), float(mask.sum())


def scored_indices(n: int, limit: int) -> list[int]:
    """All pairs, or `limit` pairs spread evenly over the set (limit 0 = all)."""
    if not limit or limit >= n:
        return list(range(n))
    return sorted(set(np.rint(np.linspace(0, n - 1, limit)).astype(int).tolist()))


@torch.no_grad()
def evaluate_nogt(model: torch.nn.Module, ds: Dataset, device: torch.device,
                  one_hot: Callable[[torch.Tensor], torch.Tensor | None],
                  autocast: Callable[[], AbstractContextManager] = nullcontext,
                  limit: int = 0) -> dict[str, float]:
    """``census_fb``, ``fb_pass``, ``hidden_epe``, ``pairs`` and, on pairs with ground
    truth, ``EPE_all``, ``Fl_all`` and ``gt_pairs`` of `model` (in eval mode) on `ds`."""
    from semarflow_core.metrics import aggregate, evaluate_pair

    model.eval()
    census = passing = pixels = hidden_sum = hidden_px = 0.0
    per_pair = []
    idx = scored_indices(len(ds), limit)
    for i in idx:
        item = ds[i]
        img1 = item["img1"][None].to(device).float() / 255.0
        img2 = item["img2"][None].to(device).float() / 255.0
        s1, s2 = item["sem1"][None].to(device), item["sem2"][None].to(device)
        with autocast():
            out = model(img1, img2, one_hot(s1), one_hot(s2), with_backward=True)
        f12, f21 = out["flows_fw"][0].float(), out["flows_bw"][0].float()
        consistent = 1.0 - occlusion_fb(f12, f21)
        c, p, n = pair_score(img1, img2, f12, f21, consistent)
        census, passing, pixels = census + c, passing + p, pixels + n
        hid2, hsem2, covered = hide_patches(img2, s2, seed=i)
        with autocast():
            hidden = model(img1, hid2, one_hot(s1), one_hot(hsem2))["flows_fw"][0].float()
        d, m = hidden_match_sums(f12, hidden, consistent, covered)
        hidden_sum, hidden_px = hidden_sum + d, hidden_px + m
        if "flow" in item:
            pred = resize_flow(f12, item["flow"].shape[:2])[0].permute(1, 2, 0).cpu().numpy()
            per_pair.append(evaluate_pair(pred, item["flow"], item["valid_occ"]))
    res = {"census_fb": census / max(passing, 1.0), "fb_pass": passing / max(pixels, 1.0),
           "hidden_epe": hidden_sum / max(hidden_px, 1.0), "pairs": float(len(idx))}
    if per_pair:
        agg = aggregate(per_pair)
        res.update(EPE_all=float(agg["EPE_all"]), Fl_all=float(agg["Fl_all"]),
                   gt_pairs=float(len(per_pair)))
    return res
