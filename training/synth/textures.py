"""Procedural, band-limited textures: hashed value noise, box-filtered pulse trains, and
the materials of the street scene built from them.

Every pattern is evaluated with the sample's footprint (the size of the pixel on the
surface, per texture axis, from ray differentials): pulse trains are integrated exactly
over that footprint and noise octaves finer than it fade out. That is the anti-aliasing
for the interior of surfaces; object edges are supersampled by the renderer. Only
integer hashing and +, *, /, floor, sqrt are used (no sin/exp on arrays), so results are
bit-identical across machines.
"""

from __future__ import annotations

import numpy as np

from . import scene as sc

F32 = np.float32
MIN_FOOT = 1e-3


# value-noise lattice: a fixed table of random values (257 x 257 with a wrapped border so
# that the four corners of a cell are base, base + 1, base + 257, base + 258)
_N = 256
_TABLE = np.random.Generator(np.random.PCG64(20230917)).random((_N, _N), dtype=np.float32)
_TABLE = np.concatenate([_TABLE, _TABLE[:1]], 0)
_TABLE = np.concatenate([_TABLE, _TABLE[:, :1]], 1).ravel()
_STRIDE = _N + 1


def _offsets(seed) -> tuple[np.ndarray, np.ndarray]:
    """Per-seed lattice offsets (decorrelate textures of different objects/octaves)."""
    s = np.asarray(seed, np.int64)
    return (((s * 0x9E3779B1) >> 11) & 255).astype(np.int32), (
        ((s * 0x85EBCA77) >> 13) & 255).astype(np.int32)


class Seeds:
    """Lattice offsets of many samples at once (one texture seed per sample), computed
    once per material call; `seeds + k` derives the offsets of sub-texture k."""

    def __init__(self, seed: np.ndarray) -> None:
        self.ox, self.oy = _offsets(seed)

    def take(self, idx: np.ndarray) -> Seeds:
        out = Seeds.__new__(Seeds)
        out.ox, out.oy = self.ox[idx], self.oy[idx]
        return out

    def __add__(self, k: int) -> Seeds:
        out = Seeds.__new__(Seeds)
        kx, ky = _offsets(k)
        out.ox, out.oy = self.ox + kx, self.oy + ky
        return out


def _base(ix: np.ndarray, iy: np.ndarray, seed) -> np.ndarray:
    ox, oy = (seed.ox, seed.oy) if isinstance(seed, Seeds) else _offsets(seed)
    return ((ix + ox) & 255) + ((iy + oy) & 255) * _STRIDE


def cell_random(ix: np.ndarray, iy: np.ndarray, seed) -> np.ndarray:
    """One random value in [0, 1) per integer cell (ix, iy) (period 256 cells)."""
    ix, iy = ix.astype(np.int32), iy.astype(np.int32)
    return _TABLE[_base(ix * 7 + (iy >> 8) * 13, iy, seed)]


def noise2(x: np.ndarray, y: np.ndarray, seed: np.ndarray | int) -> np.ndarray:
    """2-D value noise in [0, 1) with smoothstep interpolation (period 256 lattice cells)."""
    fx, fy = np.floor(x), np.floor(y)
    tx, ty = (x - fx).astype(F32), (y - fy).astype(F32)
    b = _base(fx.astype(np.int32), fy.astype(np.int32), seed)
    tx = tx * tx * (F32(3.0) - F32(2.0) * tx)
    ty = ty * ty * (F32(3.0) - F32(2.0) * ty)
    v00, v10 = _TABLE[b], _TABLE[b + 1]
    v01, v11 = _TABLE[b + _STRIDE], _TABLE[b + _STRIDE + 1]
    a = v00 + tx * (v10 - v00)
    c = v01 + tx * (v11 - v01)
    return a + ty * (c - a)


def noise3(x: np.ndarray, y: np.ndarray, z: np.ndarray, seed: np.ndarray | int) -> np.ndarray:
    """3-D value noise in [0, 1): 2-D lattice slices shifted per integer z, blended in z."""
    fz = np.floor(z)
    tz = (z - fz).astype(F32)
    tz = tz * tz * (F32(3.0) - F32(2.0) * tz)
    iz = fz.astype(np.int32)
    n0 = noise2(x + (iz * 37 & 255), y + (iz * 91 & 255), seed)
    n1 = noise2(x + ((iz + 1) * 37 & 255), y + ((iz + 1) * 91 & 255), seed)
    return n0 + tz * (n1 - n0)


