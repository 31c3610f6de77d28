"""Value checks of a resolved training config, beyond the types `training.config` checks.

Run at load (`training.config.validate`), so `train` and `adapt` refuse a bad value in
one line naming its key before anything is created or trained, instead of a PyTorch
`ValueError` or ten iterations ending in a "non-finite loss":

- no number anywhere in the config (dataset specs and `optim.lr` phases included) is
  NaN or infinite;
- `optim.lr` is a non-empty list of phases with increasing integer `start`s and only
  the keys of their type; a `constant` phase has `lr` >= 0, a `onecycle` phase
  `max_lr` >= 0, `pct_start` in (0, 1), `div_factor` and `final_div_factor` > 0;
- `data.stages` start at integers >= 0 in increasing order;
- no setting takes a negative number; fractions and probabilities are at most 1; lists of
  numbers keep the length of their default, and `[lo, hi]` ranges have lo <= hi;
- loss weights, learning-rate settings and iteration counts are in range (`_RANGES`).
"""

from __future__ import annotations

import math
from typing import Any

from semarflow_core.errors import InputError

_ONECYCLE = {"max_lr": (0.0, None, True), "pct_start": (0.0, 1.0, False),
             "div_factor": (0.0, None, False), "final_div_factor": (0.0, None, False)}

_PHASE_KEYS = {"constant": {"start", "type", "lr"},
               "onecycle": {"start", "type", *_ONECYCLE}}

# key -> (low, high, low inclusive); high is always inclusive
_RANGES: dict[str, tuple[float | None, float | None, bool]] = {
    "seed": (0, None, True),
    "optim.weight_decay": (0.0, None, True),
    "optim.grad_clip": (0.0, None, False),
    "loss.stage1": (0, None, True),
    "loss.smooth_weight": (0.0, None, True),
    "loss.smooth_alpha": (0.0, None, True),
    "ar.weight": (0.0, None, True),
    "ar.start": (0, None, True),
    "sem_aug.weight": (0.0, None, True),
    "sem_aug.start": (0, None, True),
    "loss.photometric.start": (0, None, True),
    "loss.supervised.start": (0, None, True),
    "loss.distill.start": (0, None, True),
}


# [lo, hi] ranges: lo <= hi; probabilities and shares: <= 1; positive: > 0
_RANGE_LISTS = {"data.scale", "ar.blur_sigma", "ar.zoom", "ar.zoom_between",
                "sem_aug.scale_range", "sem_aug.vehicle_width", "sem_aug.vehicle_height"}
_POSITIVE = {"data.scale", "ar.zoom", "ar.zoom_between", "sem_aug.scale_range",
             "sem_aug.reference_size", "sem_aug.cache_size", "sem_aug.pole_window",
             "optim.eps"}
_FRACTION_SUFFIXES = ("_p", "_prob", "fraction", "_fill", "blank_semantics",
                      "small_motion.static")


def validate_values(cfg: dict[str, Any]) -> None:
    """Raise InputError (with the key) for a value the trainer cannot use."""
    from training.config import DEFAULTS

    _check_finite(cfg, "")
    _check_against_defaults(cfg, DEFAULTS, "")
    _check_lr(cfg["optim"]["lr"])
    _check_stages(cfg["data"]["stages"])
    for key, (lo, hi, lo_incl) in _RANGES.items():
        value = _get(cfg, key)
        if value is not None:
            _check_range(key, value, lo, hi, lo_incl)
    betas = cfg["optim"]["betas"]
    if len(betas) != 2 or not all(0.0 <= float(b) < 1.0 for b in betas):
        raise InputError(f"config key 'optim.betas' must be two numbers in [0, 1), got {betas!r}")
    for section in ("weights_before", "weights_after"):
        for name, value in cfg["loss"][section].items():
            _check_range(f"loss.{section}.{name}", value, 0.0, None, True)
    for i, value in enumerate(cfg["loss"]["level_weights"]):
        _check_range(f"loss.level_weights.{i}", value, 0.0, None, True)
    ar, sem_aug = cfg["ar"], cfg["sem_aug"]
    if sem_aug["background"] == "jittered" and (ar["contrast"] or ar["saturation"]):
        raise InputError("config keys 'ar.contrast' and 'ar.saturation' must be 0 with "
                         "'sem_aug.background: jittered' (the release's loader jitters "
                         f"brightness only), got {ar['contrast']!r} and {ar['saturation']!r}")
    if len(cfg["loss"]["level_weights"]) != 5:
        raise InputError("config key 'loss.level_weights' needs 5 weights (finest first), got "
                         f"{cfg['loss']['level_weights']!r}")


