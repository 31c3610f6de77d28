"""How a generator lights its surfaces: ambient sky light plus the sun's Lambert term,
zero where a shadow ray towards the sun hits a shadow-casting primitive.

Two light models: `WHITE_LIGHT` (generator 1: white sun and sky light, cast shadows on
the ground and the sidewalk tops) and `COLOURED_LIGHT` (generators 2 and 3: the scene's
sun and sky-light colours, shadows on facades and walls too, aerial haze towards the
horizon colour with depth). Both use float32 arithmetic only, as the textures do.
"""

from __future__ import annotations

import math

import numpy as np

from . import scene as sc

F32 = np.float32


class WhiteLight:
    """Generator 1's light: white sun and sky; shadows on the ground and sidewalk tops,
    traced from 1 mm above the surface."""

    def receivers(self, mat: np.ndarray, face: np.ndarray) -> np.ndarray:
        """Which surface samples can lie in a cast shadow."""
        return (mat == sc.M_GROUND) | ((mat == sc.M_SIDEWALK) & (face == 4))

    def ray_start(self, w: tuple[np.ndarray, ...], n: tuple[np.ndarray, ...]
                  ) -> tuple[np.ndarray, ...]:
        """Where the shadow rays of surface points `w` (normals `n`) start."""
        return w[0], w[1], w[2] + F32(1e-3)

    def combine(self, alb: np.ndarray, scene: sc.Scene, nwz: np.ndarray,
                diffuse: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Lit colours of albedos `alb` (N x 3): ambient (brighter on upward faces) plus
        the shadowed sun term `diffuse`; `t` is the distance along the ray."""
        amb = F32(scene.ambient)
        light = amb * (F32(0.8) + F32(0.2) * nwz) + (F32(1.0) - amb) * F32(1.2) * diffuse
        alb *= light[:, None]
        return alb


class ColouredLight(WhiteLight):
    """Generators 2 and 3's light: the scene's sun and sky-light colours, shadows on
    facades and walls too (traced from 2 mm off the surface along its normal), and aerial
    haze towards the horizon colour (half strength at `Scene.haze_dist`)."""

    def receivers(self, mat: np.ndarray, face: np.ndarray) -> np.ndarray:
        return (super().receivers(mat, face) | (mat == sc.M_BUILDING)
                | (mat == sc.M_WALL))

    def ray_start(self, w: tuple[np.ndarray, ...], n: tuple[np.ndarray, ...]
                  ) -> tuple[np.ndarray, ...]:
        off = F32(2e-3)
        return w[0] + off * n[0], w[1] + off * n[1], w[2] + off * n[2]

    def combine(self, alb: np.ndarray, scene: sc.Scene, nwz: np.ndarray,
                diffuse: np.ndarray, t: np.ndarray) -> np.ndarray:
        amb = F32(scene.ambient)
        sky_l, sun_l = np.asarray(scene.sky_light, F32), np.asarray(scene.sun_color, F32)
        alb *= ((amb * (F32(0.8) + F32(0.2) * nwz))[:, None] * sky_l[None]
                + ((F32(1.0) - amb) * F32(1.2) * diffuse)[:, None] * sun_l[None])
        if scene.haze_dist > 0:
            hz = (t / (t + F32(scene.haze_dist)))[:, None]
            hor = np.asarray(scene.sky_horizon, F32)[None]
            alb = alb + (hor - alb) * hz
        return alb


WHITE_LIGHT = WhiteLight()
COLOURED_LIGHT = ColouredLight()


def light(model: WhiteLight, scene: sc.Scene, table: sc.PrimTable, alb: np.ndarray,
          mat: np.ndarray, face: np.ndarray, w: tuple[np.ndarray, ...],
          n: tuple[np.ndarray, ...], t: np.ndarray) -> np.ndarray:
    """Albedos `alb` of surface samples (material, face, world point `w`, world normal `n`,
    ray distance `t`) lit by `model` under the scene's sun."""
    sx, sy, sz = (float(c) for c in scene.sun)
    norm = math.sqrt(sx * sx + sy * sy + sz * sz)
    sun = np.array([sx / norm, sy / norm, sz / norm])
    diffuse = np.maximum(n[0] * F32(sun[0]) + n[1] * F32(sun[1]) + n[2] * F32(sun[2]), 0.0)
    recv = np.flatnonzero((diffuse > 0) & model.receivers(mat, face))
    if recv.size:
        start = model.ray_start(tuple(c[recv] for c in w), tuple(c[recv] for c in n))
        diffuse[recv[shadowed(table, *start, sun)]] = 0.0
    return model.combine(alb, scene, n[2], diffuse, t)


def shadowed(table: sc.PrimTable, px: np.ndarray, py: np.ndarray, pz: np.ndarray,
             sun: np.ndarray) -> np.ndarray:
    """Whether points (world) see the sun blocked by a shadow-casting primitive."""
    out = np.zeros(px.shape, bool)
    casters = np.flatnonzero(table.shadow)
    if len(casters) == 0 or px.size == 0 or sun[2] <= 0.05:
        return out
    order = np.argsort(py, kind="stable")
    ys = py[order]
    sx, sy, sz = (float(c) for c in sun)
    shift = (sx / sz, sy / sz)
    for i in casters.tolist():
        shape, c, s, cx, cy, cz, hx, hy, hz = table.rows[i]
        rad = abs(c) * hx + abs(s) * hy if shape == sc.BOX else max(hx, hy)
        top = cz + hz
        # the shadow lies between the footprint and the footprint shifted away from the sun
        ylo = min(cy - rad, cy - rad - shift[1] * top)
        yhi = max(cy + rad, cy + rad - shift[1] * top)
        xlo = min(cx - rad, cx - rad - shift[0] * top)
        xhi = max(cx + rad, cx + rad - shift[0] * top)
        a, b = np.searchsorted(ys, np.array([ylo, yhi], ys.dtype))
        if a >= b:
            continue
        cand = order[a:b]
        cand = cand[(px[cand] >= xlo) & (px[cand] <= xhi)]
        if cand.size == 0:
            continue
        ox, oy, oz = px[cand] - cx, py[cand] - cy, pz[cand] - cz
        lx, ly = c * ox + s * oy, -s * ox + c * oy
        dlx, dly, dlz = c * sx + s * sy, -s * sx + c * sy, sz
        if shape == sc.ELLIPSOID:
            ax, ay, az = dlx / hx, dly / hy, dlz / hz
            qx, qy, qz = lx / hx, ly / hy, oz / hz
            qa = ax * ax + ay * ay + az * az
            qb = ax * qx + ay * qy + az * qz
            qc = qx * qx + qy * qy + qz * qz - 1.0
            hit = (qb * qb - qa * qc >= 0) & (qb < 0)
        else:
            with np.errstate(divide="ignore", invalid="ignore"):
                tn = np.zeros(cand.shape, F32)
                tf = np.full(cand.shape, np.inf, F32)
                for o_, d_, h_ in ((lx, dlx, hx), (ly, dly, hy), (oz, dlz, hz)):
                    if abs(d_) < 1e-12:
                        inside = np.abs(o_) <= h_
                        tf = np.where(inside, tf, -np.inf)
                        continue
                    t0, t1 = (-h_ - o_) / d_, (h_ - o_) / d_
                    tn = np.maximum(tn, np.minimum(t0, t1))
                    tf = np.minimum(tf, np.maximum(t0, t1))
            hit = tn <= tf
        out[cand[hit]] = True
    return out
