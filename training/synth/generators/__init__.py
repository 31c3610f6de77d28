"""The scene generators, registered by number in this one place.

Each version is one small module saying what it is made of (interface.py's `Generator`):
1 `plain_street`, 2 `detailed_street` (1's streets with more realism), 3
`camera_contrast` (2's scenes with real-camera texture contrast and tone). A new version
is a new module here and one more entry in `BY_NUMBER`; the existing ones never change,
since training caches and synth-val are keyed by their names (docs/synthetic_scenes.md).
"""

from __future__ import annotations

import numpy as np

from semarflow_core.errors import InputError

from ..scene import Scene
from . import camera_contrast, detailed_street, plain_street
from .interface import Generator

BY_NUMBER: dict[int, Generator] = {g.number: g for g in (
    plain_street.GENERATOR, detailed_street.GENERATOR, camera_contrast.GENERATOR)}


def _choices() -> str:
    nums = [str(n) for n in BY_NUMBER]
    return f"{', '.join(nums[:-1])} or {nums[-1]}"


def get(number: int) -> Generator:
    """The generator registered as `number`; InputError for anything else."""
    if isinstance(number, bool) or number not in tuple(BY_NUMBER):
        raise InputError(f"generator must be {_choices()}, got {number!r}")
    return BY_NUMBER[number]


def generate_scene(seed: int, generator: int = 1) -> Scene:
    """The street scene of `seed` (a non-negative integer; deterministic) as `generator`
    builds it."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"scene seed must be a non-negative integer, got {seed!r}")
    return get(generator).scene(seed)


__all__ = ["BY_NUMBER", "Generator", "generate_scene", "get"]