def _check_against_defaults(cfg: dict[str, Any], ref: dict[str, Any], prefix: str) -> None:
    """Every number whose default is a number is >= 0 (no setting takes a negative
    value), a fraction <= 1, a positive setting > 0; a list of numbers keeps the length of
    its default and a [lo, hi] range has lo <= hi."""
    for key, value in cfg.items():
        where = f"{prefix}.{key}" if prefix else key
        default = ref.get(key)
        if isinstance(default, dict) and isinstance(value, dict):
            _check_against_defaults(value, default, where)
        elif _is_number(default) and _is_number(value):
            _check_number(where, value)
        elif (isinstance(default, list) and default and all(map(_is_number, default))
              and isinstance(value, list)):
            if len(value) != len(default):
                raise InputError(f"config key {where!r} needs {len(default)} numbers "
                                 f"(like {default!r}), got {value!r}")
            for i, v in enumerate(value):
                _check_number(f"{where}.{i}", v, positive=where in _POSITIVE)
            if where in _RANGE_LISTS and value[0] > value[1]:
                raise InputError(f"config key {where!r} is a range [lo, hi] with lo <= hi, "
                                 f"got {value!r}")


def _check_number(where: str, value: Any, positive: bool | None = None) -> None:
    positive = where in _POSITIVE if positive is None else positive
    _check_range(where, value, 0.0, 1.0 if where.endswith(_FRACTION_SUFFIXES) else None,
                 not positive)


def _get(cfg: dict[str, Any], key: str) -> Any:
    node: Any = cfg
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def _check_finite(node: Any, where: str) -> None:
    if isinstance(node, dict):
        for k, v in node.items():
            _check_finite(v, f"{where}.{k}" if where else str(k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            _check_finite(v, f"{where}.{i}" if where else str(i))
    elif isinstance(node, float) and not math.isfinite(node):
        raise InputError(f"config key {where!r} must be a finite number, got {node!r}")


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _check_range(key: str, value: Any, lo: float | None, hi: float | None,
                 lo_incl: bool) -> None:
    if not _is_number(value) or not math.isfinite(value):
        raise InputError(f"config key {key!r} must be a finite number, got {value!r}")
    low_ok = lo is None or (value >= lo if lo_incl else value > lo)
    if not low_ok or (hi is not None and value > hi):
        bounds = [f"{'>=' if lo_incl else '>'} {lo}" if lo is not None else "",
                  f"<= {hi}" if hi is not None else ""]
        raise InputError(f"config key {key!r} must be {' and '.join(b for b in bounds if b)}, "
                         f"got {value!r}")


def _check_start(key: str, value: Any, previous: int | None) -> int:
    whole = isinstance(value, int) or (isinstance(value, float) and value.is_integer())
    if not whole or isinstance(value, bool) or value < 0:
        raise InputError(f"config key {key!r} must be an integer >= 0, got {value!r}")
    value = int(value)
    if previous is not None and value <= previous:
        raise InputError(f"config key {key!r} must be greater than the previous start "
                         f"({previous}), got {value}")
    return value


def _check_lr(phases: list[Any]) -> None:
    if not phases:
        raise InputError("config key 'optim.lr' is empty: give at least one phase, e.g. "
                         "[{start: 0, type: constant, lr: 2.0e-4}]")
    previous = None
    for i, ph in enumerate(phases):
        where = f"optim.lr.{i}"
        if not isinstance(ph, dict):
            raise InputError(f"config key {where!r} must be a mapping, got {ph!r}")
        previous = _check_start(f"{where}.start", ph.get("start", 0), previous)
        allowed = _PHASE_KEYS.get(ph.get("type"), set())
        unknown = sorted(str(k) for k in ph if k not in allowed)
        if allowed and unknown:
            raise InputError(f"config key '{where}.{unknown[0]}' is not a setting of a "
                             f"{ph['type']} phase (it takes {', '.join(sorted(allowed))})")
        if ph.get("type") == "constant":
            if "lr" not in ph:
                raise InputError(f"config key '{where}.lr' is missing (a constant phase)")
            _check_range(f"{where}.lr", ph["lr"], 0.0, None, True)
        elif ph.get("type") == "onecycle":
            if "max_lr" not in ph:
                raise InputError(f"config key '{where}.max_lr' is missing (a onecycle phase)")
            for name, (lo, hi, incl) in _ONECYCLE.items():
                if name in ph:
                    _check_range(f"{where}.{name}", ph[name], lo, hi, incl)
            if ph.get("pct_start", 0.05) >= 1.0:
                raise InputError(f"config key '{where}.pct_start' must be < 1, "
                                 f"got {ph['pct_start']!r}")


def _check_stages(stages: list[Any]) -> None:
    previous = None
    for i, st in enumerate(stages):
        if isinstance(st, dict):
            previous = _check_start(f"data.stages.{i}.start", st.get("start", 0), previous)
