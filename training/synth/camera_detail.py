"""What generator 3 adds: generator 2's streets and materials, with the texture contrast
and tonal range of real camera frames.

Generator 2's frames are flatter than real driving frames at the scale a flow network
matches at: at 256 x 832 a quarter of their pixels have a gradient under 4 grey levels
against a tenth of real KITTI frames', with a third of the real frames' median gradient
and 0.6x their local contrast (docs/history.md, "Why the real pairs stall"). Generator 3
changes appearance only, never geometry, so a seed's flow, occlusion and label maps are
those of generator 2:

- every material gets a multiplicative many-octave detail layer (0.5 .. 64 cycles/m),
  its strength drawn per primitive between a quarter of the material's maximum and all
  of it, so one frame holds both faintly and strongly textured surfaces (domain
  randomisation, not one look);
  the ground gets its own layer, strength drawn per scene;
- textures are filtered with half the pixel footprint (`FOOT_SCALE`): detail reaches a
  period of two pixels, as the sharpening of a real camera and the estimator's bilinear
  downscale of a real frame leave it, instead of fading out at four;
- a camera tone curve per scene (`draw_tone`, applied by `tone.tone`): a contrast power
  around mid-grey, then a display gamma, both drawn per scene, for the real frames' wider
  brightness spread.

Same rules as textures.py: footprint band-limiting, integer hashing, float32 arithmetic.
"""

from __future__ import annotations

import numpy as np

from . import fine_textures
from . import scene as sc
from .textures import F32, Surf, cell_random, fbm2

FOOT_SCALE = 0.5  # texture filter width in pixel footprints (generators 1 and 2: 1.0)
DETAIL_FREQ = 0.5  # coarsest octave of the detail layer, cycles per metre
DETAIL_OCTAVES = 8  # 0.5 .. 64 cycles/m: the pixel footprint at 5-60 m
DETAIL_GAIN = 0.85  # amplitude ratio per octave (1/f-like, a slow fall)
DEFAULT_DETAIL = 3.0  # maximum detail strength of a material
# painted car bodies and cabins are smoother than walls and leaves: half the strength
MATERIAL_DETAIL = {sc.M_CAR_BODY: 1.5, sc.M_CAR_CABIN: 1.5}
GROUND_DETAIL = (1.0, 2.0)  # per-scene range of the ground's detail strength
TONE_CONTRAST = (1.1, 1.5)  # per-scene range of the contrast power
TONE_GAMMA = (1.1, 1.5)  # per-scene range of the display gamma


def _with_detail(base, strength: float):
    def material(s: Surf) -> np.ndarray:
        alb = base(s)
        zero = np.zeros(s.a.shape, np.int32)
        amp = F32(strength) * (F32(0.25) + F32(0.75) * cell_random(zero, zero, s.seed + 97))
        d = fbm2(s.a, s.b, s.seed + 101, s.foot, DETAIL_FREQ, DETAIL_OCTAVES, DETAIL_GAIN)
        return np.clip(alb * (F32(1.0) + amp * d)[:, None], 0.0, 1.5)
    material.__name__ = base.__name__
    material.__doc__ = f"{base.__name__} of generator 2 with generator 3's detail layer."
    return material


MATERIALS = {m: _with_detail(f, MATERIAL_DETAIL.get(m, DEFAULT_DETAIL))
             for m, f in fine_textures.MATERIALS.items()}


def ground(s: Surf, g: sc.GroundLayout) -> tuple[np.ndarray, np.ndarray]:
    """Generator 2's road and terrain with the detail layer at the scene's strength."""
    alb, ids = fine_textures.ground(s, g)
    d = fbm2(s.wx, s.wy, g.tex_seed + 103, s.foot, DETAIL_FREQ, DETAIL_OCTAVES, DETAIL_GAIN)
    lo, hi = GROUND_DETAIL
    r = float(cell_random(np.zeros(1, np.int32), np.zeros(1, np.int32), g.tex_seed + 107)[0])
    amp = F32(lo + (hi - lo) * r)
    return np.clip(alb * (F32(1.0) + amp * d)[:, None], 0.0, 1.5), ids



def draw_tone(seed: int) -> tuple[float, float]:
    """The (contrast, gamma) of the scene of `seed`, from a stream of its own (the
    street, objects and light of generator 2 stay exactly as they are)."""
    rng = np.random.Generator(np.random.PCG64([int(seed), 0x70E3]))
    return float(rng.uniform(*TONE_CONTRAST)), float(rng.uniform(*TONE_GAMMA))
