"""The flow node's parameters: names, defaults, ranges, descriptions and validation.

Pure Python (no rclpy), so `flow_node --help`, the YAML check and the tests can read the
table without starting ROS. The node turns each `ParamSpec` into a ROS parameter with a
descriptor (range, read-only flag, description) and validates values with `check`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from semarflow_core.boundaries import BoundarySettings
from semarflow_core.engines import DEVICE_HELP, ENGINES, PRECISIONS, check_device
from semarflow_core.errors import InputError
from semarflow_core.labels import LABEL_FORMATS, resolve_classes
from semarflow_core.refine import REFINERS
from semarflow_core.sync import DEFAULT_MAX_FRAME_GAP_S, DEFAULT_SYNC_TOLERANCE_S

SEMANTIC_FORMATS = LABEL_FORMATS
RELIABILITIES = ("best_effort", "reliable")
TRANSPORTS = ("raw", "compressed")  # image_transport names (docs/node.md)
SEMANTIC_SOURCES = ("topic", "none")  # none: camera only, blank label maps (docs/node.md)
SEMANTIC_FALLBACKS = ("wait", "blank")  # what a stopped semantic stream does to the flow


@dataclass(frozen=True)
class ParamSpec:
    """One node parameter. `lo`/`hi`(/`step`) give the descriptor range of numbers."""

    name: str
    default: Any
    description: str
    lo: float | None = None
    hi: float | None = None
    step: int = 0
    choices: tuple[str, ...] = ()
    read_only: bool = False  # needs a restart (model, QoS)


PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("checkpoint", "", "Model checkpoint (.pt); empty = the bundled model",
              read_only=True),
    ParamSpec("device", "auto", "Torch device: auto, cpu, cuda, cuda:N", read_only=True),
    ParamSpec("precision", "auto",
              "Inference precision: auto (bf16 on CPUs with AMX / AVX512-BF16, else fp32; "
              "fp16 on CUDA), fp32, bf16, fp16 (CUDA)", choices=PRECISIONS, read_only=True),
    ParamSpec("engine", "auto",
              "Inference engine: auto (openvino on the CPU, torch on CUDA), torch, openvino "
              "or onnxruntime (CPU fp32); graph engines export once and cache",
              choices=ENGINES, read_only=True),
    ParamSpec("refine", "none",
              "Flow refinement at the image resolution: none; variational (OpenCV's "
              "variational refinement); dis (OpenCV DIS started from the network's flow, "
              "corrections bounded, then variational: the most precise flow, 0.1-0.25 s "
              "more per pair on one CPU thread)", choices=REFINERS, read_only=True),
    ParamSpec("input_height", 0,
              "Network input height in px (multiple of 64); 0 = the model's recommended size",
              lo=0, hi=2048, step=64, read_only=True),
    ParamSpec("input_width", 0,
              "Network input width in px (multiple of 64); 0 = the model's recommended size",
              lo=0, hi=4096, step=64, read_only=True),
    ParamSpec("semantic_format", "trainid",
              "Label ids on `semantic`: Cityscapes trainid (0-18) or labelid (0-33); 255 = ignore",
              choices=SEMANTIC_FORMATS),
    ParamSpec("semantic_source", "topic",
              "Label maps of a model with semantic input: topic (subscribe `semantic`) or "
              "none (camera only: the model gets all-ignore maps, motion_boundary is "
              "ungated, flow is less precise; docs/node.md)",
              choices=SEMANTIC_SOURCES, read_only=True),
    ParamSpec("semantic_timeout", 1.0,
              "Seconds without a label map while images arrive before the semantic stream "
              "counts as stopped (/diagnostics WARN, throttled warning)", lo=0.05, hi=3600.0),
    ParamSpec("semantic_fallback", "wait",
              "When the semantic stream stopped: wait (no flow until maps come back) or "
              "blank (go on with all-ignore maps and ungated boundaries until they do)",
              choices=SEMANTIC_FALLBACKS),
    ParamSpec("sync_tolerance", DEFAULT_SYNC_TOLERANCE_S,
              "Max stamp difference (s) between an image and its semantic map",
              lo=0.0, hi=1.0),
    ParamSpec("max_frame_gap", DEFAULT_MAX_FRAME_GAP_S,
              "Max time (s) between the two frames of a pair; a larger gap resets the pair",
              lo=0.001, hi=3600.0),
    ParamSpec("queue_size", 10, "Subscription depth and synchronizer buffer per topic",
              lo=1, hi=1000, step=1, read_only=True),
    ParamSpec("qos_reliability", "best_effort",
              "Subscription reliability: best_effort (sensor data QoS) or reliable",
              choices=RELIABILITIES, read_only=True),
    ParamSpec("image_transport", "raw",
              "Camera input: raw (sensor_msgs/Image on `image`) or compressed "
              "(sensor_msgs/CompressedImage, JPEG or PNG, on `image/compressed`)",
              choices=TRANSPORTS, read_only=True),
    ParamSpec("semantic_transport", "raw",
              "Label maps: raw (sensor_msgs/Image on `semantic`) or compressed "
              "(PNG only, lossless, on `semantic/compressed`)",
              choices=TRANSPORTS, read_only=True),
    ParamSpec("publish_color", True, "Publish `flow_color` (rgb8 colour-wheel rendering)"),
    ParamSpec("publish_occlusion", False,
              "Publish `occlusion` (costs a backward flow pass per frame)"),
    ParamSpec("boundary_threshold", 1.0,
              "Motion boundary: min local flow difference (px) over a 3x3 window",
              lo=0.0, hi=1000.0),
    ParamSpec("boundary_relative", 0.05,
              "Motion boundary: min local flow difference relative to the flow magnitude",
              lo=0.0, hi=100.0),
    ParamSpec("boundary_semantic_radius", 3,
              "Motion boundary: max distance (px) to a semantic edge of `boundary_classes`",
              lo=0, hi=1000, step=1),
    ParamSpec("boundary_classes", ["persons", "vehicles", "two_wheelers", "poles"],
              "Classes gating motion boundaries: trainId names, ids, or groups "
              "(vehicles, persons, two_wheelers, poles, dynamic, sky)"),
)

SPECS: dict[str, ParamSpec] = {p.name: p for p in PARAMS}
DEFAULTS: dict[str, Any] = {p.name: p.default for p in PARAMS}


def check(name: str, value: Any) -> str | None:
    """None if `value` is valid for parameter `name`, else a one-line reason."""
    spec = SPECS.get(name)
    if spec is None:
        return f"unknown parameter {name!r}"
    default = spec.default
    if isinstance(default, bool):
        if not isinstance(value, bool):
            return f"{name} must be a bool, got {value!r}"
        return None
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            return f"{name} must be an integer, got {value!r}"
    elif isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"{name} must be a number, got {value!r}"
        if not math.isfinite(value):
            return f"{name} must be finite, got {value!r}"
    elif isinstance(default, str) and not isinstance(value, str):
        return f"{name} must be a string, got {value!r}"
    if spec.lo is not None and not spec.lo <= value <= spec.hi:
        return f"{name} must be in [{spec.lo}, {spec.hi}], got {value!r}"
    if spec.step > 1 and (value - spec.lo) % spec.step:
        return f"{name} must be a multiple of {spec.step}, got {value!r}"
    if spec.choices and value not in spec.choices:
        return f"{name} must be one of {', '.join(spec.choices)}; got {value!r}"
    if name == "device":
        try:
            check_device(value)
        except InputError:
            return f"device must be {DEVICE_HELP}; got {value!r}"
    if name == "boundary_classes":
        if isinstance(value, str) or not all(isinstance(v, str) for v in value):
            return f"boundary_classes must be a list of strings, got {value!r}"
        if not value:
            return "boundary_classes must name at least one class, got []"
        try:
            resolve_classes(list(value))
        except InputError as exc:
            return f"boundary_classes: {exc}"
    return None


def check_all(values: dict[str, Any]) -> list[str]:
    """Every problem of a full parameter set (empty list = valid)."""
    problems = [r for name, v in values.items() if (r := check(name, v)) is not None]
    h, w = values.get("input_height"), values.get("input_width")
    if isinstance(h, int) and isinstance(w, int) and (h == 0) != (w == 0):
        problems.append(f"input_height and input_width must both be 0 (the model's size) "
                        f"or both set, got {h}x{w}")
    return problems


def network_size(values: dict[str, Any]) -> tuple[int, int] | None:
    """(height, width) of a validated parameter set; None = the model's recommended size."""
    h, w = int(values["input_height"]), int(values["input_width"])
    return None if h == 0 and w == 0 else (h, w)


def boundary_settings(values: dict[str, Any]) -> BoundarySettings:
    """The motion-boundary settings of a (validated) parameter set."""
    return BoundarySettings(
        threshold=float(values["boundary_threshold"]),
        relative=float(values["boundary_relative"]),
        semantic_radius=int(values["boundary_semantic_radius"]),
        classes=resolve_classes(list(values["boundary_classes"])),
    )


def help_text() -> str:
    """The parameter table printed by `flow_node --help`."""
    lines = []
    for p in PARAMS:
        extra = []
        if p.choices:
            extra.append("|".join(p.choices))
        elif p.lo is not None:
            extra.append(f"{p.lo:g}..{p.hi:g}" + (f" step {p.step}" if p.step > 1 else ""))
        if p.read_only:
            extra.append("read-only")
        default = repr(p.default) if not isinstance(p.default, list) else str(p.default)
        lines.append(f"  {p.name:<26} {p.description}")
        lines.append(f"  {'':<26} default {default}" + (f"; {', '.join(extra)}" if extra else ""))
    return "\n".join(lines)
