"""Generator 1 (``semarflow-synth-1``): a street of boxes and ellipsoids (layout.py,
shapes.py) with band-limited procedural textures (textures.py) under white light
(lighting.WHITE_LIGHT). synth-val is rendered with it, so its output is pinned byte for
byte (tests/test_synth_detailed_street.py)."""

from __future__ import annotations

from .. import layout, textures
from ..lighting import WHITE_LIGHT
from .interface import Generator

GENERATOR = Generator(
    number=1, name="semarflow-synth-1", build_scene=layout.street_scene,
    materials=textures.MATERIALS, ground=textures.ground, sky=textures.sky,
    lighting=WHITE_LIGHT)
