"""Random street layouts: one seed -> one Scene (road, sidewalks, buildings, vegetation,
poles, signs, traffic lights, parked and moving vehicles, pedestrians, cyclists, sun, sky,
ego trajectory).

All randomness comes from one `numpy.random.Generator(PCG64(seed))` created here; nothing
reads the global RNG, the clock or `hash()`, so a seed always gives the same scene.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from semarflow_core import labels as L
from semarflow_core.errors import InputError

from . import scene as sc
from .scene import BOX, ELLIPSOID, Motion, Prim, SceneObject

Y_MIN, Y_MAX = -30.0, 260.0  # extent of the street along y (metres)

_FACADES = [(0.72, 0.66, 0.55), (0.80, 0.78, 0.72), (0.55, 0.32, 0.25), (0.62, 0.60, 0.58),
            (0.85, 0.80, 0.62), (0.45, 0.47, 0.50), (0.70, 0.50, 0.38), (0.90, 0.88, 0.84),
            (0.58, 0.62, 0.66), (0.76, 0.60, 0.45)]
_CAR_COLORS = [(0.75, 0.75, 0.78), (0.08, 0.08, 0.09), (0.92, 0.92, 0.93), (0.55, 0.05, 0.05),
               (0.10, 0.18, 0.45), (0.35, 0.36, 0.38), (0.15, 0.32, 0.20), (0.80, 0.62, 0.15),
               (0.45, 0.30, 0.20), (0.20, 0.45, 0.70)]
_SIGN_COLORS = [((0.80, 0.08, 0.08), (0.95, 0.95, 0.95)), ((0.10, 0.25, 0.70), (0.95, 0.95, 0.95)),
                ((0.95, 0.80, 0.10), (0.10, 0.10, 0.10)), ((0.95, 0.95, 0.95), (0.80, 0.08, 0.08)),
                ((0.10, 0.45, 0.20), (0.95, 0.95, 0.95))]
_CLOTHES = [(0.15, 0.15, 0.18), (0.60, 0.10, 0.10), (0.20, 0.30, 0.60), (0.80, 0.80, 0.75),
            (0.30, 0.45, 0.25), (0.70, 0.55, 0.30), (0.45, 0.20, 0.45)]
_SKIN = [(0.85, 0.65, 0.50), (0.60, 0.42, 0.30), (0.40, 0.27, 0.18), (0.92, 0.75, 0.62)]


def _c(rng: np.random.Generator, palette, jitter: float = 0.06) -> tuple[float, float, float]:
    base = np.asarray(palette[int(rng.integers(len(palette)))])
    col = np.clip(base * (1.0 + rng.uniform(-jitter, jitter, 3)), 0.0, 1.0)
    return tuple(float(x) for x in col)


def _seed(rng: np.random.Generator) -> int:
    return int(rng.integers(1, 2**31 - 1))


def car(rng: np.random.Generator) -> list[Prim]:
    """A car in its own frame (x forward, origin on the ground at the centre)."""
    length, width = rng.uniform(3.9, 4.9), rng.uniform(1.7, 1.95)
    body_h, bottom = rng.uniform(0.75, 0.95), 0.15
    cabin_h, cabin_l = rng.uniform(0.45, 0.6), length * rng.uniform(0.48, 0.6)
    col, glass = _c(rng, _CAR_COLORS), _c(rng, [(0.10, 0.12, 0.15), (0.18, 0.22, 0.28)])
    seed = _seed(rng)
    body = Prim(BOX, (0.0, 0.0, bottom + body_h / 2), (length / 2, width / 2, body_h / 2),
                sc.M_CAR_BODY, L.CAR, col, glass, tex_seed=seed, params=(bottom, 0, 0, 0),
                casts_shadow=True)
    cx = -length * rng.uniform(0.02, 0.1)
    cabin = Prim(BOX, (cx, 0.0, bottom + body_h + cabin_h / 2),
                 (cabin_l / 2, width / 2 - 0.08, cabin_h / 2), sc.M_CAR_CABIN, L.CAR, col,
                 glass, tex_seed=seed + 1, casts_shadow=True)
    return [body, cabin]


def truck(rng: np.random.Generator) -> list[Prim]:
    length, width = rng.uniform(6.5, 9.0), rng.uniform(2.3, 2.5)
    cargo_h, cab_l = rng.uniform(2.4, 3.0), 2.0
    col, col2 = _c(rng, _CAR_COLORS), _c(rng, _CAR_COLORS)
    glass = (0.12, 0.14, 0.17)
    seed = _seed(rng)
    cargo_l = length - cab_l - 0.2
    cargo = Prim(BOX, (-length / 2 + cargo_l / 2, 0.0, 0.6 + cargo_h / 2),
                 (cargo_l / 2, width / 2, cargo_h / 2), sc.M_TRUCK, L.TRUCK,
                 _c(rng, [(0.9, 0.9, 0.9), (0.7, 0.7, 0.7), (0.3, 0.4, 0.6)]), col2,
                 tex_seed=seed, casts_shadow=True)
    cab = Prim(BOX, (length / 2 - cab_l / 2, 0.0, 0.35 + 1.1), (cab_l / 2, width / 2, 1.1),
               sc.M_CAR_CABIN, L.TRUCK, col, glass, tex_seed=seed + 1, casts_shadow=True)
    chassis = Prim(BOX, (0.0, 0.0, 0.45), (length / 2, width / 2 - 0.1, 0.25), sc.M_CAR_BODY,
                   L.TRUCK, (0.12, 0.12, 0.12), glass, tex_seed=seed + 2, params=(0.2, 0, 0, 0))
    return [cargo, cab, chassis]


def bus(rng: np.random.Generator) -> list[Prim]:
    length, width, height = rng.uniform(10.0, 12.5), 2.5, rng.uniform(2.9, 3.2)
    col = _c(rng, [(0.85, 0.75, 0.15), (0.80, 0.15, 0.10), (0.90, 0.90, 0.90), (0.2, 0.4, 0.7)])
    body = Prim(BOX, (0.0, 0.0, 0.3 + height / 2), (length / 2, width / 2, height / 2),
                sc.M_BUS, L.BUS, col, (0.10, 0.12, 0.15), tex_seed=_seed(rng),
                params=(0.3, 0, 0, 0), casts_shadow=True)
    return [body]


def pedestrian(rng: np.random.Generator) -> list[Prim]:
    h = rng.uniform(1.55, 1.9)
    top, legs = _c(rng, _CLOTHES), _c(rng, _CLOTHES)
    body_h = h - 0.25
    body = Prim(ELLIPSOID, (0.0, 0.0, body_h / 2), (0.22, 0.28, body_h / 2), sc.M_CLOTH,
                L.PERSON, top, legs, tex_seed=_seed(rng))
    head = Prim(ELLIPSOID, (0.0, 0.0, h - 0.12), (0.11, 0.1, 0.13), sc.M_SKIN, L.PERSON,
                _c(rng, _SKIN), tex_seed=_seed(rng))
    return [body, head]


def cyclist(rng: np.random.Generator) -> list[Prim]:
    bike = Prim(BOX, (0.0, 0.0, 0.5), (0.85, 0.04, 0.45), sc.M_BIKE, L.BICYCLE,
                _c(rng, _CAR_COLORS), tex_seed=_seed(rng))
    rider = Prim(ELLIPSOID, (-0.1, 0.0, 1.25), (0.3, 0.22, 0.45), sc.M_CLOTH, L.RIDER,
                 _c(rng, _CLOTHES), _c(rng, _CLOTHES), tex_seed=_seed(rng))
    head = Prim(ELLIPSOID, (0.05, 0.0, 1.82), (0.12, 0.11, 0.14), sc.M_SKIN, L.RIDER,
                _c(rng, _SKIN), tex_seed=_seed(rng))
    return [bike, rider, head]


def tree(rng: np.random.Generator, x: float, y: float) -> list[Prim]:
    trunk_h = rng.uniform(2.0, 3.5)
    r = rng.uniform(1.4, 2.8)
    green = _c(rng, [(0.20, 0.40, 0.12), (0.28, 0.45, 0.15), (0.18, 0.32, 0.10)], 0.15)
    dark = tuple(c * 0.35 for c in green)
    tw = rng.uniform(0.12, 0.22)
    return [Prim(BOX, (x, y, trunk_h / 2 + 0.5), (tw, tw, trunk_h / 2 + 0.5), sc.M_TRUNK,
                 L.VEGETATION, _c(rng, [(0.35, 0.25, 0.16), (0.28, 0.24, 0.2)]),
                 tex_seed=_seed(rng)),
            Prim(ELLIPSOID, (x, y, trunk_h + r * 0.8), (r, r * rng.uniform(0.85, 1.15),
                                                           r * rng.uniform(0.8, 1.2)),
                 sc.M_FOLIAGE, L.VEGETATION, green, dark, tex_seed=_seed(rng),
                 casts_shadow=True)]


def generate_scene(seed: int, generator: int = 1) -> sc.Scene:
    """The street scene of `seed` (a non-negative integer; deterministic) as `generator`
    1, 2 or 3 builds it (2 = the street of 1 with `layout_v2.enrich`'s additions; 3 = the
    scene of 2 with textures_v3's appearance: same geometry and motion)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"scene seed must be a non-negative integer, got {seed!r}")
    if generator not in (1, 2, 3) or isinstance(generator, bool):
        raise InputError(f"generator must be 1, 2 or 3, got {generator!r}")
    if generator == 3:
        from .textures_v3 import draw_tone

        contrast, gamma = draw_tone(int(seed))
        return dataclasses.replace(generate_scene(seed, 2), version=3,
                                   tone_contrast=contrast, tone_gamma=gamma)
    if generator == 2:
        from .layout_v2 import enrich

        return enrich(generate_scene(seed, 1), int(seed))
    rng = np.random.Generator(np.random.PCG64(int(seed)))
    static: list[Prim] = []
    objects: list[SceneObject] = []

    lw = rng.uniform(3.0, 3.6)
    n_right = int(rng.integers(1, 3))
    n_left = int(rng.choice([0, 1, 1, 2]))
    park_r, park_l = rng.random() < 0.6, rng.random() < 0.5
    road_right = n_right * lw + (2.2 if park_r else 0.0)
    road_left = -n_left * lw - (2.2 if park_l else 0.0) - (0.0 if n_left else 0.5)
    lines, dashed = [], []
    for i in range(-n_left + 1, n_right):
        lines.append(i * lw)
        dashed.append(not (i == 0 and n_left > 0 and rng.random() < 0.4))
    if park_r:
        lines.append(n_right * lw)
        dashed.append(False)
    if park_l and n_left:
        lines.append(-n_left * lw)
        dashed.append(False)
    has_cross = rng.random() < 0.5
    cross_y0 = rng.uniform(25.0, 70.0)
    cross_y1 = cross_y0 + rng.uniform(9.0, 15.0)
    ground = sc.GroundLayout(
        road_left=road_left, road_right=road_right, lane_lines=tuple(lines),
        dashed=tuple(dashed), has_crossing=has_cross, cross_y0=cross_y0, cross_y1=cross_y1,
        asphalt=_c(rng, [(0.30, 0.30, 0.31), (0.38, 0.37, 0.36), (0.25, 0.25, 0.27)], 0.05),
        terrain=_c(rng, [(0.30, 0.38, 0.18), (0.36, 0.36, 0.22), (0.26, 0.34, 0.16)], 0.1),
        tex_seed=_seed(rng), zebra=has_cross and rng.random() < 0.7)

    def gaps(y0: float, y1: float) -> list[tuple[float, float]]:
        """[y0, y1] minus the crossing street."""
        if not has_cross:
            return [(y0, y1)]
        out = []
        if cross_y0 > y0:
            out.append((y0, min(y1, cross_y0)))
        if cross_y1 < y1:
            out.append((max(y0, cross_y1), y1))
        return out

    kerb_col = _c(rng, [(0.62, 0.62, 0.6), (0.7, 0.68, 0.64)])
    pave_col = _c(rng, [(0.55, 0.52, 0.5), (0.62, 0.58, 0.52), (0.5, 0.5, 0.52),
                        (0.58, 0.45, 0.40)])
    for side in (1, -1):
        edge = road_right if side > 0 else road_left
        sw = rng.uniform(1.8, 4.5)
        swh = rng.uniform(0.1, 0.18)
        verge = rng.uniform(1.0, 4.0) if rng.random() < 0.45 else 0.0
        tile = rng.uniform(0.3, 0.8)
        for ya, yb in gaps(Y_MIN, Y_MAX):
            static.append(Prim(BOX, (edge + side * sw / 2, (ya + yb) / 2, swh / 2),
                               (sw / 2, (yb - ya) / 2, swh / 2), sc.M_SIDEWALK, L.SIDEWALK,
                               pave_col, kerb_col, tex_seed=_seed(rng), params=(tile, 0, 0, 0)))
        inner = edge + side * sw  # outer edge of the sidewalk
        # street lights and sign poles on the sidewalk near the kerb
        y = rng.uniform(-10.0, 15.0)
        while y < 200.0:
            if not (has_cross and cross_y0 - 1 < y < cross_y1 + 1):
                px = edge + side * rng.uniform(0.4, 0.8)
                ph = rng.uniform(5.0, 8.0)
                pr = rng.uniform(0.07, 0.12)
                pole_col = _c(rng, [(0.45, 0.47, 0.5), (0.3, 0.32, 0.3), (0.6, 0.6, 0.6)])
                if rng.random() < 0.55:
                    static.append(Prim(BOX, (px, y, ph / 2), (pr, pr, ph / 2), sc.M_POLE,
                                       L.POLE, pole_col, tex_seed=_seed(rng)))
                    static.append(Prim(BOX, (px - side * 0.7, y, ph - 0.1), (0.75, 0.05, 0.05),
                                       sc.M_POLE, L.POLE, pole_col, tex_seed=_seed(rng)))
                else:
                    sh = rng.uniform(2.2, 3.0)
                    static.append(Prim(BOX, (px, y, sh / 2), (0.05, 0.05, sh / 2), sc.M_POLE,
                                       L.POLE, pole_col, tex_seed=_seed(rng)))
                    a, b = _SIGN_COLORS[int(rng.integers(len(_SIGN_COLORS)))]
                    r = rng.uniform(0.3, 0.45)
                    static.append(Prim(BOX, (px, y - 0.07, sh + r * 0.9), (0.02, r, r),
                                       sc.M_SIGN, L.TRAFFIC_SIGN, a, b, yaw=-math.pi / 2,
                                       tex_seed=_seed(rng)))
            y += rng.uniform(12.0, 35.0)
        # verge: terrain with trees / hedges
        if verge > 0:
            y = rng.uniform(-20.0, 0.0)
            while y < 200.0:
                if not (has_cross and cross_y0 - 2 < y < cross_y1 + 2):
                    static.extend(tree(rng, inner + side * verge / 2, y))
                y += rng.uniform(7.0, 16.0)
        # trees on the sidewalk
        elif rng.random() < 0.4:
            y = rng.uniform(-20.0, 0.0)
            while y < 200.0:
                if not (has_cross and cross_y0 - 2 < y < cross_y1 + 2):
                    static.extend(tree(rng, inner - side * 0.8, y))
                y += rng.uniform(9.0, 20.0)
        # wall / fence / hedge along the property line
        barrier = rng.choice(["none", "wall", "fence", "hedge"], p=[0.4, 0.2, 0.2, 0.2])
        bx = inner + side * (verge + 0.15)
        if barrier != "none":
            bh = {"wall": rng.uniform(0.8, 2.5), "fence": rng.uniform(1.0, 1.8),
                  "hedge": rng.uniform(0.8, 1.6)}[barrier]
            ya = rng.uniform(-20.0, 20.0)
            yb = ya + rng.uniform(20.0, 120.0)
            for a_, b_ in gaps(ya, yb):
                if barrier == "wall":
                    p = Prim(BOX, (bx, (a_ + b_) / 2, bh / 2), (0.12, (b_ - a_) / 2, bh / 2),
                             sc.M_WALL, L.WALL, _c(rng, _FACADES, 0.1), tex_seed=_seed(rng),
                             params=(rng.uniform(1.5, 4.0), 0, 0, 0), casts_shadow=True)
                elif barrier == "fence":
                    p = Prim(BOX, (bx, (a_ + b_) / 2, bh / 2), (0.03, (b_ - a_) / 2, bh / 2),
                             sc.M_FENCE, L.FENCE, _c(rng, [(0.5, 0.4, 0.3), (0.35, 0.38, 0.4)]),
                             (0.12, 0.12, 0.1), tex_seed=_seed(rng),
                             params=(rng.uniform(0.1, 0.25), 0, 0, 0))
                else:
                    green = _c(rng, [(0.2, 0.38, 0.12), (0.24, 0.34, 0.14)], 0.1)
                    p = Prim(BOX, (bx + side * 0.4, (a_ + b_) / 2, bh / 2),
                             (0.45, (b_ - a_) / 2, bh / 2), sc.M_FOLIAGE, L.VEGETATION, green,
                             tuple(c * 0.35 for c in green), tex_seed=_seed(rng))
                static.append(p)
        # buildings (or a park with trees) behind
        park = rng.random() < 0.15
        bline = inner + side * (verge + rng.uniform(0.3, 3.0))
        y = Y_MIN
        while y < Y_MAX:
            width = rng.uniform(8.0, 30.0)
            ya, yb = y, min(y + width, Y_MAX)
            y = yb + (rng.uniform(1.0, 8.0) if rng.random() < 0.3 else 0.0)
            for a_, b_ in gaps(ya, yb):
                if b_ - a_ < 2.0:
                    continue
                if park:
                    for ty in np.arange(a_ + 3.0, b_, 9.0):
                        static.extend(tree(rng, bline + side * rng.uniform(2.0, 8.0), float(ty)))
                    continue
                depth = rng.uniform(8.0, 16.0)
                height = rng.uniform(5.0, 26.0)
                setback = rng.uniform(0.0, 2.5) if rng.random() < 0.4 else 0.0
                x_in = bline + side * setback
                static.append(Prim(
                    BOX, (x_in + side * depth / 2, (a_ + b_) / 2, height / 2),
                    (depth / 2, (b_ - a_) / 2, height / 2), sc.M_BUILDING, L.BUILDING,
                    _c(rng, _FACADES, 0.1),
                    _c(rng, [(0.12, 0.15, 0.2), (0.2, 0.24, 0.3), (0.08, 0.1, 0.12)]),
                    tex_seed=_seed(rng),
                    params=(rng.uniform(2.2, 4.0), rng.uniform(2.8, 3.5), rng.uniform(0.35, 0.6),
                            float(rng.random() < 0.3)), casts_shadow=True))
        # parked cars in the parking lane
        if (park_r if side > 0 else park_l):
            px = edge - side * 1.1
            y = rng.uniform(-15.0, 5.0)
            while y < 120.0:
                free = not (has_cross and cross_y0 - 6 < y < cross_y1 + 3)
                if free and rng.random() < 0.8:
                    prims = car(rng) if rng.random() < 0.93 else truck(rng)
                    yaw = math.pi / 2 if rng.random() < 0.85 else -math.pi / 2
                    objects.append(SceneObject("parked", prims, Motion(
                        px + rng.uniform(-0.15, 0.15), y, yaw + rng.uniform(-0.05, 0.05))))
                y += rng.uniform(5.2, 9.0)
        # traffic lights at the crossing
        if has_cross:
            for ty, face_yaw in ((cross_y0 - 1.0, -math.pi / 2), (cross_y1 + 1.0, math.pi / 2)):
                tx_ = edge + side * 0.6
                th = rng.uniform(2.6, 3.4)
                static.append(Prim(BOX, (tx_, ty, th / 2), (0.07, 0.07, th / 2), sc.M_POLE,
                                   L.POLE, (0.25, 0.27, 0.25), tex_seed=_seed(rng)))
                static.append(Prim(BOX, (tx_, ty + 0.16 * math.sin(face_yaw), th + 0.45),
                                   (0.09, 0.16, 0.45), sc.M_TLIGHT, L.TRAFFIC_LIGHT,
                                   (0.1, 0.1, 0.1), yaw=face_yaw, tex_seed=_seed(rng),
                                   params=(float(rng.integers(3)), 0, 0, 0)))

    # ego trajectory
    ego_lane = int(rng.integers(n_right))
    ego_x = (ego_lane + 0.5) * lw + rng.uniform(-0.3, 0.3)
    speed = 0.0 if rng.random() < 0.06 else float(rng.uniform(0.0, 20.0))
    ego = sc.EgoMotion(x0=ego_x, y0=0.0, yaw0=float(rng.normal(0.0, 0.02)), speed=speed,
                       yaw_rate=float(rng.normal(0.0, 0.06)) * (1.0 if speed > 0 else 0.0),
                       pitch0=float(rng.normal(0.0, 0.012)),
                       pitch_amp=float(rng.uniform(0.0, 0.006)),
                       pitch_freq=float(rng.uniform(0.5, 2.0)),
                       pitch_phase=float(rng.uniform(0, 2 * math.pi)))

    def vehicle() -> tuple[list[Prim], float]:
        r = rng.random()
        if r < 0.1:
            return truck(rng), 8.0
        if r < 0.17:
            return bus(rng), 11.0
        return car(rng), 4.5

    # same-direction traffic in the right lanes
    for lane in range(n_right):
        y = rng.uniform(8.0, 25.0) if lane == ego_lane else rng.uniform(-12.0, 20.0)
        while y < 150.0:
            prims, length = vehicle()
            # never slower than us in our own lane, so sequences never run into it
            v = speed + rng.uniform(0.0, 5.0) if lane == ego_lane else \
                float(rng.uniform(0.0, 22.0))
            objects.append(SceneObject("vehicle", prims, Motion(
                (lane + 0.5) * lw + rng.uniform(-0.3, 0.3), y,
                math.pi / 2 + rng.uniform(-0.02, 0.02), v)))
            y += length + rng.uniform(6.0, 40.0)
    # oncoming traffic
    for lane in range(n_left):
        y = rng.uniform(5.0, 30.0)
        while y < 200.0:
            prims, length = vehicle()
            objects.append(SceneObject("vehicle", prims, Motion(
                -(lane + 0.5) * lw + rng.uniform(-0.3, 0.3), y,
                -math.pi / 2 + rng.uniform(-0.02, 0.02), float(rng.uniform(4.0, 18.0)))))
            y += length + rng.uniform(8.0, 50.0)
    # crossing and turning traffic at the intersection
    if has_cross:
        cy = (cross_y0 + cross_y1) / 2
        for _ in range(int(rng.integers(1, 4))):
            d = 1.0 if rng.random() < 0.5 else -1.0
            prims, _len = vehicle()
            lane_off = -d * rng.uniform(1.2, 2.5)
            objects.append(SceneObject("vehicle", prims, Motion(
                float(-d * rng.uniform(5.0, 25.0)), cy + lane_off,
                0.0 if d > 0 else math.pi, float(rng.uniform(4.0, 12.0)))))
        if rng.random() < 0.7:  # a car turning from the crossing into our street (oncoming)
            v = float(rng.uniform(3.0, 7.0))
            objects.append(SceneObject("vehicle", car(rng), Motion(
                float(rng.uniform(4.0, 10.0)), cross_y0 + 2.0, math.pi + rng.uniform(-0.3, 0.3),
                v, -v / rng.uniform(6.0, 12.0))))
    # pedestrians on the sidewalks (and on the zebra crossing)
    for _ in range(int(rng.integers(0, 9))):
        side = 1 if rng.random() < 0.5 else -1
        edge = road_right if side > 0 else road_left
        x = edge + side * rng.uniform(0.8, 1.8)
        heading = math.pi / 2 if rng.random() < 0.5 else -math.pi / 2
        objects.append(SceneObject("person", pedestrian(rng), Motion(
            x, float(rng.uniform(4.0, 60.0)), heading + rng.uniform(-0.1, 0.1),
            float(rng.uniform(0.0, 1.8)) if rng.random() < 0.8 else 0.0)))
    if ground.zebra and rng.random() < 0.7:
        objects.append(SceneObject("person", pedestrian(rng), Motion(
            float(rng.uniform(road_left, road_right)), cross_y0 - 2.5,
            0.0 if rng.random() < 0.5 else math.pi, float(rng.uniform(0.8, 1.6)))))
    for _ in range(int(rng.choice([0, 0, 1, 2]))):
        objects.append(SceneObject("cyclist", cyclist(rng), Motion(
            road_right - (2.6 if park_r else 0.6), float(rng.uniform(5.0, 60.0)),
            math.pi / 2, float(rng.uniform(3.0, 7.0)))))

    elev = math.radians(rng.uniform(20.0, 65.0))
    azim = rng.uniform(0.0, 2.0 * math.pi)
    sun = (math.cos(elev) * math.cos(azim), math.cos(elev) * math.sin(azim), math.sin(elev))
    sky_top = _c(rng, [(0.30, 0.50, 0.85), (0.45, 0.60, 0.80), (0.60, 0.65, 0.72)], 0.05)
    sc_ = sc.Scene(
        objects=[SceneObject("static", static), *objects], ground=ground, ego=ego, sun=sun,
        ambient=float(rng.uniform(0.3, 0.6)), sky_seed=_seed(rng), sky_top=sky_top,
        sky_horizon=_c(rng, [(0.80, 0.84, 0.90), (0.85, 0.85, 0.85)], 0.04),
        cloudiness=float(rng.uniform(0.0, 1.0)), seed=seed)
    return sc_
