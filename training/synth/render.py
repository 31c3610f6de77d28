"""Frame rendering (shading, edge supersampling, sensor model) and exact ground-truth flow.

A frame is rendered with one ray per pixel centre; pixels on an object or face boundary
(where the primitive, face or class changes between neighbours) are re-rendered with 2 x 2
sub-pixel rays and averaged. Surface interiors are anti-aliased by the footprint-filtered
textures. Semantic maps are the classes of the pixel-centre rays. The scene's generator
(training.synth.generators, by `Scene.version`) supplies the sky, the materials, the
light model and the texture filter width; everything else here is the same for all.

Ground truth (`flow_between`): the 3-D point seen at each pixel centre of frame 1 is moved
with its object's rigid motion and projected into frame 2. `valid_occ` = every non-sky
pixel whose moved point is in front of camera 2; `valid_noc` = also inside frame 2 and
not hidden there: a ray cast in frame 2 through the exact sub-pixel target must first hit
the surface at the point's own depth (within 0.1 % + 1 mm), which is an exact visibility
test, not a depth-map comparison.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import generators
from . import scene as sc
from . import textures as tx
from .camera import CameraPose, Intrinsics
from .generators import Generator
from .lighting import light
from .raycast import NEAR, Hits, cast_grid, cast_points, world_dirs
from .tone import tone

F32 = np.float32
SKY_TRAIN_ID = 10
# per face code (box +x, -x, +y, -y, +z, -z, ellipsoid, ground): local normal, texture axis
_FACE_NX = np.array([1, -1, 0, 0, 0, 0, 0, 0], F32)
_FACE_NY = np.array([0, 0, 1, -1, 0, 0, 0, 0], F32)
_FACE_NZ = np.array([0, 0, 0, 0, 1, -1, 0, 1], F32)
_FACE_AXIS = np.array([0, 0, 1, 1, 2, 2, 1, 2], np.int8)
_SUBPIXEL = ((-0.25, -0.25), (0.25, -0.25), (-0.25, 0.25), (0.25, 0.25))
VIS_REL_TOL = 1e-3
VIS_ABS_TOL = 1e-3
MAX_FLOW = 500.0  # px; larger motion (points passing the camera) has no ground truth


@dataclass
class Frame:
    """One rendered frame: RGB in [0, 1] (H x W x 3 float32; linear, after the scene's
    tone curve), trainIds, the pixel-centre hits, and the primitive table and camera pose
    it was rendered with."""

    rgb: np.ndarray
    semantic: np.ndarray
    hits: Hits
    table: sc.PrimTable
    pose: CameraPose
    time: float
    edge_fraction: float


@dataclass
class _Surface:
    """Where the rays of one `shade` call hit surfaces: primitive, ray distance, face code,
    ray direction, world point, point and half extents in the primitive's frame, the
    primitive's yaw (cos, sin) and the world normal."""

    pid: np.ndarray
    t: np.ndarray
    face: np.ndarray
    d: tuple[np.ndarray, np.ndarray, np.ndarray]
    w: tuple[np.ndarray, np.ndarray, np.ndarray]
    local: tuple[np.ndarray, np.ndarray, np.ndarray]
    half: tuple[np.ndarray, np.ndarray, np.ndarray]
    yaw: tuple[np.ndarray, np.ndarray]
    n: tuple[np.ndarray, np.ndarray, np.ndarray]


def _surface(table: sc.PrimTable, pose: CameraPose, hits: Hits, hi: np.ndarray,
             d: tuple[np.ndarray, np.ndarray, np.ndarray]) -> _Surface:
    """The surface geometry at hits `hi` (rays in world directions `d`)."""
    pid, t, face = hits.pid[hi], hits.t[hi], hits.face[hi]
    ddx, ddy, ddz = d[0][hi], d[1][hi], d[2][hi]
    o = pose.origin().astype(F32)
    wx, wy, wz = o[0] + t * ddx, o[1] + t * ddy, o[2] + t * ddz
    c, s, ccx, ccy, ccz, hx, hy, hz = np.take(table.geo, pid, axis=1)
    rx, ry, rz = wx - ccx, wy - ccy, wz - ccz
    lx, ly, lz = c * rx + s * ry, c * ry - s * rx, rz
    nlx, nly, nlz = _FACE_NX[face], _FACE_NY[face], _FACE_NZ[face]
    ell = np.flatnonzero(face == 6)
    if ell.size:
        gx, gy, gz = (lx[ell] / (hx[ell] * hx[ell]), ly[ell] / (hy[ell] * hy[ell]),
                      lz[ell] / (hz[ell] * hz[ell]))
        gn = np.sqrt(gx * gx + gy * gy + gz * gz)
        nlx[ell], nly[ell], nlz[ell] = gx / gn, gy / gn, gz / gn
    n = (c * nlx - s * nly, s * nlx + c * nly, nlz)
    return _Surface(pid, t, face, (ddx, ddy, ddz), (wx, wy, wz), (lx, ly, lz), (hx, hy, hz),
                    (c, s), n)


