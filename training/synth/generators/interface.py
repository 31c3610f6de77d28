"""The one interface every generator version implements (`Generator`): how a seed becomes
a scene, and how that scene's surfaces, sky and light look. The renderer asks the scene's
generator for these (render.py) instead of testing version numbers."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from ..lighting import WhiteLight
from ..scene import GroundLayout, Scene
from ..textures import Surf

Material = Callable[[Surf], np.ndarray]  # samples of one material -> albedo (N x 3)
GroundMaterial = Callable[[Surf, GroundLayout], tuple[np.ndarray, np.ndarray]]
SkyModel = Callable[[np.ndarray, np.ndarray, np.ndarray, Scene], np.ndarray]


@dataclass(frozen=True)
class Generator:
    """One version of the scene generator.

    `number` is what configs and `render_pair(generator=...)` select it by; `name`
    (``semarflow-synth-N``) labels its cache directories and meta.json, so a changed
    generator never reuses another's pairs. `build_scene(seed)` draws the scene; the
    materials (per material code), ground (road and terrain with their trainIds), sky
    and light model shade it; `foot_scale` is the texture filter width in pixel
    footprints (smaller = sharper textures)."""

    number: int
    name: str
    build_scene: Callable[[int], Scene]
    materials: Mapping[int, Material]
    ground: GroundMaterial
    sky: SkyModel
    lighting: WhiteLight
    foot_scale: float = 1.0

    def scene(self, seed: int) -> Scene:
        """The scene of `seed`, stamped with this generator's number (`Scene.version`,
        which selects the generator that renders it)."""
        return dataclasses.replace(self.build_scene(seed), version=self.number)
