"""Vectorised ray casting of a PrimTable: nearest hit (depth, primitive id, face) per ray.

Rays start at the camera centre; a ray is given by its pixel position (u, v), so its
camera-frame direction is ((u - cx)/fx, (v - cy)/fy, 1) and the hit parameter t is the
depth. Each primitive is tested only against the rays inside the screen rectangle of its
bounding box (projected after clipping at the near plane), so the cost scales with the
screen area objects cover, not with (pixels x primitives).

Faces: box faces 0..5 = +x, -x, +y, -y, +z, -z of the primitive's own frame; 6 =
ellipsoid; 7 = ground plane. Primitive id -1 = sky (no hit).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from .camera import CameraPose, Intrinsics, world_to_camera
from .scene import ELLIPSOID, PLANE, PrimTable

NEAR = 0.05  # metres
FAR = 1e4
SKY = -1

_CORNERS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)],
                    np.float64)
_EDGES = np.array([(i, j) for i in range(8) for j in range(i + 1, 8)
                   if int(np.abs(_CORNERS[i] - _CORNERS[j]).sum()) == 2])


@dataclass
class Hits:
    """Nearest hits of a set of rays (arrays of the rays' shape)."""

    t: np.ndarray  # float32 depth, inf for sky
    pid: np.ndarray  # int32 primitive id, -1 = sky
    face: np.ndarray  # int8 face code


def screen_rects(table: PrimTable, pose: CameraPose, k: Intrinsics) -> np.ndarray:
    """Per primitive the pixel rectangle (umin, umax, vmin, vmax) covering its bounding
    box and the smallest depth of that box in front of the near plane (P x 5 float64);
    NaN rows for primitives entirely behind the near plane. The ground plane
    (primitive 0) gets the whole image and depth 0."""
    # world corners of each primitive's bounding box
    loc = _CORNERS[None] * table.half[:, None, :]
    wx = table.cos[:, None] * loc[..., 0] - table.sin[:, None] * loc[..., 1]
    wy = table.sin[:, None] * loc[..., 0] + table.cos[:, None] * loc[..., 1]
    world = np.stack([wx, wy, loc[..., 2]], -1) + table.center[:, None, :]
    cam = world_to_camera(world, pose)  # P x 8 x 3
    z = cam[..., 2]
    a, b = cam[:, _EDGES[:, 0]], cam[:, _EDGES[:, 1]]  # P x 12 x 3
    za, zb = a[..., 2], b[..., 2]
    cross = (za - NEAR) * (zb - NEAR) < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(cross, (NEAR - za) / np.where(cross, zb - za, 1.0), 0.0)
    clip = a + s[..., None] * (b - a)
    pts = np.concatenate([cam, clip], axis=1)
    ok = np.concatenate([z >= NEAR, cross], axis=1)
    pz = np.where(ok, pts[..., 2], 1.0)
    u = np.where(ok, k.cx + k.fx * pts[..., 0] / pz, np.nan)
    v = np.where(ok, k.cy + k.fy * pts[..., 1] / pz, np.nan)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        zmin = np.nanmin(np.where(ok, pts[..., 2], np.nan), 1)
        rects = np.stack([np.nanmin(u, 1), np.nanmax(u, 1), np.nanmin(v, 1), np.nanmax(v, 1),
                          zmin], 1)
    rects[table.shape == PLANE] = (-1e9, 1e9, -1e9, 1e9, 0.0)
    return rects


def intersect(table: PrimTable, i: int, origin: np.ndarray, dx: np.ndarray, dy: np.ndarray,
              dz: np.ndarray, zbuf: np.ndarray, idz: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rays (world-frame directions dx, dy, dz: float32 arrays of one shape, from `origin`)
    that hit primitive i nearer than `zbuf`: returns (mask, their depths, their face codes).
    `idz` = 1 / dz if the caller has it already. Call inside `np.errstate(all="ignore")`
    (divisions by zero and NaNs of missed rays are expected)."""
    shape, c, s, cx, cy, cz, hx, hy, hz = table.rows[i]
    if shape == PLANE:
        t = -float(origin[2]) * (1.0 / dz if idz is None else idz)
        closer = (t > NEAR) & (t < zbuf)
        tc = t[closer]
        return closer, tc, np.full(tc.shape, 7, np.int8)
    o0, o1, oz = float(origin[0]) - cx, float(origin[1]) - cy, float(origin[2]) - cz
    ox, oy = c * o0 + s * o1, c * o1 - s * o0
    lx = c * dx + s * dy
    ly = c * dy - s * dx
    if shape == ELLIPSOID:
        ax, ay, az = lx / hx, ly / hy, dz / hz
        px, py, pz = ox / hx, oy / hy, oz / hz
        qa = ax * ax + ay * ay + az * az
        qb = ax * px + ay * py + az * pz
        qc = px * px + py * py + pz * pz - 1.0
        disc = qb * qb - qa * qc
        t = (-qb - np.sqrt(disc)) / qa
        closer = (t > NEAR) & (t < zbuf)  # NaN (no real root) compares False
        tc = t[closer]
        return closer, tc, np.full(tc.shape, 6, np.int8)
    ix, iy = 1.0 / lx, 1.0 / ly
    iz = 1.0 / dz if idz is None else idz
    t0, t1 = (-hx - ox) * ix, (hx - ox) * ix
    nx, tf = np.minimum(t0, t1), np.maximum(t0, t1)
    t0, t1 = (-hy - oy) * iy, (hy - oy) * iy
    ny = np.minimum(t0, t1)
    np.minimum(tf, np.maximum(t0, t1), out=tf)
    t0, t1 = (-hz - oz) * iz, (hz - oz) * iz
    nz = np.minimum(t0, t1)
    np.minimum(tf, np.maximum(t0, t1), out=tf)
    tn = np.maximum(np.maximum(nx, ny), nz)
    closer = (tn <= tf) & (tn > NEAR) & (tn < zbuf)
    tc = tn[closer]
    # entering face, only for the rays that take this hit: axis of the largest near
    # distance, normal opposite to the ray
    on_x, on_y = nx[closer] == tc, ny[closer] == tc
    face = np.where(on_x, np.where(lx[closer] > 0, 1, 0),
                    np.where(on_y, np.where(ly[closer] > 0, 3, 2),
                             np.where(dz[closer] > 0, 5, 4))).astype(np.int8)
    return closer, tc, face


def world_dirs(pose: CameraPose, k: Intrinsics, u: np.ndarray, v: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World-frame directions (z_cam = 1 scaling) of the rays through pixels (u, v)."""
    r = pose.rotation().astype(np.float32)
    xc = ((u - k.cx) / k.fx).astype(np.float32)
    yc = ((v - k.cy) / k.fy).astype(np.float32)
    return (r[0, 0] * xc + r[0, 1] * yc + r[0, 2], r[1, 0] * xc + r[1, 1] * yc + r[1, 2],
            r[2, 0] * xc + r[2, 1] * yc + r[2, 2])


def _front_to_back(rects: np.ndarray) -> np.ndarray:
    """Ids of the primitives in front of the camera, nearest bounding box first."""
    ids = np.flatnonzero(np.isfinite(rects[:, 0]))
    return ids[np.argsort(rects[ids, 4], kind="stable")]


def cast_grid(table: PrimTable, pose: CameraPose, k: Intrinsics) -> Hits:
    """Nearest hits of the rays through all pixel centres (H x W arrays)."""
    h, w = k.height, k.width
    r = pose.rotation().astype(np.float32)
    xs = ((np.arange(w) - k.cx) / k.fx).astype(np.float32)[None, :]
    ys = ((np.arange(h) - k.cy) / k.fy).astype(np.float32)[:, None]
    dx = r[0, 0] * xs + (r[0, 1] * ys + r[0, 2])
    dy = r[1, 0] * xs + (r[1, 1] * ys + r[1, 2])
    dz = r[2, 0] * xs + (r[2, 1] * ys + r[2, 2])
    with np.errstate(divide="ignore"):
        idz = np.float32(1.0) / dz
    origin = pose.origin()
    zbuf = np.full((h, w), np.inf, np.float32)
    pid = np.full((h, w), SKY, np.int32)
    face = np.zeros((h, w), np.int8)
    rects = screen_rects(table, pose, k)
    order = _front_to_back(rects)
    rl = rects.tolist()
    # front to back, so that primitives hidden behind nearer ones are skipped (exactly:
    # only when their nearest possible depth is behind every hit already in their rect)
    with np.errstate(all="ignore"):
        for i in order.tolist():
            umin, umax, vmin, vmax, zmin = rl[i]
            u0, u1 = max(0, math.floor(umin)), min(w, math.ceil(umax) + 1)
            v0, v1 = max(0, math.floor(vmin)), min(h, math.ceil(vmax) + 1)
            if u0 >= u1 or v0 >= v1:
                continue
            blk = (slice(v0, v1), slice(u0, u1))
            zb = zbuf[blk]
            if zmin >= zb.max():
                continue
            closer, tc, fc = intersect(table, i, origin, dx[blk], dy[blk], dz[blk], zb,
                                       idz[blk])
            zb[closer] = tc
            pid[blk][closer] = i
            face[blk][closer] = fc
    return Hits(zbuf, pid, face)


def _ranges(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Concatenation of arange(lo[j], hi[j]) over j (vectorised)."""
    n = hi - lo
    keep = n > 0
    lo, n = lo[keep], n[keep]
    if n.size == 0:
        return np.empty(0, np.int64)
    ends = np.cumsum(n)
    return np.arange(ends[-1]) + np.repeat(lo - (ends - n), n)


def cast_points(table: PrimTable, pose: CameraPose, k: Intrinsics, u: np.ndarray,
                v: np.ndarray, max_depth: np.ndarray | None = None) -> Hits:
    """Nearest hits of rays through arbitrary (sub-)pixel positions (1-D arrays u, v).

    Rays are sorted by pixel row, then column, so the rays inside a primitive's screen
    rectangle are one contiguous run per row (found by binary search). With `max_depth`
    (per ray) only hits nearer than it are searched (an occlusion query): rays without
    such a hit keep pid -1 and t = max_depth."""
    n = u.shape[0]
    span = float(k.width + 16)
    rows = np.floor(v.astype(np.float64))
    key = rows * span + (np.clip(u.astype(np.float64), -4.0, k.width + 4.0) + 6.0)
    order = np.argsort(key, kind="stable")
    key = key[order]
    us, vs = u[order], v[order]
    dx, dy, dz = world_dirs(pose, k, us, vs)
    origin = pose.origin()
    if max_depth is None:
        zbuf = np.full(n, np.inf, np.float32)
    else:
        zbuf = max_depth[order].astype(np.float32)
    pid = np.full(n, SKY, np.int32)
    face = np.zeros(n, np.int8)
    if n == 0:
        return Hits(zbuf, pid, face)
    rmin, rmax = float(rows.min()), float(rows.max())
    rects = screen_rects(table, pose, k)
    prims = _front_to_back(rects).tolist()
    rl = rects.tolist()
    margin = 0.5
    ulo, uhi = -4.0, k.width + 4.0
    with np.errstate(all="ignore"):
        for i in prims:
            umin, umax, vmin, vmax, zmin = rl[i]
            if table.rows[i][0] == PLANE:
                closer, tc, fc = intersect(table, i, origin, dx, dy, dz, zbuf)
                ci = np.flatnonzero(closer)
            else:
                r0 = max(rmin, math.floor(vmin - margin))
                r1 = min(rmax, math.floor(vmax + margin))
                if r0 > r1:
                    continue
                base = np.arange(r0, r1 + 1.0) * span + 6.0
                lo = np.searchsorted(key, base + max(umin - margin, ulo))
                hi = np.searchsorted(key, base + min(umax + margin, uhi), side="right")
                idx = _ranges(lo, hi)
                if idx.size == 0:
                    continue
                zi = zbuf[idx]
                if zmin >= zi.max():
                    continue
                closer, tc, fc = intersect(table, i, origin, dx[idx], dy[idx], dz[idx], zi)
                ci = idx[closer]
            zbuf[ci] = tc
            pid[ci] = i
            face[ci] = fc
    out_t = np.empty_like(zbuf)
    out_p = np.empty_like(pid)
    out_f = np.empty_like(face)
    out_t[order], out_p[order], out_f[order] = zbuf, pid, face
    return Hits(out_t, out_p, out_f)