def _fade(foot: np.ndarray, freq: float) -> np.ndarray:
    """Octave weight: 1 while the footprint is < 1/4 of the feature size, 0 above 1/2."""
    return np.clip(F32(2.0) - F32(4.0 * freq) * foot, 0.0, 1.0)


def _take(seed, idx: np.ndarray):
    return seed.take(idx) if isinstance(seed, Seeds) else seed


def _octaves(coords: tuple[np.ndarray, ...], seed, foot: np.ndarray, freq: float,
             octaves: int, gain: float, noise) -> np.ndarray:
    """Sum of faded octaves; an octave is evaluated only on the samples it reaches."""
    total = np.zeros(coords[0].shape, F32)
    amp, norm = 1.0, 0.0
    for o in range(octaves):
        w = _fade(foot, freq)
        live = np.flatnonzero(w > 0)
        f = F32(freq)
        if live.size == w.size:
            total += F32(amp) * w * (noise(*(c * f for c in coords), seed + 101 * o) - F32(0.5))
        elif live.size:
            n = noise(*(c[live] * f for c in coords), _take(seed, live) + 101 * o)
            total[live] += F32(amp) * w[live] * (n - F32(0.5))
        norm += amp
        amp *= gain
        freq *= 2.0
    return total / F32(norm)


def fbm2(x: np.ndarray, y: np.ndarray, seed, foot: np.ndarray, freq: float,
         octaves: int = 4, gain: float = 0.5) -> np.ndarray:
    """Band-limited fractal value noise around 0 (roughly in [-0.5, 0.5])."""
    return _octaves((x, y), seed, foot, freq, octaves, gain, noise2)


def fbm3(x, y, z, seed, foot, freq: float, octaves: int = 3, gain: float = 0.5) -> np.ndarray:
    """3-D version of fbm2 (for curved surfaces such as tree crowns)."""
    return _octaves((x, y, z), seed, foot, freq, octaves, gain, noise3)


def pulse(x: np.ndarray, period, width, foot: np.ndarray, offset=0.0) -> np.ndarray:
    """Box-filtered pulse train: fraction of [x - foot/2, x + foot/2] where
    (x - offset) mod period < width. Exact integral of the pattern over the footprint."""
    period = F32(period) if np.isscalar(period) else period.astype(F32)
    width = F32(width) if np.isscalar(width) else width.astype(F32)
    xr = (x - offset).astype(F32)
    xr = xr - np.floor(xr / period) * period  # in [0, period): keeps float32 precise
    f = np.maximum(foot, F32(MIN_FOOT))

    def integral(s):
        n = np.floor(s / period)
        return n * width + np.minimum(s - n * period, width)

    return (integral(xr + f * F32(0.5)) - integral(xr - f * F32(0.5))) / f


def band(x: np.ndarray, lo, hi, foot: np.ndarray) -> np.ndarray:
    """Box-filtered indicator of lo <= x < hi (a single pulse)."""
    f = np.maximum(foot, F32(MIN_FOOT))
    a = np.clip((x + f * F32(0.5) - lo), 0, None) - np.clip((x - f * F32(0.5) - lo), 0, None)
    b = np.clip((x + f * F32(0.5) - hi), 0, None) - np.clip((x - f * F32(0.5) - hi), 0, None)
    return np.clip((a - b) / f, 0.0, 1.0)


def disc(dx: np.ndarray, dy: np.ndarray, r, foot: np.ndarray) -> np.ndarray:
    """Soft (footprint-wide edge) indicator of a disc of radius r around (0, 0)."""
    d = np.sqrt(dx * dx + dy * dy)
    f = np.maximum(foot, F32(MIN_FOOT))
    return np.clip((r - d) / f + F32(0.5), 0.0, 1.0)


