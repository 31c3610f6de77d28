"""Generator 2 materials: texture at every scale, with natural-image (1/f-like) statistics.

Each generator-1 material (textures.py) is kept as the base pattern and gets what real
surfaces show and the base lacks: many-octave fractal noise whose finest octave reaches
the pixel footprint at every distance (amplitude falling slowly with frequency, gain
0.6-0.75 per octave), so no surface is flat at any scale; asphalt with cracks, repaired
patches, tyre tracks and worn markings; facades with floor ledges, doors, blinds and dirt
streaks; leaves with dark gaps; bark; weathered metal; a sky with a sun glow and
overcast skies. The same rules hold as in textures.py: footprint band-limiting, integer
hashing and + * / floor sqrt only (bit-identical across machines).
"""

from __future__ import annotations

import itertools

import numpy as np

from . import scene as sc
from . import textures as t1
from .textures import F32, Surf, _fade, _grey, _tint, band, cell_random, fbm2, fbm3, mix, pulse


def detail(s: Surf, freq: float, octaves: int, gain: float = 0.7, k: int = 61,
           sa: float = 1.0, sb: float = 1.0) -> np.ndarray:
    """Fine fractal noise on the face coordinates (a * sa, b * sb), around 0."""
    return fbm2(s.a * F32(sa), s.b * F32(sb), s.seed + k, s.foot, freq, octaves, gain)


def _times(alb: np.ndarray, k: np.ndarray) -> np.ndarray:
    return np.clip(alb * (F32(1.0) + k)[:, None], 0.0, 1.5)


def _road(s: Surf, g: sc.GroundLayout, ri: np.ndarray) -> np.ndarray:
    x, y, fx, fy = s.wx[ri], s.wy[ri], s.fa[ri], s.fb[ri]
    f = np.maximum(fx, fy)
    seed = g.tex_seed
    tone = fbm2(x, y, seed, f, 0.06, 5, 0.6)  # 0.06 .. 1 cycles/m
    grain = fbm2(x, y, seed + 7, f, 4.0, 4, 0.75)  # 4 .. 32 cycles/m
    shade = F32(1.0) + F32(0.45) * tone + F32(0.45) * grain
    # repaired patches: some 4 m x 6 m cells hold a darker or lighter rectangle
    ia, ib = np.floor(x / F32(4.0)), np.floor(y / F32(6.0))
    r = cell_random(ia, ib, seed + 31)
    inside = (band(x - ia * F32(4.0), 0.6, 3.4, fx) * band(y - ib * F32(6.0), 0.8, 5.0, fy)
              * (r < F32(0.15)))
    shade = shade * (F32(1.0) + inside * (r * F32(2.6) - F32(0.2)))
    # cracks: thin lines along the zero set of a noise field, clustered by a second one
    n = fbm2(x, y, seed + 41, f, 0.35, 3, 0.55)
    width = F32(0.006)
    wn = np.maximum(width, F32(0.08) * f)
    crack = np.clip(F32(1.0) - np.abs(n) / wn, 0.0, 1.0) * (width / wn)
    crack = crack * np.clip(fbm2(x, y, seed + 43, f, 0.05, 2) * F32(6.0) + F32(0.5), 0.0, 1.0)
    shade = shade * (F32(1.0) - F32(0.55) * crack)
    # tyre tracks: slightly darker, smoother bands 0.85 m either side of each lane centre
    bounds = sorted({g.road_left, g.road_right, *g.lane_lines})
    track = np.zeros(x.shape, F32)
    for lo, hi in itertools.pairwise(bounds):
        if hi - lo < 2.5:
            continue
        c = (lo + hi) / 2
        for off in (-0.85, 0.85):
            track = np.maximum(track, band(x, c + off - 0.3, c + off + 0.3, fx))
    shade = shade * (F32(1.0) - F32(0.1) * track)
    asphalt = np.asarray(g.asphalt, F32)[None] * shade[:, None]
    paint = t1.ground_paint(x, y, fx, fy, g)
    wear = np.clip(F32(0.6) + F32(2.2) * fbm2(x, y, seed + 53, f, 1.2, 3, 0.65), 0.0, 1.0)
    paint = paint * wear * (F32(0.85) + F32(0.4) * grain)
    return mix(asphalt, _grey(np.full(x.shape, 0.78, F32)), paint)


