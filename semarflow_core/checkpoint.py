"""Checkpoints: our file format, safe loading, and conversion of the released checkpoints.

Our format is one `torch.save` file holding a plain dict::

    {"format": "semarflow-checkpoint", "version": 1, "config": ModelConfig.to_dict(),
     "state_dict": {name: tensor}, "metadata": {JSON-like: data, iterations, metrics, ...}}

Files are always read with `torch.load(weights_only=True)`: a pickle that asks to build
arbitrary objects (and so could run code) is rejected before anything executes.
"""

from __future__ import annotations

import json
import pickle
import warnings
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from semarflow_core.errors import CheckpointError, InputError
from semarflow_core.fileutil import atomic_write
from semarflow_core.model import ModelConfig, SemARFlow, build_model

FORMAT = "semarflow-checkpoint"
VERSION = 1


@dataclass
class Checkpoint:
    """A loaded checkpoint: model config, state dict (CPU tensors) and metadata."""

    config: ModelConfig
    state_dict: dict[str, torch.Tensor]
    metadata: dict[str, Any] = field(default_factory=dict)

    def build_model(self) -> SemARFlow:
        """A `SemARFlow` with these weights (strict load), in eval mode."""
        model = build_model(self.config)
        model.load_state_dict(self.state_dict, strict=True)
        return model.eval()


def _json_safe(obj: Any) -> Any:
    """Coerce numpy scalars / paths so metadata survives JSON and weights_only loading."""
    if hasattr(obj, "item") and callable(obj.item):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise InputError(f"checkpoint metadata must be JSON-like; cannot store {type(obj).__name__}")


def save_checkpoint(path: str | Path, config: ModelConfig, state_dict: dict[str, torch.Tensor],
                    metadata: dict[str, Any] | None = None) -> Path:
    """Write a checkpoint atomically; tensors are stored detached on the CPU."""
    check_state_dict(config, state_dict)
    meta = json.loads(json.dumps(metadata or {}, default=_json_safe))
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "config": config.to_dict(),
        "state_dict": {k: v.detach().cpu().contiguous() for k, v in state_dict.items()},
        "metadata": meta,
    }
    path = Path(path)
    with atomic_write(path) as tmp:
        torch.save(payload, tmp)
    return path


def safe_torch_load(path: str | Path) -> Any:
    """torch.load(weights_only=True) with every failure turned into a CheckpointError."""
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"checkpoint not found: {path}")
    if not path.is_file():
        raise CheckpointError(f"checkpoint is not a file: {path}")
    try:
        with warnings.catch_warnings():  # e.g. "pickle protocol 4": we report failures ourselves
            warnings.simplefilter("ignore", UserWarning)
            return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        if "GLOBAL" in str(exc):
            raise CheckpointError(
                f"{path}: refusing to load: the file asks to create objects other than "
                f"tensors and plain data (nothing was executed)") from None
        raise CheckpointError(f"{path}: not a PyTorch checkpoint (unreadable or unsupported "
                              "pickle content; nothing was executed)") from None
    except (EOFError, RuntimeError, zipfile.BadZipFile, ValueError, OSError, KeyError,
            AttributeError, TypeError, IndexError) as exc:
        raise CheckpointError(f"{path}: {describe_unreadable(path, exc)}") from None


