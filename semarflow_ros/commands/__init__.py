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
