"""What a training config resolves to before the trainer starts: model configuration,
device, mixed precision and the training stream's augmentation."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import torch

from semarflow_core.errors import InputError
from semarflow_core.model import ModelConfig
from training.config import section_kwargs
from training.pair_augment import FramePhotometrics
from training.small_motion_pairs import SmallMotion
from training.train_stream import StreamAugment


def model_config(cfg: dict[str, Any]) -> ModelConfig:
    """ModelConfig of a training config's ``model`` section (preset + explicit fields)."""
    m = cfg["model"]
    base = ModelConfig.from_name(m.get("variant", "final")).to_dict()
    for key in ("sem_enc_layers", "learned_upsampler", "half_res_refiner"):
        if m.get(key) is not None:
            base[key] = m[key]
    return ModelConfig.from_dict(base)


def load_init_weights(model: torch.nn.Module, mcfg: ModelConfig, ckpt: Any, path: Any) -> None:
    """Load ``model.init``'s weights into `model` (built for `mcfg`).

    The checkpoint must be of the same variant, or of the same variant without the
    half-resolution refiner: the refiner then keeps its zero-initialised output layer,
    so the new model starts out computing exactly the checkpoint's flow (a fine-tune of
    the new part, docs/method.md "Half-resolution refinement")."""
    if ckpt.config == mcfg:
        model.load_state_dict(ckpt.state_dict)
        return
    if mcfg.half_res_refiner and ckpt.config == replace(mcfg, half_res_refiner=False):
        missing, unexpected = model.load_state_dict(ckpt.state_dict, strict=False)
        if unexpected or any(not k.startswith("half_res_refiner.") for k in missing):
            raise InputError(f"{path}: model.init does not match {mcfg} outside the refiner")
        return
    raise InputError(f"{path}: model.init is a {ckpt.config} checkpoint, the config "
                     f"trains {mcfg}")


def freeze_all_but(model: torch.nn.Module, train_only: list[str]) -> None:
    """``model.train_only``: train only the named top-level modules (e.g.
    ``[half_res_refiner]``), the rest keeps its weights; an empty list trains everything."""
    if not train_only:
        return
    names = {name for name, _ in model.named_children()}
    unknown = sorted(set(train_only) - names)
    if unknown:
        raise InputError(f"model.train_only: no module {unknown} in this model "
                         f"(it has {sorted(names)})")
    for name, param in model.named_parameters():
        param.requires_grad_(name.split(".", 1)[0] in train_only)


def resolve_amp(amp: str, device: torch.device) -> str:
    """``run.amp: auto`` -> bf16 on CPUs with native bf16 (AMX / AVX512-BF16), else none."""
    if amp != "auto":
        return amp
    from semarflow_core.cpu_features import cpu_has_fast_bf16

    return "bf16" if device.type == "cpu" and cpu_has_fast_bf16() else "none"


def stream_augment(data: dict[str, Any], flow_gt: bool) -> StreamAugment:
    """The training stream's load-time augmentation from the config's ``data`` section."""
    return StreamAugment(
        hflip=bool(data["hflip"]), swap=bool(data["swap"]),
        crop=tuple(int(v) for v in data["crop"]) if data["crop"] else None,
        scale=(float(data["scale"][0]), float(data["scale"][1])),
        blank_semantics=float(data["blank_semantics"]),
        photometric=FramePhotometrics(**section_kwargs(data["photometric"], FramePhotometrics)),
        small_motion=SmallMotion(**section_kwargs(data["small_motion"], SmallMotion)),
        flow_gt=flow_gt)


def resolve_device(name: str) -> torch.device:
    """``run.device`` (auto, cpu, cuda, cuda:N) as a torch device; the estimator's rules."""
    from semarflow_core.estimator import resolve_device as resolve_name

    try:
        return torch.device(resolve_name(str(name)))
    except InputError as exc:
        raise InputError(f"run.device: {exc}") from None