def describe_unreadable(path: Path, exc: BaseException) -> str:
    """Why torch.load failed, in words: an empty file, a file that is neither a zip
    archive nor a pickle (text, an image), or a truncated one - never a bare `(101)`."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as fh:
            head = fh.read(4)
    except OSError as os_exc:
        return f"cannot read ({os_exc.strerror or os_exc})"
    if size == 0:
        return "empty file (0 bytes): not a PyTorch checkpoint"
    if not head.startswith((b"PK\x03\x04", b"\x80")):
        return (f"not a PyTorch checkpoint (neither a zip archive nor a pickle; {size} bytes "
                f"starting with {head!r})")
    text = " ".join(str(exc).split())
    detail = text if text and not text.isdigit() and len(text) < 200 else type(exc).__name__
    return f"truncated or not a PyTorch checkpoint ({size} bytes; {detail})"


def check_state_dict(config: ModelConfig, state_dict: dict[str, torch.Tensor]) -> None:
    """Raise CheckpointError naming every missing, unexpected or mis-shaped tensor."""
    if not isinstance(state_dict, dict):
        raise CheckpointError(f"state_dict must be a dict, got {type(state_dict).__name__}")
    want = {k: tuple(v.shape) for k, v in build_model(config).state_dict().items()}
    problems = describe_mismatch(want, state_dict)
    if problems:
        raise CheckpointError(f"weights do not match the {config.name} model: {problems}")


def describe_mismatch(want: dict[str, tuple[int, ...]], state_dict: dict[str, Any]) -> str:
    """'' when names and shapes agree, else a short listing of the differences by name."""
    parts = []
    missing = sorted(set(want) - set(state_dict))
    unexpected = sorted(set(state_dict) - set(want))
    wrong = sorted(
        f"{k} {tuple(getattr(state_dict[k], 'shape', ()))} != {want[k]}"
        for k in set(want) & set(state_dict)
        if not isinstance(state_dict[k], torch.Tensor) or tuple(state_dict[k].shape) != want[k]
    )
    for label, names in (("missing", missing), ("unexpected", unexpected), ("shape", wrong)):
        if names:
            more = f", ... ({len(names)} in all)" if len(names) > 8 else ""
            shown = ", ".join(names[:8]) + more
            parts.append(f"{label}: {shown}")
    return "; ".join(parts)


def check_finite(state_dict: dict[str, torch.Tensor], path: Path) -> None:
    """Refuse weights that are NaN or infinite (the model would output NaN flow)."""
    bad = [k for k, v in state_dict.items()
           if v.is_floating_point() and not bool(torch.isfinite(v).all())]
    if bad:
        more = f", ... ({len(bad)} tensors in all)" if len(bad) > 3 else ""
        raise CheckpointError(f"{path}: non-finite weights (NaN or Inf) in "
                              f"{', '.join(bad[:3])}{more}; refusing to use this checkpoint")


def load_checkpoint(path: str | Path) -> Checkpoint:
    """Load and validate one of our checkpoints (see module docstring)."""
    return checkpoint_from_payload(safe_torch_load(path), Path(path))


def checkpoint_from_payload(obj: Any, path: Path) -> Checkpoint:
    """Validate what `safe_torch_load(path)` returned as one of our checkpoints."""
    if not isinstance(obj, dict) or obj.get("format") != FORMAT:
        if isinstance(obj, dict) and "state_dict" in obj:
            raise CheckpointError(
                f"{path}: this looks like a released SemARFlow checkpoint; convert it first "
                f"with `semarflow import-official {path} OUT.pt`")
        raise CheckpointError(f"{path}: not a semarflow checkpoint")
    if obj.get("version") != VERSION:
        raise CheckpointError(f"{path}: unsupported checkpoint version {obj.get('version')!r}")
    try:
        config = ModelConfig.from_dict(obj.get("config"))
    except InputError as exc:
        raise CheckpointError(f"{path}: bad model config: {exc}") from None
    state_dict = obj.get("state_dict")
    try:
        check_state_dict(config, state_dict)
    except CheckpointError as exc:
        raise CheckpointError(f"{path}: {exc}") from None
    check_finite(state_dict, path)
    metadata = obj.get("metadata") or {}
    if not isinstance(metadata, dict):
        raise CheckpointError(f"{path}: metadata must be a dict")
    return Checkpoint(config, state_dict, metadata)


# ---------------------------------------------------------------- released checkpoints
def detect_variant(state_dict: dict[str, Any]) -> ModelConfig:
    """Model config implied by the tensor names of a released state dict."""
    k = 0
    while f"feature_pyramid_extractor.sem_convs.{k}.0.0.weight" in state_dict:
        k += 1
    learned = any(name.startswith("output_flow_upsampler.") for name in state_dict)
    try:
        return ModelConfig(sem_enc_layers=k, learned_upsampler=learned)
    except InputError as exc:
        raise CheckpointError(f"cannot tell the network variant from the tensors: {exc}") from None


def convert_official(path: str | Path) -> Checkpoint:
    """Read a released `model_ckpt.pth.tar` (a dict with 'state_dict') into a Checkpoint."""
    path = Path(path)
    obj = safe_torch_load(path)
    if isinstance(obj, dict) and obj.get("format") == FORMAT:
        raise CheckpointError(f"{path}: already a semarflow checkpoint (nothing to convert)")
    sd = obj.get("state_dict", obj) if isinstance(obj, dict) else None
    if not isinstance(sd, dict) or not sd or not all(isinstance(k, str) for k in sd):
        raise CheckpointError(f"{path}: no 'state_dict' of named tensors in this file")
    sd = {k.removeprefix("module."): v for k, v in sd.items()}
    config = detect_variant(sd)
    try:
        check_state_dict(config, sd)
    except CheckpointError as exc:
        raise CheckpointError(f"{path}: {exc}") from None
    check_finite(sd, path)
    meta: dict[str, Any] = {"source": "official", "source_file": path.name,
                            "variant": config.name}
    for key in ("epoch", "iter", "best_error"):
        value = obj.get(key) if isinstance(obj, dict) else None
        if isinstance(value, torch.Tensor) and value.numel() == 1:
            value = value.item()
        if isinstance(value, int | float):
            meta[key] = value
    return Checkpoint(config, {k: v.float() for k, v in sd.items()}, meta)
