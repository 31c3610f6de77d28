"""Training configuration: YAML files with `base:` inheritance, defaults and `--set` overrides.

A config file is a YAML mapping. ``base: other.yaml`` (or a list) names files (relative to
this one) that are loaded first and deep-merged underneath (mappings merge key by key,
everything else is replaced). Every key must exist in `DEFAULTS` (typos fail loudly),
except inside dataset specs (``data.stages[*].dataset``, ``data.val[*]``), which the
dataset builders check. ``--set a.b.c=VALUE`` parses VALUE as YAML; list items are
addressed by index (``data.stages.1.start=5000``).
"""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path
from typing import Any

import yaml

from semarflow_core.errors import InputError
from semarflow_core.fileutil import atomic_write
from training.augment import ARConfig
from training.semantic_aug import SemAugConfig


def _dataclass_defaults(cls: type, skip: tuple[str, ...] = ()) -> dict[str, Any]:
    out = {}
    for f in dataclasses.fields(cls):
        if not f.init or f.name in skip:
            continue
        value = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        out[f.name] = list(value) if isinstance(value, tuple) else value
    return out


DEFAULTS: dict[str, Any] = {
    "name": "semarflow",
    "seed": 0,
    # init: a checkpoint whose weights the run starts from (fine-tuning / a new schedule)
    "model": {"variant": "final", "sem_enc_layers": None, "learned_upsampler": None,
              "init": None},
    "data": {
        "size": [256, 832],
        "hflip": True,
        "swap": True,
        "workers": 4,
        # list of {start: iteration, dataset: {type: ..., ...}} (stage A, stage B, ...)
        "stages": [],
        # list of {name: ..., type: ..., ...} datasets with ground truth
        "val": [],
    },
    "optim": {
        "iters": 200000,
        "batch_size": 4,
        "betas": [0.9, 0.999],
        "weight_decay": 1.0e-6,
        "grad_clip": 10.0,
        # list of {start, type: constant, lr} / {start, type: onecycle, max_lr, pct_start,
        # div_factor, final_div_factor}; a phase lasts until the next one (or `iters`)
        "lr": [{"start": 0, "type": "constant", "lr": 2.0e-4}],
    },
    "loss": {
        "stage1": 50000,           # switch of photometric weights and occlusion test
        "level_weights": [1.0, 1.0, 1.0, 1.0, 0.0],
        "weights_before": {"l1": 0.15, "ssim": 0.85, "census": 0.0},
        "weights_after": {"l1": 0.0, "ssim": 0.0, "census": 1.0},
        "occlusion_before": "range",
        "occlusion_after": "fb",
        "smooth_weight": 0.0,      # 75 for the ARFlow rows
        "smooth_alpha": 10.0,
        "with_backward": True,
    },
    "ar": {"enabled": True, "start": 50000, "weight": 0.02, **_dataclass_defaults(ARConfig)},
    "sem_aug": {"enabled": True, "start": 150000, "weight": 0.02,
                **_dataclass_defaults(SemAugConfig)},
    "run": {
        "device": "auto",          # auto | cpu | cuda | cuda:N
        "amp": "none",             # none | bf16 | fp16 (fp16 on CUDA only)
        "threads": 0,              # torch CPU threads (0 = leave as is)
        "ckpt_every": 5000,
        "keep_every": 0,           # also keep iter_NNNNNNN.pt every N iterations (0 = no)
        "val_every": 5000,
        "val_max_pairs": 0,        # 0 = all
        "val_at_start": False,     # validate the starting weights too (iteration 0)
        "best_metric": "EPE_all",  # of the first validation set, lower is better
        "log_every": 50,
        "image_every": 1000,
        "tensorboard": True,
        "progress": True,
        "deterministic": False,
    },
}

FREE_FORM = {("data", "stages"), ("data", "val"), ("optim", "lr")}


def deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """Recursive merge: mappings merge, anything else in `over` replaces."""
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def load_yaml(path: str | Path, _seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """Load one config file with its `base:` chain (not merged with DEFAULTS)."""
    path = Path(path).resolve()
    if path in _seen:
        raise InputError(f"{path}: circular 'base:' chain")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except FileNotFoundError:
        raise InputError(f"config not found: {path}") from None
    except yaml.YAMLError as exc:
        raise InputError(f"{path}: invalid YAML ({exc})") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: a config must be a YAML mapping")
    bases = data.pop("base", None) or []
    if isinstance(bases, str):
        bases = [bases]
    merged: dict[str, Any] = {}
    for b in bases:
        merged = deep_merge(merged, load_yaml(path.parent / b, (*_seen, path)))
    return deep_merge(merged, data)


def _check_keys(cfg: dict[str, Any], ref: dict[str, Any], prefix: tuple[str, ...] = ()) -> None:
    for key, value in cfg.items():
        where = ".".join((*prefix, key))
        if key not in ref:
            raise InputError(f"unknown config key {where!r}")
        if (*prefix, key) in FREE_FORM:
            if not isinstance(value, list):
                raise InputError(f"config key {where!r} must be a list")
            continue
        if isinstance(ref[key], dict):
            if not isinstance(value, dict):
                raise InputError(f"config key {where!r} must be a mapping")
            _check_keys(value, ref[key], (*prefix, key))


def parse_override(text: str) -> tuple[list[str], Any]:
    """``a.b=1`` -> (["a", "b"], 1); the value is parsed as YAML."""
    if "=" not in text:
        raise InputError(f"--set expects KEY=VALUE, got {text!r}")
    key, value = text.split("=", 1)
    if not key.strip():
        raise InputError(f"--set expects KEY=VALUE, got {text!r}")
    try:
        parsed = yaml.safe_load(value) if value.strip() else ""
    except yaml.YAMLError as exc:
        raise InputError(f"--set {key}: cannot parse {value!r} ({exc})") from None
    return key.strip().split("."), parsed


def apply_override(cfg: dict[str, Any], keys: list[str], value: Any) -> None:
    """Set cfg[k1][k2]... = value (list items by integer index)."""
    node: Any = cfg
    for i, k in enumerate(keys):
        last = i == len(keys) - 1
        if isinstance(node, list):
            try:
                idx = int(k)
                if last:
                    node[idx] = value
                else:
                    node = node[idx]
            except (ValueError, IndexError):
                raise InputError(f"--set {'.'.join(keys)}: no list item {k!r}") from None
        elif isinstance(node, dict):
            if last:
                node[k] = value
            else:
                if k not in node:
                    node[k] = {}
                node = node[k]
        else:
            raise InputError(f"--set {'.'.join(keys)}: {'.'.join(keys[:i])} is not a mapping")


def resolve(cfg: dict[str, Any], overrides: list[str] | None = None) -> dict[str, Any]:
    """DEFAULTS <- cfg <- overrides, checked."""
    _check_keys(cfg, DEFAULTS)
    out = deep_merge(DEFAULTS, cfg)
    for text in overrides or []:
        keys, value = parse_override(text)
        apply_override(out, keys, value)
    _check_keys(out, DEFAULTS)
    validate(out)
    return out


def load_config(path: str | Path, overrides: list[str] | None = None) -> dict[str, Any]:
    """Load a YAML config (with bases), merge defaults and `--set` overrides."""
    return resolve(load_yaml(path), overrides)


def validate(cfg: dict[str, Any]) -> None:
    """Check values the trainer relies on; raise InputError with the key."""
    h, w = cfg["data"]["size"]
    if h % 64 or w % 64 or h <= 0 or w <= 0:
        raise InputError(f"data.size must be multiples of 64, got {h}x{w}")
    if not cfg["data"]["stages"]:
        raise InputError("data.stages is empty: give at least one training dataset")
    for i, st in enumerate(cfg["data"]["stages"]):
        if not isinstance(st, dict) or "dataset" not in st or not isinstance(st["dataset"], dict):
            raise InputError(f"data.stages.{i} must be a mapping with a 'dataset' mapping")
    if cfg["data"]["stages"][0].get("start", 0) != 0:
        raise InputError("data.stages.0.start must be 0")
    for i, v in enumerate(cfg["data"]["val"]):
        if not isinstance(v, dict) or "type" not in v:
            raise InputError(f"data.val.{i} must be a dataset mapping with a 'type'")
    for i, ph in enumerate(cfg["optim"]["lr"]):
        if not isinstance(ph, dict) or ph.get("type") not in ("constant", "onecycle"):
            raise InputError(f"optim.lr.{i}.type must be 'constant' or 'onecycle'")
    if cfg["optim"]["lr"][0].get("start", 0) != 0:
        raise InputError("optim.lr.0.start must be 0")
    if cfg["run"]["amp"] not in ("none", "bf16", "fp16"):
        raise InputError(f"run.amp must be none, bf16 or fp16, got {cfg['run']['amp']!r}")
    for key in ("occlusion_before", "occlusion_after"):
        if cfg["loss"][key] not in ("fb", "range"):
            raise InputError(f"loss.{key} must be 'fb' or 'range'")
    if int(cfg["optim"]["batch_size"]) < 1 or int(cfg["optim"]["iters"]) < 0:
        raise InputError("optim.batch_size must be >= 1 and optim.iters >= 0")
    if int(cfg["run"]["ckpt_every"]) < 1:
        raise InputError("run.ckpt_every must be >= 1")


def save_config(cfg: dict[str, Any], path: str | Path) -> None:
    """Write the resolved config as YAML (atomic)."""
    with atomic_write(path) as tmp:
        tmp.write_text(yaml.safe_dump(cfg, sort_keys=False))


def section_kwargs(section: dict[str, Any], cls: type) -> dict[str, Any]:
    """The keys of a config section that are fields of dataclass `cls`."""
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    return {k: v for k, v in section.items() if k in names}
