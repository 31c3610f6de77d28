"""One module per `semarflow` subcommand (add_arguments, run; the one-line help of each is
in `semarflow_ros.cli.COMMANDS`), plus the argument types and option groups they share."""

from __future__ import annotations

import argparse
from pathlib import Path

from semarflow_core.engines import DEVICE_HELP, ENGINES, PRECISIONS, check_device
from semarflow_core.errors import InputError
from semarflow_core.labels import LABEL_FORMATS
from semarflow_core.refine import REFINERS


def size_arg(text: str) -> tuple[int, int]:
    """argparse type for an image size 'HxW' (e.g. '256x832') -> (height, width)."""
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected HxW such as 256x832, got {text!r}") from None
    if h <= 0 or w <= 0:
        raise argparse.ArgumentTypeError(f"size must be positive, got {text!r}")
    from semarflow_core.image_io import MAX_IMAGE_PIXELS, MAX_IMAGE_SIDE

    if h > MAX_IMAGE_SIDE or w > MAX_IMAGE_SIDE or h * w > MAX_IMAGE_PIXELS:
        raise argparse.ArgumentTypeError(
            f"size {text!r} is larger than the image limit ({MAX_IMAGE_SIDE} px a side, "
            f"{MAX_IMAGE_PIXELS // 1_000_000} megapixels)")
    return h, w


# the node's bounds (node_params: input_height <= 2048, input_width <= 4096)
MAX_NETWORK_HEIGHT, MAX_NETWORK_WIDTH = 2048, 4096


def network_size_arg(text: str) -> tuple[int, int]:
    """argparse type for a network input size: 'HxW' with multiples of 64, at most
    2048 x 4096 (the node's bounds; memory grows with the area)."""
    h, w = size_arg(text)
    if h % 64 or w % 64:
        raise argparse.ArgumentTypeError(f"size must be multiples of 64, got {text!r}")
    if h > MAX_NETWORK_HEIGHT or w > MAX_NETWORK_WIDTH:
        raise argparse.ArgumentTypeError(
            f"network size {text!r} is larger than {MAX_NETWORK_HEIGHT}x{MAX_NETWORK_WIDTH} "
            "(height x width)")
    return h, w


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if value != value or value in (float("inf"), float("-inf")):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def seconds_arg(text: str) -> float:
    """argparse type for a time in seconds: a finite number >= 0 (no nan, no inf)."""
    value = _number(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0 seconds, got {text!r}")
    return value


def positive_seconds_arg(text: str) -> float:
    """argparse type for a duration in seconds that must be > 0 and finite."""
    value = _number(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0 seconds, got {text!r}")
    return value


def nonneg_float_arg(text: str) -> float:
    """argparse type for a finite number >= 0."""
    value = _number(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return value


def fraction_arg(text: str) -> float:
    """argparse type for a fraction in [0, 1]."""
    value = _number(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in [0, 1], got {text!r}")
    return value


def positive_float_arg(text: str) -> float:
    """argparse type for a finite number > 0 (a rate or a factor)."""
    value = _number(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


def device_arg(text: str) -> str:
    """argparse type for a device: auto, cpu, cuda or cuda:N (`engines.check_device`)."""
    try:
        return check_device(text)
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_model_arguments(parser: argparse.ArgumentParser, *, size_flag: str | None = "--size",
                        size_default: tuple[int, int] | None = None,
                        size_help: str | None = None) -> None:
    """The model options every command that runs `FlowEstimator` takes, in one place:
    --checkpoint, --device, --precision, --engine, --refine and the network size (`size_flag`,
    multiples of 64; None leaves it out). Option lists come from `semarflow_core.engines`."""
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help="model checkpoint (default: the bundled semarflow_core/weights "
                             "model)")
    parser.add_argument("--device", type=device_arg, default="auto", metavar="DEVICE",
                        help=f"{DEVICE_HELP} (default auto: cuda when available)")
    parser.add_argument("--precision", default="auto", choices=PRECISIONS,
                        help="auto (default): bf16 on CPUs with AMX / AVX512-BF16, else fp32; "
                             "fp16 on CUDA")
    parser.add_argument("--engine", default="auto", choices=ENGINES,
                        help="auto (default): openvino on the CPU, torch on CUDA; the graph "
                             "engines export the model once and cache it")
    parser.add_argument("--refine", default="none", choices=REFINERS,
                        help="none (default); variational: OpenCV's variational refinement "
                             "of the flow at the image resolution; dis: OpenCV DIS started "
                             "from the network's flow, each correction bounded, then the "
                             "variational pass (the most precise; 0.1-0.25 s more per pair "
                             "on one CPU thread)")
    if size_flag is not None:
        parser.add_argument(size_flag, type=network_size_arg, default=size_default,
                            metavar="HxW",
                            help=size_help or "network input size, multiples of 64 (default: "
                            "the model's recommended size; 256x832 unless its metadata says "
                            "otherwise)")


def add_label_format_argument(parser: argparse.ArgumentParser, flag: str = "--semantic-format",
                              help: str = "label ids of the semantic maps: Cityscapes "
                              "trainIds (0-18) or labelIds (0-33); 255 = ignore") -> None:
    """The label-format option (`semarflow_core.labels.LABEL_FORMATS`), default trainid."""
    parser.add_argument(flag, choices=LABEL_FORMATS, default="trainid", help=help)
