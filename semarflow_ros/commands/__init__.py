"""One module per `semarflow` subcommand (HELP, add_arguments, run), plus shared argument types."""

from __future__ import annotations

import argparse


def size_arg(text: str) -> tuple[int, int]:
    """argparse type for an image size 'HxW' (e.g. '256x832') -> (height, width)."""
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected HxW such as 256x832, got {text!r}") from None
    if h <= 0 or w <= 0:
        raise argparse.ArgumentTypeError(f"size must be positive, got {text!r}")
    return h, w


def network_size_arg(text: str) -> tuple[int, int]:
    """argparse type for a network input size: 'HxW' with multiples of 64."""
    h, w = size_arg(text)
    if h % 64 or w % 64:
        raise argparse.ArgumentTypeError(f"size must be multiples of 64, got {text!r}")
    return h, w
