"""Pieces shared by the fixture scripts of this folder: the release's config dicts, its
modules (with stubs for what they import and do not use), seeded smooth fields and one-hot
maps."""

from __future__ import annotations

import sys
import types
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F


class Cfg(dict):
    """Attribute access on a dict, as the release's EasyDict configs."""

    __getattr__ = dict.__getitem__

    def __setattr__(self, key, value):
        self[key] = value


def import_release(root: Path) -> dict[str, types.ModuleType]:
    """The release's modules this script uses (stubs for torchvision and tensorboardX)."""
    sys.modules.setdefault("torchvision", types.ModuleType("torchvision"))
    tbx = types.ModuleType("tensorboardX")
    tbx.SummaryWriter = object
    sys.modules.setdefault("tensorboardX", tbx)
    sys.path.insert(0, str(root))
    import importlib

    names = {"flow_loss": "losses.flow_loss", "warp": "utils.warp_utils",
             "sp": "transforms.ar_transforms.sp_transfroms",
             "oc": "transforms.ar_transforms.oc_transforms",
             "base_trainer": "trainer.base_trainer", "flow_utils": "utils.flow_utils"}
    return {k: importlib.import_module(v) for k, v in names.items()}


def smooth_field(rng: np.random.Generator, b: int, c: int, h: int, w: int,
                 scale: float) -> np.ndarray:
    """Smooth random fields (B x C x h x w float32): coarse noise resized bilinearly."""
    small = rng.normal(0, scale, (b * c, 1, max(h // 4, 2), max(w // 4, 2))).astype(np.float32)
    big = F.interpolate(torch.from_numpy(small), (h, w), mode="bilinear", align_corners=True)
    return big.view(b, c, h, w).numpy()


def one_hot19(labels: np.ndarray) -> torch.Tensor:
    """B x H x W trainIds -> B x 19 x H x W float one-hot maps, as the release's loader."""
    return F.one_hot(torch.from_numpy(labels).long(), 19).permute(0, 3, 1, 2).float()