def _texture_samples(sf: _Surface, pose: CameraPose, k: Intrinsics, foot_scale: float
                     ) -> dict[str, np.ndarray]:
    """Texture coordinates (a, b) on the hit face and their footprints (fa, fb) from ray
    differentials, plus the local and world points the materials read (`textures.Surf`)."""
    (ddx, ddy, ddz), (nwx, nwy, nwz), (c, s) = sf.d, sf.n, sf.yaw
    (lx, ly, lz), (hx, hy, hz), t = sf.local, sf.half, sf.t
    # ray differentials: surface displacement per pixel step in u and v (world, then local)
    rot = pose.rotation().astype(F32)
    ndd = nwx * ddx + nwy * ddy + nwz * ddz
    ndd = np.where(np.abs(ndd) < 1e-3, F32(-1e-3), ndd)
    feet = []
    for col, f in ((0, k.fx), (1, k.fy)):
        ex, ey, ez = rot[0, col] / F32(f), rot[1, col] / F32(f), rot[2, col] / F32(f)
        q = (nwx * ex + nwy * ey + nwz * ez) / ndd
        mx, my, mz = t * (ex - ddx * q), t * (ey - ddy * q), t * (ez - ddz * q)
        feet.append((np.abs(c * mx + s * my), np.abs(c * my - s * mx), np.abs(mz)))
    fl = [feet[0][i] + feet[1][i] for i in range(3)]  # footprint extent per local axis
    axis = _FACE_AXIS[sf.face]
    a = np.where(axis == 0, ly + hy, lx + hx)
    b = np.where(axis == 2, ly + hy, lz + hz)
    fa = np.where(axis == 0, fl[1], fl[0])
    fb = np.where(axis == 2, fl[1], fl[2])
    lim = F32(100.0)
    fa = np.clip(fa, tx.MIN_FOOT, lim) * F32(foot_scale)
    fb = np.clip(fb, tx.MIN_FOOT, lim) * F32(foot_scale)
    return {"a": a, "b": b, "fa": fa, "fb": fb, "lx": lx, "ly": ly, "lz": lz,
            "face": sf.face, "wx": sf.w[0], "wy": sf.w[1], "hx": hx, "hy": hy, "hz": hz}