def mix(c0: np.ndarray, c1: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Blend colours (n x 3) by weights (n,)."""
    return c0 + (c1 - c0) * w[:, None]


class Surf:
    """Samples on surfaces of one material, gathered lazily on first use: texture
    coordinates (a, b) in metres on the hit face with footprints (fa, fb), local hit point
    (lx, ly, lz), face code, half extents (half, n x 3), world hit point (wx, wy), and the
    primitive's color, color2, params and seed (`Seeds`)."""

    _SAMPLE = ("a", "b", "fa", "fb", "lx", "ly", "lz", "face", "wx", "wy")

    def __init__(self, sel: np.ndarray, pid: np.ndarray, samples: dict[str, np.ndarray],
                 table: sc.PrimTable) -> None:
        self._sel, self._pid, self._samples, self._table = sel, pid, samples, table

    def __getattr__(self, name: str):
        if name.startswith("_"):
            raise AttributeError(name)
        if name in self._SAMPLE:
            value = self._samples[name][self._sel]
        elif name == "half":
            value = np.stack([self._samples[h][self._sel] for h in ("hx", "hy", "hz")], 1)
        elif name in ("color", "color2", "params"):
            value = getattr(self._table, name)[self._pid]
        elif name == "seed":
            value = Seeds(self._table.tex_seed[self._pid])
        elif name == "foot":
            value = np.maximum(self.fa, self.fb)
        else:
            raise AttributeError(name)
        self.__dict__[name] = value
        return value


def _grey(v) -> np.ndarray:
    v = np.asarray(v, F32)
    return np.stack([v, v, v], -1)


def _tint(color: np.ndarray, k: np.ndarray) -> np.ndarray:
    return color * (F32(1.0) + k)[:, None]


def is_road(x: np.ndarray, y: np.ndarray, g: sc.GroundLayout) -> np.ndarray:
    """Whether ground-plane points (world x, y) are road (else terrain)."""
    road = (x >= g.road_left) & (x <= g.road_right)
    if g.has_crossing:
        road |= (y >= g.cross_y0) & (y <= g.cross_y1)
    return road


def ground_paint(x: np.ndarray, y: np.ndarray, fx: np.ndarray, fy: np.ndarray,
                 g: sc.GroundLayout) -> np.ndarray:
    """Coverage (0..1) of the road markings at road points (x, y) with footprints (fx, fy):
    lane lines (dashed or solid), edge lines, the zebra crossing."""
    paint = np.zeros(x.shape, F32)
    for xl, dashed in zip(g.lane_lines, g.dashed, strict=True):
        line = band(x, xl - 0.075, xl + 0.075, fx)
        if dashed:
            line = line * pulse(y, 9.0, 3.0, fy)
        paint = np.maximum(paint, line)
    for xe in (g.road_left + 0.25, g.road_right - 0.25):
        paint = np.maximum(paint, band(x, xe - 0.08, xe + 0.08, fx))
    if g.has_crossing:
        paint = paint * (F32(1.0) - band(y, g.cross_y0, g.cross_y1, fy))
        if g.zebra:
            z = band(y, g.cross_y0 - 4.0, g.cross_y0 - 1.0, fy) * pulse(x, 1.0, 0.5, fx)
            paint = np.maximum(paint, z * band(x, g.road_left, g.road_right, fx))
    return paint


def ground(s: Surf, g: sc.GroundLayout) -> tuple[np.ndarray, np.ndarray]:
    """Road (asphalt, lane markings, zebra) or terrain; returns albedo and trainIds."""
    road = is_road(s.wx, s.wy, g)
    alb = np.empty((road.size, 3), F32)
    ri, ti = np.flatnonzero(road), np.flatnonzero(~road)
    seed = g.tex_seed
    if ri.size:
        x, y, fx, fy = s.wx[ri], s.wy[ri], s.fa[ri], s.fb[ri]
        f = np.maximum(fx, fy)
        n1 = fbm2(x, y, seed, f, 0.15, 3)
        grain = fbm2(x, y, seed + 7, f, 6.0, 2)
        patch = np.clip((fbm2(x, y, seed + 13, f, 0.08, 1) + F32(0.05)) * F32(8.0), 0.0, 1.0)
        shade = F32(1.0) + F32(0.35) * n1 + F32(0.25) * grain - F32(0.15) * patch
        paint = ground_paint(x, y, fx, fy, g) * (F32(0.9) + F32(0.3) * grain)
        asphalt = np.asarray(g.asphalt, F32)[None] * shade[:, None]
        alb[ri] = mix(asphalt, _grey(np.full(x.shape, 0.82, F32)), paint)
    if ti.size:
        x, y, f = s.wx[ti], s.wy[ti], s.foot[ti]
        t1 = fbm2(x, y, seed + 21, f, 0.3, 3)
        t2 = fbm2(x, y, seed + 29, f, 4.0, 2)
        terrain = np.asarray(g.terrain, F32)[None] * (F32(1.0) + F32(0.8) * t1
                                                       + F32(0.6) * t2)[:, None]
        dirt = np.clip(F32(0.5) + F32(3.0) * t1, 0.0, 1.0)
        soil = np.array([[0.38, 0.32, 0.22]], F32) * np.ones_like(terrain)
        alb[ti] = mix(terrain, soil, dirt * F32(0.5))
    return alb, np.where(road, 0, 9).astype(np.uint8)


def sidewalk(s: Surf) -> np.ndarray:
    top = s.face == 4
    tile = np.maximum(s.params[:, 0], F32(0.2))
    ia = np.floor(s.a / tile).astype(np.int64)
    ib = np.floor(s.b / tile).astype(np.int64)
    var = (cell_random(ia, ib, s.seed) - F32(0.5)) * _fade(s.foot, 1.0 / 0.3)
    joints = np.maximum(F32(1.0) - pulse(s.a, tile, tile - 0.02, s.fa),
                        F32(1.0) - pulse(s.b, tile, tile - 0.02, s.fb))
    n = fbm2(s.a, s.b, s.seed, s.foot, 2.0, 3)
    paving = _tint(s.color, F32(0.25) * var + F32(0.3) * n - F32(0.35) * joints)
    kerb = _tint(s.color2, F32(0.3) * fbm2(s.a, s.b, s.seed + 5, s.foot, 5.0, 2))
    return np.where(top[:, None], paving, kerb)


def building(s: Surf) -> np.ndarray:
    """Facade: plaster or brick, a window grid with frames above the ground floor, shop
    windows below; dark roof."""
    wall_n = fbm2(s.a, s.b, s.seed, s.foot, 0.7, 3)
    alb = _tint(s.color, F32(0.3) * wall_n)
    bi = np.flatnonzero(s.params[:, 3] > 0.5)
    if bi.size:
        a, b, fa, fb = s.a[bi], s.b[bi], s.fa[bi], s.fb[bi]
        row = np.floor(b / F32(0.075)).astype(np.int32)
        shift = (row & 1).astype(F32) * F32(0.125)
        mortar = np.maximum(F32(1.0) - pulse(b, 0.075, 0.065, fb),
                            F32(1.0) - pulse(a + shift, 0.25, 0.235, fa))
        mortar = mortar * _fade(fb, 1.0 / 0.3)
        col = np.floor((a + shift) / F32(0.25))
        tone = (cell_random(col, row, s.seed.take(bi)) - F32(0.5)) * _fade(
            np.maximum(fa, fb), 1 / 0.5)
        bcol = _tint(s.color[bi], F32(0.35) * tone)
        alb[bi] = mix(bcol, _grey(np.full(bi.shape, 0.7, F32)), mortar * F32(0.8))
    vi = np.flatnonzero(s.face < 4)
    if vi.size:
        a, b, fa, fb = s.a[vi], s.b[vi], s.fa[vi], s.fb[vi]
        sx, fh, ww = s.params[vi, 0], s.params[vi, 1], s.params[vi, 2]
        wh = fh * F32(0.55)
        upper = band(b, fh, s.half[vi, 2] * 2 - 0.5, fb)
        frame = (pulse(a, sx, sx * ww, fa, offset=sx * (1 - ww) / 2)
                 * pulse(b, fh, wh, fb, offset=fh * 0.25) * upper)
        glass = (pulse(a, sx, sx * ww - 0.16, fa, offset=sx * (1 - ww) / 2 + 0.08)
                 * pulse(b, fh, wh - 0.16, fb, offset=fh * 0.25 + 0.08) * upper)
        # ground floor: shop windows / doors
        shop = band(b, 0.4, fh * 0.8, fb) * pulse(a, sx * 2, sx * 1.4, fa, offset=sx * 0.3)
        glass = np.maximum(glass, shop * F32(0.9))
        out = mix(alb[vi], _grey(np.full(vi.shape, 0.75, F32)), frame)
        gi = np.flatnonzero(glass > 0)
        if gi.size:
            ga, gb, gs = a[gi], b[gi], s.seed.take(vi[gi])
            foot = np.maximum(fa[gi], fb[gi])
            refl = (cell_random(np.floor(ga / sx[gi]), np.floor(gb / fh[gi]), gs + 3)
                    - F32(0.5)) * _fade(foot * (F32(1.0) / sx[gi]), 1.0)
            glass_col = _tint(s.color2[vi[gi]], F32(0.8) * refl + F32(0.15) * fbm2(
                ga, gb, gs + 9, foot, 1.5, 2))
            out[gi] = mix(out[gi], glass_col, glass[gi])
        alb[vi] = out
    return np.where((s.face == 4)[:, None], _grey(np.full(s.a.shape, 0.25, F32)), alb)


def wall(s: Surf) -> np.ndarray:
    n = fbm2(s.a, s.b, s.seed, s.foot, 1.0, 4)
    panel = F32(1.0) - pulse(s.a, np.maximum(s.params[:, 0], F32(0.5)), np.maximum(
        s.params[:, 0], F32(0.5)) - 0.03, s.fa)
    stain = np.clip(F32(0.6) - s.b, 0.0, 0.6) * F32(0.4)
    return _tint(s.color, F32(0.35) * n - F32(0.3) * panel - stain)


def fence(s: Surf) -> np.ndarray:
    period = np.maximum(s.params[:, 0], F32(0.08))
    slat = pulse(s.a, period, period * 0.6, s.fa)
    rail = np.maximum(band(s.b, 0.15, 0.25, s.fb), band(s.b, s.half[:, 2] * 2 - 0.25,
                                                        s.half[:, 2] * 2 - 0.15, s.fb))
    n = fbm2(s.a * F32(0.3), s.b * F32(3.0), s.seed, s.foot, 1.0, 3)
    body = mix(_tint(s.color2, F32(0.2) * n), _tint(s.color, F32(0.3) * n),
               np.maximum(slat, rail))
    return body


def metal(s: Surf) -> np.ndarray:
    n = fbm2(s.a * F32(4.0), s.b, s.seed, s.foot, 0.8, 3)
    return _tint(s.color, F32(0.25) * n)


def sign(s: Surf) -> np.ndarray:
    front = s.face <= 1
    border = F32(1.0) - band(s.a, 0.06, s.half[:, 1] * 2 - 0.06, s.fa) * band(
        s.b, 0.06, s.half[:, 2] * 2 - 0.06, s.fb)
    inner = disc(s.a - s.half[:, 1], s.b - s.half[:, 2], np.minimum(s.half[:, 1], s.half[:, 2])
                 * 0.45, s.foot)
    face_col = mix(s.color, _grey(np.full(s.a.shape, 0.9, F32)), border)
    face_col = mix(face_col, s.color2, inner)
    back = _grey(np.full(s.a.shape, 0.45, F32))
    return np.where(front[:, None], face_col, back)


def traffic_light(s: Surf) -> np.ndarray:
    body = _grey(np.full(s.a.shape, 0.08, F32)) * (F32(1.0) + F32(0.2) * fbm2(
        s.a, s.b, s.seed, s.foot, 3.0, 2))[:, None]
    front = s.face <= 1
    cols = np.array([[0.25, 0.03, 0.02], [0.25, 0.18, 0.02], [0.03, 0.22, 0.08]], F32)
    lit = np.array([[1.0, 0.15, 0.1], [1.0, 0.75, 0.1], [0.2, 1.0, 0.45]], F32)
    state = s.params[:, 0].astype(np.int64)
    h = s.half[:, 2] * 2
    out = body
    for k in range(3):
        centre = h * F32((5 - 2 * k) / 6.0)
        d = disc(s.a - s.half[:, 1], s.b - centre, np.minimum(s.half[:, 1] * 0.7, h / 7),
                 s.foot)
        col = np.where((state == k)[:, None], lit[k][None], cols[k][None])
        out = mix(out, col * np.ones_like(out), np.where(front, d, 0.0).astype(F32))
    return out


def foliage(s: Surf) -> np.ndarray:
    f = s.foot
    n1 = fbm3(s.lx, s.ly, s.lz, s.seed, f, 1.5, 2)
    n2 = fbm3(s.lx, s.ly, s.lz, s.seed + 11, f, 8.0, 2)
    leaves = np.clip(F32(0.5) + F32(2.5) * n2, 0.0, 1.0)
    col = mix(_tint(s.color2, F32(0.4) * n1), _tint(s.color, F32(0.5) * n1), leaves)
    return col


def trunk(s: Surf) -> np.ndarray:
    n = fbm2(s.a * F32(6.0), s.b * F32(0.7), s.seed, s.foot, 1.0, 3)
    return _tint(s.color, F32(0.5) * n)


def car_body(s: Surf) -> np.ndarray:
    n = fbm2(s.a, s.b, s.seed, s.foot, 2.0, 1)
    alb = _tint(s.color, F32(0.08) * n)
    side = (s.face == 2) | (s.face == 3)
    hx = s.half[:, 0]
    wheel_r = F32(0.32)
    dz = s.b + s.params[:, 0] - wheel_r  # params[0]: box bottom height above the ground
    wheels = np.maximum(disc(s.a - (hx * 2 - 0.75), dz, wheel_r, s.foot),
                        disc(s.a - 0.75, dz, wheel_r, s.foot))
    hub = np.maximum(disc(s.a - (hx * 2 - 0.75), dz, 0.14, s.foot),
                     disc(s.a - 0.75, dz, 0.14, s.foot))
    tyre = mix(_grey(np.full(s.a.shape, 0.05, F32)), _grey(np.full(s.a.shape, 0.45, F32)), hub)
    alb = mix(alb, tyre, np.where(side, wheels, 0.0).astype(F32))
    # lights: front (+x face) white-yellow, rear (-x face) red; plate in the middle
    hy = s.half[:, 1]
    lamp_b = band(s.b, s.half[:, 2] * 2 - 0.3, s.half[:, 2] * 2 - 0.12, s.fb)
    lamps = np.maximum(band(s.a, 0.1, 0.45, s.fa), band(s.a, hy * 2 - 0.45, hy * 2 - 0.1, s.fa)
                       ) * lamp_b
    plate = band(s.a, hy - 0.26, hy + 0.26, s.fa) * band(s.b, 0.2, 0.32, s.fb)
    front, rear = s.face == 0, s.face == 1
    lamp_col = np.where(front[:, None], np.array([[0.95, 0.92, 0.75]], F32),
                        np.array([[0.7, 0.05, 0.04]], F32))
    alb = mix(alb, lamp_col * np.ones_like(alb), np.where(front | rear, lamps, 0.0).astype(F32))
    alb = mix(alb, _grey(np.full(s.a.shape, 0.9, F32)), np.where(front | rear, plate, 0.0)
              .astype(F32))
    return alb


def car_cabin(s: Surf) -> np.ndarray:
    base = _tint(s.color, F32(0.08) * fbm2(s.a, s.b, s.seed, s.foot, 2.0, 1))
    glass = _tint(s.color2, F32(0.6) * fbm2(s.a, s.b, s.seed + 4, s.foot, 0.6, 2))
    side = (s.face == 2) | (s.face == 3)
    length = s.half[:, 0] * 2
    win = band(s.b, 0.06, s.half[:, 2] * 2 - 0.06, s.fb)
    side_w = band(s.a, 0.1, length - 0.1, s.fa) * (F32(1.0) - band(
        s.a, length * 0.48, length * 0.48 + 0.12, s.fa))
    end_w = band(s.a, 0.12, s.half[:, 1] * 2 - 0.12, s.fa)
    w = np.where(side, side_w, np.where(s.face <= 1, end_w, 0.0)) * win
    return mix(base, glass, w.astype(F32))


def truck(s: Surf) -> np.ndarray:
    n = fbm2(s.a, s.b, s.seed, s.foot, 0.5, 2)
    ribs = F32(1.0) - pulse(s.a, 0.6, 0.52, s.fa)
    stripe = band(s.b, s.half[:, 2] * 0.6, s.half[:, 2] * 0.9, s.fb)
    alb = _tint(s.color, F32(0.2) * n - F32(0.25) * ribs)
    alb = mix(alb, s.color2, np.where(s.face <= 3, stripe, 0.0).astype(F32))
    return alb


def bus(s: Surf) -> np.ndarray:
    alb = _tint(s.color, F32(0.1) * fbm2(s.a, s.b, s.seed, s.foot, 1.0, 1))
    h = s.half[:, 2] * 2
    win_b = band(s.b, h * 0.45, h * 0.85, s.fb)
    pillars = pulse(s.a, 1.6, 1.45, s.fa, offset=0.1)
    glass = _tint(s.color2, F32(0.5) * fbm2(s.a, s.b, s.seed + 3, s.foot, 0.4, 1))
    side = (s.face == 2) | (s.face == 3)
    w = np.where(side, win_b * pillars, np.where(s.face <= 1, win_b, 0.0))
    alb = mix(alb, glass, w.astype(F32))
    wheel_r = F32(0.5)
    dz = s.b + s.params[:, 0] - wheel_r
    wheels = np.maximum(disc(s.a - 2.0, dz, wheel_r, s.foot),
                        disc(s.a - (s.half[:, 0] * 2 - 2.0), dz, wheel_r, s.foot))
    return mix(alb, _grey(np.full(s.a.shape, 0.05, F32)), np.where(side, wheels, 0.0)
               .astype(F32))


def cloth(s: Surf) -> np.ndarray:
    n = fbm3(s.lx, s.ly, s.lz, s.seed, s.foot, 3.0, 2)
    legs = s.lz < F32(0.0)
    c = np.where(legs[:, None], s.color2, s.color)
    return _tint(c, F32(0.35) * n)


def skin(s: Surf) -> np.ndarray:
    hair = s.lz > s.half[:, 2] * F32(0.3)
    c = np.where(hair[:, None], np.array([[0.12, 0.08, 0.05]], F32), s.color)
    return _tint(c, F32(0.15) * fbm3(s.lx, s.ly, s.lz, s.seed, s.foot, 8.0, 1))


def bike(s: Surf) -> np.ndarray:
    return _tint(s.color, F32(0.2) * fbm2(s.a, s.b, s.seed, s.foot, 4.0, 2))


MATERIALS = {
    sc.M_SIDEWALK: sidewalk, sc.M_BUILDING: building, sc.M_WALL: wall, sc.M_FENCE: fence,
    sc.M_POLE: metal, sc.M_SIGN: sign, sc.M_TLIGHT: traffic_light, sc.M_FOLIAGE: foliage,
    sc.M_TRUNK: trunk, sc.M_CAR_BODY: car_body, sc.M_CAR_CABIN: car_cabin, sc.M_TRUCK: truck,
    sc.M_BUS: bus, sc.M_CLOTH: cloth, sc.M_SKIN: skin, sc.M_BIKE: bike,
}


def sky(dx: np.ndarray, dy: np.ndarray, dz: np.ndarray, scene: sc.Scene) -> np.ndarray:
    """Sky colour from the ray direction only (it is at infinity): gradient + clouds."""
    n2 = dx * dx + dy * dy + dz * dz
    elev = dz / np.sqrt(n2)
    e = np.clip(elev, 0.0, 1.0)
    g = np.sqrt(e)
    top, hor = np.asarray(scene.sky_top, F32), np.asarray(scene.sky_horizon, F32)
    base = hor[None] + (top - hor)[None] * g[:, None]
    zc = np.maximum(elev, F32(0.03))
    px, py = dx / np.sqrt(n2) / zc, dy / np.sqrt(n2) / zc
    foot = np.full(dx.shape, 0.002, F32) / zc
    c = fbm2(px, py, scene.sky_seed, foot, 0.6, 5, 0.55)
    cover = np.clip((c + F32(scene.cloudiness - 0.5) * F32(0.6)) * F32(4.0) + F32(0.3),
                    0.0, 1.0)
    cloud = np.array([[0.93, 0.93, 0.95]], F32) * (F32(0.85) + F32(0.6) * c)[:, None]
    return mix(base, cloud, cover * F32(0.9))
