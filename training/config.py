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
from training.losses import DISTILL_REGIONS, PWC_LEVEL_WEIGHTS
from training.pair_augment import FramePhotometrics
from training.semantic_aug import SemAugConfig
from training.small_motion_pairs import SmallMotion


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
              "half_res_refiner": None, "init": None, "train_only": []},
    "data": {
        "size": [256, 832],
        "hflip": True,
        "swap": True,
        "workers": 4,
        # list of {start: iteration, dataset: {type: ..., ...}} (stage A, stage B, ...)
        "stages": [],
        # list of {name: ..., type: ..., ...} datasets with ground truth
        "val": [],
        # load-time augmentation (training.train_stream.StreamAugment; docs/training.md):
        # random crop [h, w] of the frame at `size` after a log-uniform rescale by `scale`
        "crop": None,
        "scale": [1.0, 1.0],
        "blank_semantics": 0.0,    # fraction of pairs trained with all-ignore label maps
        "photometric": _dataclass_defaults(FramePhotometrics),
        # share of pairs whose frame 2 is frame 1 under a small known motion (docs/training.md)
        "small_motion": _dataclass_defaults(SmallMotion),
    },
    "optim": {
        "iters": 200000,
        "batch_size": 4,
        "betas": [0.9, 0.999],
        "weight_decay": 1.0e-6,
        "grad_clip": 10.0,
        # departures from the release (docs/method.md, "Schedule", "Release:" (b), (c);
        # training/optimizer.py): this code's values; the paper configs set the release's
        "eps": 1.0e-8,                     # release 1e-7
        "decay_biases": True,              # release false (biases without weight decay)
        "reset_at_stage_switch": False,    # release true (a new Adam at each data stage)
        "ema_decay": 0.0,          # > 0: validate and export a moving average of the weights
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
        # departures from the release (docs/method.md, "Occlusion", "Photometric loss"):
        # this code's values; the release's are finest_downsampled and images
        "occlusion_levels": "each",
        "photometric_masking": "maps",
        # the first pass's photometric term (the paper's loss): weight and active iterations
        "photometric": {"weight": 1.0, "start": 0, "stop": None},
        # supervised multi-scale EPE on dense ground truth (synthetic data only): off in
        # every paper config; pre-training on the generator's exact flow (docs/training.md)
        "supervised": {"weight": 0.0, "start": 0, "stop": None, "norm": "robust",
                       "level_weights": list(PWC_LEVEL_WEIGHTS)},
        # distillation from the frozen starting model (model.init): L1 between the flow and
        # the teacher's where the first pass's forward-backward check finds frame 1
        # occluded (region: occluded) or everywhere (all); off in every paper config, for
        # adapting a trained model to unlabelled frames (docs/training.md)
        "distill": {"weight": 0.0, "start": 0, "stop": None, "region": "occluded"},
    },
    "ar": {"enabled": True, "start": 50000, "weight": 0.02, **_dataclass_defaults(ARConfig)},
    "sem_aug": {"enabled": True, "start": 150000, "weight": 0.02,
                **_dataclass_defaults(SemAugConfig)},
    "run": {
        "device": "auto",          # auto | cpu | cuda | cuda:N
        # auto = bf16 on CPUs with AMX / AVX512-BF16, none (fp32) elsewhere and on CUDA;
        # a same-seed fp32/bf16 pair of 300-iteration runs trained alike
        # (docs/training.md, "Mixed precision")
        "amp": "auto",             # auto | none | bf16 | fp16 (fp16 on CUDA only)
        "threads": 0,              # torch CPU threads (0 = leave as is)
        "ckpt_every": 5000,
        "keep_every": 0,           # also keep iter_NNNNNNN.pt every N iterations (0 = no)
        "val_every": 5000,
        "val_max_pairs": 0,        # 0 = all
        "val_at_start": False,     # validate the starting weights too (iteration 0)
        # departures from the release's validation (docs/method.md, "Evaluation"):
        # this code's values; the release's are half_pixel and zero
        "val_resize": "align_corners",
        "val_empty_occ": "skip",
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
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except FileNotFoundError:
        raise InputError(f"config not found: {path}") from None
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a UTF-8 text file (byte {exc.start}); a config is "
                         "YAML text") from None
    except yaml.YAMLError as exc:
        raise InputError(f"{path}: invalid YAML ({' '.join(str(exc).split())})") from None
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
    _check_types(cfg, DEFAULTS)
    from training.config_validation import validate_values

    validate_values(cfg)  # ranges, finite numbers everywhere, optim.lr phases
    if len(cfg["data"]["size"]) != 2:
        raise InputError(f"data.size must be [h, w], got {cfg['data']['size']!r}")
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
    if cfg["run"]["amp"] not in ("auto", "none", "bf16", "fp16"):
        raise InputError(f"run.amp must be auto, none, bf16 or fp16, got {cfg['run']['amp']!r}")
    _validate_augment(cfg["data"])
    _validate_terms(cfg["loss"])
    from training.release_switches import check_switches

    check_switches(cfg)  # docs/method.md, "Release:" paragraphs
    for key in ("occlusion_before", "occlusion_after"):
        if cfg["loss"][key] not in ("fb", "range"):
            raise InputError(f"loss.{key} must be 'fb' or 'range'")
    if not 0.0 <= float(cfg["optim"]["ema_decay"]) < 1.0:
        raise InputError(f"optim.ema_decay must be in [0, 1), got {cfg['optim']['ema_decay']}")
    if int(cfg["optim"]["batch_size"]) < 1 or int(cfg["optim"]["iters"]) < 0:
        raise InputError("optim.batch_size must be >= 1 and optim.iters >= 0")
    for key in ("ckpt_every", "val_every", "log_every"):  # used as `it % N`
        if int(cfg["run"][key]) < 1:
            raise InputError(f"run.{key} must be >= 1, got {cfg['run'][key]}")
    for key in ("image_every", "keep_every", "val_max_pairs", "threads"):  # 0 = off / all
        if int(cfg["run"][key]) < 0:
            raise InputError(f"run.{key} must be >= 0, got {cfg['run'][key]}")
    if int(cfg["data"]["workers"]) < 0:
        raise InputError(f"data.workers must be >= 0, got {cfg['data']['workers']}")