def _albedo(gen: Generator, scene: sc.Scene, table: sc.PrimTable, pid: np.ndarray,
            samples: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Albedos (N x 3) and trainIds of surface samples, from the generator's materials
    (the ground material also tells road from terrain)."""
    mat = table.material[pid]
    alb = np.empty((pid.size, 3), F32)
    sem = table.train_id[pid].copy()
    for m in np.flatnonzero(np.bincount(mat, minlength=sc.NUM_MATERIALS)):
        sel = np.flatnonzero(mat == m)
        surf = tx.Surf(sel, pid[sel], samples, table)
        if m == sc.M_GROUND:
            alb[sel], sem[sel] = gen.ground(surf, scene.ground)
        else:
            alb[sel] = gen.materials[int(m)](surf)
    return alb, sem


def shade(scene: sc.Scene, table: sc.PrimTable, pose: CameraPose, k: Intrinsics,
          u: np.ndarray, v: np.ndarray, hits: Hits, foot_scale: float = 1.0
          ) -> tuple[np.ndarray, np.ndarray]:
    """Colours (N x 3 float32, linear [0, 1]) and trainIds (N,) of rays through (u, v),
    with the sky, materials and light of the scene's generator."""
    gen = generators.get(scene.version)
    d = world_dirs(pose, k, u, v)
    rgb = np.empty((u.shape[0], 3), F32)
    sem = np.full(u.shape[0], SKY_TRAIN_ID, np.uint8)
    sky = hits.pid < 0
    if sky.any():
        rgb[sky] = gen.sky(d[0][sky], d[1][sky], d[2][sky], scene)
    hi = np.flatnonzero(~sky)
    if hi.size == 0:
        return rgb, sem
    sf = _surface(table, pose, hits, hi, d)
    alb, hsem = _albedo(gen, scene, table, sf.pid, _texture_samples(sf, pose, k, foot_scale))
    rgb[hi] = light(gen.lighting, scene, table, alb, table.material[sf.pid], sf.face, sf.w,
                    sf.n, sf.t)
    sem[hi] = hsem
    return rgb, sem


def semantics(scene: sc.Scene, table: sc.PrimTable, pose: CameraPose, k: Intrinsics,
              hits: Hits) -> np.ndarray:
    """trainIds of the pixel-centre hits (H x W uint8): the primitive's class, road or
    terrain on the ground plane, sky where nothing is hit."""
    sem = np.where(hits.pid >= 0, table.train_id[np.maximum(hits.pid, 0)],
                   SKY_TRAIN_ID).astype(np.uint8)
    gv, gu = np.nonzero(hits.pid == 0)
    if gv.size:
        dx, dy, _ = world_dirs(pose, k, gu.astype(F32), gv.astype(F32))
        t = hits.t[gv, gu]
        o = pose.origin().astype(F32)
        road = tx.is_road(o[0] + t * dx, o[1] + t * dy, scene.ground)
        sem[gv, gu] = np.where(road, 0, 9)
    return sem


def render_frame(scene: sc.Scene, t: float, k: Intrinsics, supersample: bool = True
                 ) -> Frame:
    """Render the scene at time t (seconds) with intrinsics k."""
    table = scene.table(t)
    pose = scene.ego.pose(t)
    hits = cast_grid(table, pose, k)
    h, w = k.height, k.width
    sem = semantics(scene, table, pose, k, hits)
    edge = np.zeros((h, w), bool)
    if supersample:
        key = (hits.pid.astype(np.int64) * 8 + hits.face) * 256 + sem
        dh = key[:, 1:] != key[:, :-1]
        edge[:, 1:] |= dh
        edge[:, :-1] |= dh
        dv = key[1:] != key[:-1]
        edge[1:] |= dv
        edge[:-1] |= dv
    rgb = np.empty((h * w, 3), F32)
    foot = generators.get(scene.version).foot_scale  # texture filter width (in pixels)
    # interior pixels: one ray at the pixel centre (textures are footprint-filtered)
    ni = np.flatnonzero(~edge)
    vv, uu = np.divmod(ni, w)
    rgb[ni], _ = shade(scene, table, pose, k, uu.astype(F32), vv.astype(F32),
                       Hits(hits.t.ravel()[ni], hits.pid.ravel()[ni], hits.face.ravel()[ni]),
                       foot_scale=foot)
    # boundary pixels (object, face or class changes): mean of 2 x 2 sub-pixel rays
    ei = np.flatnonzero(edge)
    if ei.size:
        ev, eu = np.divmod(ei, w)
        eu, ev = eu.astype(F32), ev.astype(F32)
        su = np.concatenate([eu + F32(ox) for ox, _ in _SUBPIXEL])
        sv = np.concatenate([ev + F32(oy) for _, oy in _SUBPIXEL])
        sh = cast_points(table, pose, k, su, sv)
        srgb, _ = shade(scene, table, pose, k, su, sv, sh, foot_scale=0.5 * foot)
        srgb = srgb.reshape(4, ei.size, 3)
        rgb[ei] = (srgb[0] + srgb[1] + srgb[2] + srgb[3]) * F32(0.25)
    rgb = tone(rgb.reshape(h, w, 3), scene.tone_contrast, scene.tone_gamma)
    edge_frac = ei.size / float(h * w)
    return Frame(rgb, sem, hits, table, pose, t, edge_frac)


def to_uint8(rgb: np.ndarray, gain: float = 1.0, noise_sigma: float = 0.0,
             rng: np.random.Generator | None = None) -> np.ndarray:
    """Linear [0, 1] colours -> uint8, with an optional exposure gain and Gaussian noise
    (sigma in 8-bit levels; needs `rng`)."""
    x = rgb * F32(255.0 * gain)
    if noise_sigma > 0:
        if rng is None:
            raise ValueError("noise needs an explicit random generator")
        x = x + rng.standard_normal(x.shape, dtype=F32) * F32(noise_sigma)
    return np.clip(x + F32(0.5), 0, 255).astype(np.uint8)


def _cos_sin(yaws: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = np.array([math.cos(a) for a in yaws.tolist()], np.float64)
    s = np.array([math.sin(a) for a in yaws.tolist()], np.float64)
    return c[idx], s[idx]


def flow_between(f1: Frame, f2: Frame, k: Intrinsics) -> dict[str, np.ndarray]:
    """Exact ground-truth flow from frame f1 to frame f2 (same scene, same intrinsics).

    Flow components of 500 px or more (points passing right by the camera) count as
    undefined. Returns flow (H x W x 2 float32, 0 where invalid), valid_occ, valid_noc and
    obj_map (uint8: index of the moving object, capped at 255; 0 = static or sky)."""
    h, w = k.height, k.width
    pid = f1.hits.pid.ravel()
    idx = np.flatnonzero(pid >= 0)
    vv, uu = np.divmod(idx, w)
    u, v = uu.astype(np.float64), vv.astype(np.float64)
    p = pid[idx]
    t = f1.hits.t.ravel()[idx].astype(np.float64)
    r1 = f1.pose.rotation()
    xc, yc = (u - k.cx) / k.fx, (v - k.cy) / k.fy
    o1 = f1.pose.origin()
    dwx = r1[0, 0] * xc + r1[0, 1] * yc + r1[0, 2]
    dwy = r1[1, 0] * xc + r1[1, 1] * yc + r1[1, 2]
    dwz = r1[2, 0] * xc + r1[2, 1] * yc + r1[2, 2]
    x1, y1, z1 = o1[0] + t * dwx, o1[1] + t * dwy, o1[2] + t * dwz
    obj = f1.table.obj[p]
    moving = f1.table.obj_moving[obj]
    x2, y2 = x1.copy(), y1.copy()  # static world: the point stays where it is
    mi = np.flatnonzero(moving)
    if mi.size:
        om = obj[mi]
        q1, q2 = f1.table.obj_pose[om], f2.table.obj_pose[om]
        # cos/sin per object in Python floats (vectorised transcendental functions may
        # differ between CPUs in the last bit), then gathered per pixel
        c1, s1 = _cos_sin(f1.table.obj_pose[:, 2], om)
        c2, s2 = _cos_sin(f2.table.obj_pose[:, 2], om)
        rx, ry = x1[mi] - q1[:, 0], y1[mi] - q1[:, 1]
        lx, ly = c1 * rx + s1 * ry, c1 * ry - s1 * rx
        x2[mi] = q2[:, 0] + c2 * lx - s2 * ly
        y2[mi] = q2[:, 1] + s2 * lx + c2 * ly
    r2, o2 = f2.pose.rotation(), f2.pose.origin()
    ex, ey, ez = x2 - o2[0], y2 - o2[1], z1 - o2[2]
    cx2 = r2[0, 0] * ex + r2[1, 0] * ey + r2[2, 0] * ez
    cy2 = r2[0, 1] * ex + r2[1, 1] * ey + r2[2, 1] * ez
    cz2 = r2[0, 2] * ex + r2[1, 2] * ey + r2[2, 2] * ez
    front = cz2 > NEAR
    zs = np.where(front, cz2, 1.0)
    u2, v2 = k.cx + k.fx * cx2 / zs, k.cy + k.fy * cy2 / zs
    # points that pass right by the camera get arbitrarily large flow; keep what the
    # KITTI 16-bit encoding can represent (|u|, |v| < 512 px)
    front &= (np.abs(u2 - u) < MAX_FLOW) & (np.abs(v2 - v) < MAX_FLOW)
    flow = np.zeros((h * w, 2), F32)
    flow[idx, 0] = np.where(front, u2 - u, 0.0)
    flow[idx, 1] = np.where(front, v2 - v, 0.0)
    valid_occ = np.zeros(h * w, bool)
    valid_occ[idx] = front
    inside = front & (u2 >= 0) & (u2 <= w - 1) & (v2 >= 0) & (v2 <= h - 1)
    ii = np.flatnonzero(inside)
    # occlusion query: is anything nearer than the point itself on the ray through p + F?
    limit = cz2[ii] * (1.0 - VIS_REL_TOL) - VIS_ABS_TOL
    vis = cast_points(f2.table, f2.pose, k, u2[ii].astype(F32), v2[ii].astype(F32),
                      max_depth=np.nextafter(limit.astype(F32), F32(np.inf)))
    seen = vis.pid < 0
    valid_noc = np.zeros(h * w, bool)
    valid_noc[idx[ii[seen]]] = True
    obj_map = np.zeros(h * w, np.uint8)
    obj_map[idx[moving]] = np.minimum(obj[moving], 255).astype(np.uint8)
    return {"flow": flow.reshape(h, w, 2), "valid_occ": valid_occ.reshape(h, w),
            "valid_noc": valid_noc.reshape(h, w), "obj_map": obj_map.reshape(h, w)}