def ground(s: Surf, g: sc.GroundLayout) -> tuple[np.ndarray, np.ndarray]:
    """Road or terrain (grass, dry patches and soil with fine blades); albedo, trainIds."""
    road = t1.is_road(s.wx, s.wy, g)
    alb = np.empty((road.size, 3), F32)
    ri, ti = np.flatnonzero(road), np.flatnonzero(~road)
    if ri.size:
        alb[ri] = _road(s, g, ri)
    if ti.size:
        x, y, f = s.wx[ti], s.wy[ti], s.foot[ti]
        seed = g.tex_seed
        t = fbm2(x, y, seed + 21, f, 0.15, 5, 0.6)
        blades = fbm2(x, y, seed + 29, f, 6.0, 4, 0.8)
        grass = np.asarray(g.terrain, F32)[None] * (F32(1.0) + F32(0.6) * t + F32(0.9) * blades
                                                     )[:, None]
        dry = np.array([[0.52, 0.48, 0.30]], F32) * (F32(1.0) + F32(0.6) * blades)[:, None]
        soil = np.array([[0.36, 0.30, 0.22]], F32) * (F32(1.0) + F32(0.5) * blades)[:, None]
        a = mix(grass, dry, np.clip(F32(0.5) + F32(4.0) * t, 0.0, 1.0) * F32(0.6))
        alb[ti] = mix(a, soil, np.clip(F32(-1.0) + F32(6.0) * t, 0.0, 1.0))
    return np.clip(alb, 0.0, 1.5), np.where(road, 0, 9).astype(np.uint8)


def sidewalk(s: Surf) -> np.ndarray:
    alb = t1.sidewalk(s)
    stain = np.clip(fbm2(s.a, s.b, s.seed + 71, s.foot, 0.3, 3) * F32(5.0), -0.3, 0.5)
    return _times(alb, F32(0.3) * detail(s, 3.0, 4, 0.75) - F32(0.25) * stain)


def building(s: Surf) -> np.ndarray:
    """Generator-1 facade plus floor ledges, doors, blinds and lit windows, dirt streaks and
    fine plaster/brick grain."""
    alb = t1.building(s)
    vi = np.flatnonzero(s.face < 4)
    if vi.size:
        a, b, fa, fb = s.a[vi], s.b[vi], s.fa[vi], s.fb[vi]
        sx, fh, ww = s.params[vi, 0], s.params[vi, 1], s.params[vi, 2]
        seeds = s.seed.take(vi)
        top = s.half[vi, 2] * 2
        out = alb[vi]
        upper = band(b, fh, top - 0.5, fb)
        # blinds: the top part of each window (random per window) is a blind or curtain
        col = np.floor((a - sx * (1 - ww) / 2) / sx)
        row = np.floor((b - fh * 0.25) / fh)
        r = cell_random(col, row, seeds + 5)
        frac = b - (row * fh + fh * 0.25)
        blind = (band(frac, fh * 0.55 * (F32(1.0) - r), fh * 0.55, fb)
                 * pulse(a, sx, sx * ww - 0.16, fa, offset=sx * (1 - ww) / 2 + 0.08) * upper)
        blind_col = np.where((r < F32(0.5))[:, None], np.array([[0.85, 0.83, 0.78]], F32),
                             np.array([[0.45, 0.30, 0.22]], F32))
        out = mix(out, blind_col * np.ones_like(out), blind * F32(0.9)
                  * _fade(np.maximum(fa, fb), 1.0 / 0.4))
        # floor ledges
        ledge = pulse(b, fh, 0.12, fb, offset=fh - 0.1) * upper
        out = mix(out, _grey(np.full(vi.shape, 0.82, F32)), ledge * F32(0.6))
        # doors on the ground floor between the shop windows
        door = band(b, 0.0, np.minimum(fh * 0.75, F32(2.3)), fb) * pulse(
            a, sx * 2, 1.1, fa, offset=sx * 1.75 - 0.55)
        out = mix(out, np.array([[0.30, 0.20, 0.12]], F32) * np.ones_like(out), door)
        # dirt streaks running down from ledges and fine grain everywhere
        streak = fbm2(a * F32(5.0), b * F32(0.35), seeds + 11, np.maximum(fa * 5, fb * 0.35),
                      0.8, 1)
        grain = fbm2(a, b, seeds + 13, np.maximum(fa, fb), 5.0, 2, 0.72)
        alb[vi] = _times(out, F32(0.35) * streak + F32(0.3) * grain)
    return alb


def wall(s: Surf) -> np.ndarray:
    alb = t1.wall(s)
    moss = np.clip((F32(0.35) - s.b) * F32(3.0), 0.0, 1.0) * np.clip(
        F32(0.5) + F32(3.0) * fbm2(s.a, s.b, s.seed + 17, s.foot, 1.5, 3), 0.0, 1.0)
    alb = mix(alb, np.array([[0.22, 0.26, 0.14]], F32) * np.ones_like(alb), moss * F32(0.6))
    return _times(alb, F32(0.35) * detail(s, 3.0, 4, 0.75))


def fence(s: Surf) -> np.ndarray:
    return _times(t1.fence(s), F32(0.35) * detail(s, 4.0, 3, 0.75))


def metal(s: Surf) -> np.ndarray:
    """Poles, posts and rails: paint with scratches, rust spots and stickers."""
    alb = t1.metal(s)
    scratch = fbm2(s.a * F32(3.0), s.b * F32(0.5), s.seed + 19, s.foot, 4.0, 3, 0.75)
    rust = np.clip(fbm2(s.a, s.b, s.seed + 23, s.foot, 1.0, 3) * F32(5.0) - F32(0.6), 0.0, 1.0)
    alb = mix(alb, np.array([[0.42, 0.25, 0.13]], F32) * np.ones_like(alb), rust * F32(0.7))
    return _times(alb, F32(0.4) * scratch)


