"""The switches between the release's behaviour and this code's (docs/method.md, the
"Release:" paragraphs): one config key per departure, with this code's value (the
default) and the release's (set by every paper config through `base_kitti_release.yaml`).

The stage-B data and Cityscapes' single OneCycle are not switches of the code but the
paper configs' `data.stages` and `optim.lr` (docs/method.md, "Schedule", "Release:").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Switch:
    """One departure: its key, this code's value, the release's, where it is documented."""

    key: str
    ours: Any
    release: Any
    doc: str


SWITCHES: tuple[Switch, ...] = (
    Switch("ar.label_warp", "nearest", "bilinear_onehot", "Inputs and label maps"),
    Switch("loss.occlusion_levels", "each", "finest_downsampled", "Occlusion"),
    Switch("loss.photometric_masking", "maps", "images", "Photometric loss"),
    Switch("ar.flow_l1", "sum", "mean", "AR self-supervision (a)"),
    Switch("ar.affine_space", "pixels", "normalised", "AR self-supervision (b)"),
    Switch("ar.rotate_between_draw", "uniform", "fixed_min", "AR self-supervision (c)"),
    Switch("ar.noise_std", 0.02, 0.04, "AR self-supervision (d)"),
    Switch("ar.noise_draw", "per_image", "per_batch", "AR self-supervision (f)"),
    Switch("ar.mask_resample", "nearest", "bilinear", "AR self-supervision (e)"),
    Switch("sem_aug.background", "plain", "jittered", "Semantic augmentation (a)"),
    Switch("sem_aug.vehicles_cached", "all", "one_random", "Semantic augmentation (b)"),
    Switch("sem_aug.entry_draw", "independent", "distinct", "Semantic augmentation (c)"),
    Switch("sem_aug.frame2_blend", "threshold", "soft", "Semantic augmentation (d)"),
    Switch("sem_aug.sky_only_pass", True, False, "Semantic augmentation (e)"),
    Switch("sem_aug.box_size", "count", "extent", "Semantic augmentation (f)"),
    Switch("sem_aug.new_occ_mask", "thresholded", "soft", "Semantic augmentation (g)"),
    Switch("optim.reset_at_stage_switch", False, True, "Schedule (b)"),
    Switch("optim.decay_biases", True, False, "Schedule (c)"),
    Switch("optim.eps", 1.0e-8, 1.0e-7, "Schedule (c)"),
    Switch("run.val_resize", "align_corners", "half_pixel", "Evaluation"),
    Switch("run.val_empty_occ", "skip", "zero", "Evaluation"),
)


def value_at(cfg: dict[str, Any], key: str) -> Any:
    """cfg["a"]["b"] for key "a.b"."""
    node: Any = cfg
    for part in key.split("."):
        node = node[part]
    return node


def behaviour(cfg: dict[str, Any]) -> dict[str, str]:
    """Per switch: "release", "this code" or "other" for a resolved config."""
    out = {}
    for sw in SWITCHES:
        v = value_at(cfg, sw.key)
        out[sw.key] = ("release" if v == sw.release else "this code" if v == sw.ours
                       else "other")
    return out


def check_switches(cfg: dict[str, Any]) -> None:
    """Each switch takes this code's value or the release's (numbers: any positive eps, a
    noise std >= 0); `sem_aug.entry_draw: distinct` needs a cache at least one batch big.
    Raises InputError naming the key."""
    from semarflow_core.errors import InputError

    for sw in SWITCHES:
        v = value_at(cfg, sw.key)
        if isinstance(sw.ours, (bool, str)):
            if v not in (sw.ours, sw.release) or type(v) is not type(sw.ours):
                raise InputError(f"{sw.key} must be {sw.ours!r} (this code) or "
                                 f"{sw.release!r} (the release), got {v!r}")
        elif not isinstance(v, (int, float)) or isinstance(v, bool) or v < 0 or (
                sw.key == "optim.eps" and v <= 0):
            bound = "> 0" if sw.key == "optim.eps" else ">= 0"
            raise InputError(f"{sw.key} must be a number {bound}, got {v!r}")
    if (cfg["sem_aug"]["entry_draw"] == "distinct"
            and int(cfg["sem_aug"]["cache_size"]) < int(cfg["optim"]["batch_size"])):
        raise InputError("sem_aug.entry_draw distinct draws a batch of different entries: "
                         "sem_aug.cache_size must be >= optim.batch_size")
