"""Generator 3 (``semarflow-synth-3``): generator 2's scenes with the texture contrast and
tonal range of real camera frames (camera_detail.py: a per-primitive detail layer, textures
filtered at half the pixel footprint, a per-scene tone curve). It changes appearance only:
a seed's geometry, flow, occlusion and label maps are generator 2's. Its output is pinned
byte for byte (tests/test_synth_camera_contrast.py)."""

from __future__ import annotations

import dataclasses

from .. import camera_detail, fine_textures
from ..lighting import COLOURED_LIGHT
from ..scene import Scene
from . import detailed_street
from .interface import Generator


def build_scene(seed: int) -> Scene:
    """Generator 2's scene of `seed` with its camera tone curve (a stream of its own)."""
    contrast, gamma = camera_detail.draw_tone(int(seed))
    return dataclasses.replace(detailed_street.build_scene(seed), tone_contrast=contrast,
                               tone_gamma=gamma)


GENERATOR = Generator(
    number=3, name="semarflow-synth-3", build_scene=build_scene,
    materials=camera_detail.MATERIALS, ground=camera_detail.ground, sky=fine_textures.sky,
    lighting=COLOURED_LIGHT, foot_scale=camera_detail.FOOT_SCALE)
