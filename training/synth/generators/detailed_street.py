"""Generator 2 (``semarflow-synth-2``): generator 1's street with what real driving frames
show and generator 1 lacks (street_details.py: thin structures, articulated people and
two-wheelers, camera roll and bounce, low-sun and overcast light), textures at every scale
(fine_textures.py) and coloured light with aerial haze (lighting.COLOURED_LIGHT).
Its output is pinned byte for byte (tests/test_synth_camera_contrast.py)."""

from __future__ import annotations

from .. import fine_textures, layout, street_details
from ..lighting import COLOURED_LIGHT
from ..scene import Scene
from .interface import Generator


def build_scene(seed: int) -> Scene:
    """Generator 1's street of `seed`, then generator 2's additions from their own stream."""
    return street_details.enrich(layout.street_scene(seed), int(seed))


GENERATOR = Generator(
    number=2, name="semarflow-synth-2", build_scene=build_scene,
    materials=fine_textures.MATERIALS, ground=fine_textures.ground, sky=fine_textures.sky,
    lighting=COLOURED_LIGHT)