def sign(s: Surf) -> np.ndarray:
    """Generator-1 sign plus a symbol bar on its face, and grime."""
    alb = t1.sign(s)
    front = s.face <= 1
    bar = band(s.b, s.half[:, 2] * 0.85, s.half[:, 2] * 1.15, s.fb) * band(
        s.a, s.half[:, 1] * 0.45, s.half[:, 1] * 1.55, s.fa)
    alb = mix(alb, s.color2 * F32(0.3), np.where(front, bar, 0.0).astype(F32) * F32(0.8))
    return _times(alb, F32(0.2) * detail(s, 6.0, 3, 0.75))


def traffic_light(s: Surf) -> np.ndarray:
    return _times(t1.traffic_light(s), F32(0.3) * detail(s, 8.0, 2))


def foliage(s: Surf) -> np.ndarray:
    """Leaves at three scales with dark gaps between clusters (high local contrast)."""
    f = s.foot
    n1 = fbm3(s.lx, s.ly, s.lz, s.seed, f, 1.2, 3)
    n2 = fbm3(s.lx, s.ly, s.lz, s.seed + 11, f, 6.0, 3, 0.75)
    leaves = np.clip(F32(0.5) + F32(3.0) * n2, 0.0, 1.0)
    lit = _tint(s.color, F32(0.6) * n1 + F32(0.5) * n2)
    col = mix(_tint(s.color2, F32(0.5) * n1), lit, leaves)
    yellow = np.clip(F32(3.0) * n1 - F32(0.4), 0.0, 1.0)
    return mix(col, col * np.array([[1.35, 1.2, 0.55]], F32), yellow)


def trunk(s: Surf) -> np.ndarray:
    bark = fbm2(s.a * F32(8.0), s.b * F32(0.6), s.seed, s.foot, 1.0, 5, 0.7)
    return _times(s.color, F32(0.8) * bark)


def _detailed(base, freq: float, octaves: int, amp: float):
    def material(s: Surf) -> np.ndarray:
        return _times(base(s), F32(amp) * detail(s, freq, octaves, 0.7))
    material.__name__ = base.__name__
    material.__doc__ = f"{base.__name__} of generator 1 with fine fractal detail."
    return material


def cloth(s: Surf) -> np.ndarray:
    """Clothes: colour per part, folds, and for some a striped or checked pattern."""
    alb = t1.cloth(s)
    folds = fbm3(s.lx, s.ly, s.lz, s.seed + 5, s.foot, 8.0, 3, 0.7)
    r = cell_random(np.zeros(s.a.shape, np.int32), np.zeros(s.a.shape, np.int32), s.seed + 9)
    stripes = pulse(s.lz, 0.08, 0.04, s.fb) * (r < F32(0.3))
    alb = mix(alb, alb * F32(0.45), stripes)
    return _times(alb, F32(0.5) * folds)


MATERIALS = {
    **t1.MATERIALS,
    sc.M_SIDEWALK: sidewalk, sc.M_BUILDING: building, sc.M_WALL: wall, sc.M_FENCE: fence,
    sc.M_POLE: metal, sc.M_SIGN: sign, sc.M_TLIGHT: traffic_light, sc.M_FOLIAGE: foliage,
    sc.M_TRUNK: trunk, sc.M_CAR_BODY: _detailed(t1.car_body, 3.0, 3, 0.12),
    sc.M_CAR_CABIN: _detailed(t1.car_cabin, 3.0, 3, 0.12),
    sc.M_TRUCK: _detailed(t1.truck, 2.0, 4, 0.25), sc.M_BUS: _detailed(t1.bus, 2.0, 4, 0.2),
    sc.M_CLOTH: cloth, sc.M_SKIN: _detailed(t1.skin, 8.0, 2, 0.15),
    sc.M_BIKE: _detailed(t1.bike, 6.0, 2, 0.3),
}


def sky(dx: np.ndarray, dy: np.ndarray, dz: np.ndarray, scene: sc.Scene) -> np.ndarray:
    """Generator-1 sky (gradient and clouds in the scene's colours) with a glow around the
    sun and, in overcast scenes, a low-contrast cloud deck."""
    base = t1.sky(dx, dy, dz, scene)
    inv = F32(1.0) / np.sqrt(dx * dx + dy * dy + dz * dz)
    sx, sy, sz = (F32(c) for c in scene.sun)
    cs = np.maximum((dx * sx + dy * sy + dz * sz) * inv, 0.0)
    for _ in range(4):  # cos^16 without pow
        cs = cs * cs
    glow = cs * F32(0.6 * (1.0 - min(1.0, scene.cloudiness)))
    sun_col = np.asarray(scene.sun_color, F32)[None]
    out = base + sun_col * glow[:, None]
    if scene.cloudiness > 0.85:
        hor = np.asarray(scene.sky_horizon, F32)[None]
        out = mix(out, hor * np.ones_like(out), np.full(dx.shape, 0.5, F32))
    return out