# keys whose default is null but whose value, when given, is an integer
_INT_OR_NULL = {("model", "sem_enc_layers"), ("loss", "photometric", "stop"),
                ("loss", "supervised", "stop"), ("loss", "distill", "stop")}


def _check_types(cfg: dict[str, Any], ref: dict[str, Any], prefix: tuple[str, ...] = ()) -> None:
    """Every value has the type of its default (an int key gets an integer, a number key a
    finite number, a switch true/false), so `--set optim.iters=abc` fails here with the
    key instead of deep inside the trainer."""
    import math

    for key, value in cfg.items():
        path = (*prefix, key)
        where = ".".join(path)
        default = ref.get(key)
        if path in FREE_FORM:
            continue
        if isinstance(default, dict):
            _check_types(value, default, path)
            continue
        if path in _INT_OR_NULL:
            default = 0 if value is not None else None
        if default is None:
            continue
        if isinstance(default, bool):
            ok = isinstance(value, bool)
            want = "true or false"
        elif isinstance(default, int):
            ok = (isinstance(value, int) and not isinstance(value, bool)) or (
                isinstance(value, float) and value.is_integer())
            want = "an integer"
        elif isinstance(default, float):
            ok = (isinstance(value, (int, float)) and not isinstance(value, bool)
                  and math.isfinite(value))
            want = "a finite number"
        elif isinstance(default, str):
            ok, want = isinstance(value, str), "a string"
        elif isinstance(default, list):
            ok, want = isinstance(value, list), "a list"
            if ok and default and all(isinstance(v, (int, float)) for v in default):
                ok = all(isinstance(v, (int, float)) and not isinstance(v, bool)
                         and math.isfinite(v) for v in value)
                want = "a list of finite numbers"
        else:
            continue
        if not ok:
            raise InputError(f"config key {where!r} must be {want}, got {value!r}")


def _validate_augment(data: dict[str, Any]) -> None:
    crop = data["crop"]
    if crop is not None:
        if (not isinstance(crop, list) or len(crop) != 2
                or any(not isinstance(v, int) or v <= 0 or v % 64 for v in crop)):
            raise InputError(f"data.crop must be null or [h, w] in multiples of 64, got {crop!r}")
        h, w = data["size"]
        if crop[0] > h * data["scale"][1] or crop[1] > w * data["scale"][1]:
            raise InputError(f"data.crop {crop} is larger than data.size {data['size']} "
                             "at the largest data.scale")
    sc = data["scale"]
    if (not isinstance(sc, list) or len(sc) != 2 or not all(isinstance(v, (int, float))
                                                             for v in sc)
            or not 0 < sc[0] <= sc[1] <= 4):
        raise InputError(f"data.scale must be [lo, hi] with 0 < lo <= hi <= 4, got {sc!r}")
    if not 0.0 <= float(data["blank_semantics"]) <= 1.0:
        raise InputError("data.blank_semantics must be a fraction in [0, 1]")


def _validate_terms(loss: dict[str, Any]) -> None:
    for name in ("photometric", "supervised", "distill"):
        term = loss[name]
        if float(term["weight"]) < 0:
            raise InputError(f"loss.{name}.weight must be >= 0")
        if term["stop"] is not None and int(term["stop"]) <= int(term["start"]):
            raise InputError(f"loss.{name}.stop must be null or > loss.{name}.start")
    if loss["supervised"]["norm"] not in ("epe", "robust"):
        raise InputError("loss.supervised.norm must be 'epe' or 'robust'")
    if len(loss["supervised"]["level_weights"]) != 5:
        raise InputError("loss.supervised.level_weights needs 5 weights (finest first)")
    if loss["distill"]["region"] not in DISTILL_REGIONS:
        raise InputError(f"loss.distill.region must be one of {', '.join(DISTILL_REGIONS)}")


def save_config(cfg: dict[str, Any], path: str | Path) -> None:
    """Write the resolved config as YAML (atomic)."""
    with atomic_write(path) as tmp:
        tmp.write_text(yaml.safe_dump(cfg, sort_keys=False))


def section_kwargs(section: dict[str, Any], cls: type) -> dict[str, Any]:
    """The keys of a config section that are fields of dataclass `cls`."""
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    return {k: v for k, v in section.items() if k in names}
