"""Generator 1's random street: one seed -> one Scene (road, sidewalks, buildings,
vegetation, poles, signs, traffic lights, parked and moving vehicles, pedestrians, cyclists,
sun, sky, ego trajectory); the object shapes (`car`, `truck`, ...) it places.

All randomness comes from one `numpy.random.Generator(PCG64(seed))` created here; nothing
reads the global RNG, the clock or `hash()`, so a seed always gives the same scene.
`street_scene` draws in a fixed order (road, each side, ego, traffic, people, sky): a new
draw goes after the existing ones, or every seed's street changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from semarflow_core import labels as L

from . import scene as sc
from .scene import BOX, Motion, Prim, SceneObject
from .shapes import (
    FACADES,
    SIGN_COLORS,
    bus,
    car,
    cyclist,
    draw_seed,
    pedestrian,
    pick_color,
    tree,
    truck,
)

Y_MIN, Y_MAX = -30.0, 260.0  # extent of the street along y (metres)


@dataclass(frozen=True)
class _Street:
    """The cross-section drawn first (lanes, parking lanes, the crossing street), which every
    later step of `street_scene` places its things along."""

    lane_width: float
    n_right: int
    n_left: int
    park_right: bool
    park_left: bool
    ground: sc.GroundLayout

    def edge(self, side: int) -> float:
        """The kerb's x on `side` (+1 right, -1 left)."""
        return self.ground.road_right if side > 0 else self.ground.road_left

    def parking(self, side: int) -> bool:
        return self.park_right if side > 0 else self.park_left

    def near_crossing(self, y: float, before: float, after: float) -> bool:
        """Whether y lies within [cross_y0 - before, cross_y1 + after] of the crossing."""
        g = self.ground
        return g.has_crossing and g.cross_y0 - before < y < g.cross_y1 + after

    def gaps(self, y0: float, y1: float) -> list[tuple[float, float]]:
        """[y0, y1] minus the crossing street."""
        g = self.ground
        if not g.has_crossing:
            return [(y0, y1)]
        out = []
        if g.cross_y0 > y0:
            out.append((y0, min(y1, g.cross_y0)))
        if g.cross_y1 < y1:
            out.append((max(y0, g.cross_y1), y1))
        return out


def _street(rng: np.random.Generator) -> _Street:
    """Lanes, parking lanes, markings and the crossing street (the first draws of a seed)."""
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
        asphalt=pick_color(rng, [(0.30, 0.30, 0.31), (0.38, 0.37, 0.36), (0.25, 0.25, 0.27)], 0.05),
        terrain=pick_color(rng, [(0.30, 0.38, 0.18), (0.36, 0.36, 0.22), (0.26, 0.34, 0.16)], 0.1),
        tex_seed=draw_seed(rng), zebra=has_cross and rng.random() < 0.7)
    return _Street(lw, n_right, n_left, park_r, park_l, ground)


def _sidewalk(rng: np.random.Generator, st: _Street, side: int, pave_col, kerb_col
              ) -> tuple[list[Prim], float, float]:
    """The raised sidewalk slab of one side; returns it, its outer x and the verge width
    behind it (0 = none)."""
    edge = st.edge(side)
    sw = rng.uniform(1.8, 4.5)
    swh = rng.uniform(0.1, 0.18)
    verge = rng.uniform(1.0, 4.0) if rng.random() < 0.45 else 0.0
    tile = rng.uniform(0.3, 0.8)
    prims = [Prim(BOX, (edge + side * sw / 2, (ya + yb) / 2, swh / 2),
                  (sw / 2, (yb - ya) / 2, swh / 2), sc.M_SIDEWALK, L.SIDEWALK,
                  pave_col, kerb_col, tex_seed=draw_seed(rng), params=(tile, 0, 0, 0))
             for ya, yb in st.gaps(Y_MIN, Y_MAX)]
    return prims, edge + side * sw, verge


def _poles(rng: np.random.Generator, st: _Street, side: int) -> list[Prim]:
    """Street lights and sign poles on the sidewalk near the kerb."""
    edge, out = st.edge(side), []
    y = rng.uniform(-10.0, 15.0)
    while y < 200.0:
        if not st.near_crossing(y, 1, 1):
            px = edge + side * rng.uniform(0.4, 0.8)
            ph = rng.uniform(5.0, 8.0)
            pr = rng.uniform(0.07, 0.12)
            pole_col = pick_color(rng, [(0.45, 0.47, 0.5), (0.3, 0.32, 0.3), (0.6, 0.6, 0.6)])
            if rng.random() < 0.55:
                out.append(Prim(BOX, (px, y, ph / 2), (pr, pr, ph / 2), sc.M_POLE,
                                L.POLE, pole_col, tex_seed=draw_seed(rng)))
                out.append(Prim(BOX, (px - side * 0.7, y, ph - 0.1), (0.75, 0.05, 0.05),
                                sc.M_POLE, L.POLE, pole_col, tex_seed=draw_seed(rng)))
            else:
                sh = rng.uniform(2.2, 3.0)
                out.append(Prim(BOX, (px, y, sh / 2), (0.05, 0.05, sh / 2), sc.M_POLE,
                                L.POLE, pole_col, tex_seed=draw_seed(rng)))
                a, b = SIGN_COLORS[int(rng.integers(len(SIGN_COLORS)))]
                r = rng.uniform(0.3, 0.45)
                out.append(Prim(BOX, (px, y - 0.07, sh + r * 0.9), (0.02, r, r),
                                sc.M_SIGN, L.TRAFFIC_SIGN, a, b, yaw=-math.pi / 2,
                                tex_seed=draw_seed(rng)))
        y += rng.uniform(12.0, 35.0)
    return out


def _roadside_trees(rng: np.random.Generator, st: _Street, side: int, inner: float,
                    verge: float) -> list[Prim]:
    """Trees on the terrain verge, or (without a verge) sometimes on the sidewalk."""
    out: list[Prim] = []
    if verge > 0:
        y = rng.uniform(-20.0, 0.0)
        while y < 200.0:
            if not st.near_crossing(y, 2, 2):
                out.extend(tree(rng, inner + side * verge / 2, y))
            y += rng.uniform(7.0, 16.0)
    elif rng.random() < 0.4:
        y = rng.uniform(-20.0, 0.0)
        while y < 200.0:
            if not st.near_crossing(y, 2, 2):
                out.extend(tree(rng, inner - side * 0.8, y))
            y += rng.uniform(9.0, 20.0)
    return out


def _barrier(rng: np.random.Generator, st: _Street, side: int, bx: float) -> list[Prim]:
    """A wall, fence or hedge (or nothing) along the property line at x = bx."""
    barrier = rng.choice(["none", "wall", "fence", "hedge"], p=[0.4, 0.2, 0.2, 0.2])
    if barrier == "none":
        return []
    bh = {"wall": rng.uniform(0.8, 2.5), "fence": rng.uniform(1.0, 1.8),
          "hedge": rng.uniform(0.8, 1.6)}[barrier]
    ya = rng.uniform(-20.0, 20.0)
    yb = ya + rng.uniform(20.0, 120.0)
    out = []
    for a_, b_ in st.gaps(ya, yb):
        if barrier == "wall":
            p = Prim(BOX, (bx, (a_ + b_) / 2, bh / 2), (0.12, (b_ - a_) / 2, bh / 2),
                     sc.M_WALL, L.WALL, pick_color(rng, FACADES, 0.1), tex_seed=draw_seed(rng),
                     params=(rng.uniform(1.5, 4.0), 0, 0, 0), casts_shadow=True)
        elif barrier == "fence":
            p = Prim(BOX, (bx, (a_ + b_) / 2, bh / 2), (0.03, (b_ - a_) / 2, bh / 2),
                     sc.M_FENCE, L.FENCE, pick_color(rng, [(0.5, 0.4, 0.3), (0.35, 0.38, 0.4)]),
                     (0.12, 0.12, 0.1), tex_seed=draw_seed(rng),
                     params=(rng.uniform(0.1, 0.25), 0, 0, 0))
        else:
            green = pick_color(rng, [(0.2, 0.38, 0.12), (0.24, 0.34, 0.14)], 0.1)
            p = Prim(BOX, (bx + side * 0.4, (a_ + b_) / 2, bh / 2),
                     (0.45, (b_ - a_) / 2, bh / 2), sc.M_FOLIAGE, L.VEGETATION, green,
                     tuple(c * 0.35 for c in green), tex_seed=draw_seed(rng))
        out.append(p)
    return out


def _building(rng: np.random.Generator, side: int, bline: float, a_: float, b_: float
              ) -> Prim:
    """One building between y = a_ and b_ behind the building line."""
    depth = rng.uniform(8.0, 16.0)
    height = rng.uniform(5.0, 26.0)
    setback = rng.uniform(0.0, 2.5) if rng.random() < 0.4 else 0.0
    x_in = bline + side * setback
    return Prim(
        BOX, (x_in + side * depth / 2, (a_ + b_) / 2, height / 2),
        (depth / 2, (b_ - a_) / 2, height / 2), sc.M_BUILDING, L.BUILDING,
        pick_color(rng, FACADES, 0.1),
        pick_color(rng, [(0.12, 0.15, 0.2), (0.2, 0.24, 0.3), (0.08, 0.1, 0.12)]),
        tex_seed=draw_seed(rng),
        params=(rng.uniform(2.2, 4.0), rng.uniform(2.8, 3.5), rng.uniform(0.35, 0.6),
                float(rng.random() < 0.3)), casts_shadow=True)


def _buildings(rng: np.random.Generator, st: _Street, side: int, inner: float,
               verge: float) -> list[Prim]:
    """The row of buildings behind the sidewalk (or, in 15 % of sides, a park of trees)."""
    park = rng.random() < 0.15
    bline = inner + side * (verge + rng.uniform(0.3, 3.0))
    out: list[Prim] = []
    y = Y_MIN
    while y < Y_MAX:
        width = rng.uniform(8.0, 30.0)
        ya, yb = y, min(y + width, Y_MAX)
        y = yb + (rng.uniform(1.0, 8.0) if rng.random() < 0.3 else 0.0)
        for a_, b_ in st.gaps(ya, yb):
            if b_ - a_ < 2.0:
                continue
            if park:
                for ty in np.arange(a_ + 3.0, b_, 9.0):
                    out.extend(tree(rng, bline + side * rng.uniform(2.0, 8.0), float(ty)))
                continue
            out.append(_building(rng, side, bline, a_, b_))
    return out


def _parked(rng: np.random.Generator, st: _Street, side: int) -> list[SceneObject]:
    """Parked cars (and a few trucks) in the parking lane of `side`, if it has one."""
    if not st.parking(side):
        return []
    px = st.edge(side) - side * 1.1
    out = []
    y = rng.uniform(-15.0, 5.0)
    while y < 120.0:
        free = not st.near_crossing(y, 6, 3)
        if free and rng.random() < 0.8:
            prims = car(rng) if rng.random() < 0.93 else truck(rng)
            yaw = math.pi / 2 if rng.random() < 0.85 else -math.pi / 2
            out.append(SceneObject("parked", prims, Motion(
                px + rng.uniform(-0.15, 0.15), y, yaw + rng.uniform(-0.05, 0.05))))
        y += rng.uniform(5.2, 9.0)
    return out


def _traffic_lights(rng: np.random.Generator, st: _Street, side: int) -> list[Prim]:
    """A traffic light on each corner of the crossing on `side` (none without a crossing)."""
    g = st.ground
    if not g.has_crossing:
        return []
    out = []
    for ty, face_yaw in ((g.cross_y0 - 1.0, -math.pi / 2), (g.cross_y1 + 1.0, math.pi / 2)):
        tx_ = st.edge(side) + side * 0.6
        th = rng.uniform(2.6, 3.4)
        out.append(Prim(BOX, (tx_, ty, th / 2), (0.07, 0.07, th / 2), sc.M_POLE,
                        L.POLE, (0.25, 0.27, 0.25), tex_seed=draw_seed(rng)))
        out.append(Prim(BOX, (tx_, ty + 0.16 * math.sin(face_yaw), th + 0.45),
                        (0.09, 0.16, 0.45), sc.M_TLIGHT, L.TRAFFIC_LIGHT,
                        (0.1, 0.1, 0.1), yaw=face_yaw, tex_seed=draw_seed(rng),
                        params=(float(rng.integers(3)), 0, 0, 0)))
    return out


def _roadside(rng: np.random.Generator, st: _Street, side: int, pave_col, kerb_col
              ) -> tuple[list[Prim], list[SceneObject]]:
    """Everything beside the road on `side`: sidewalk, poles, trees, barrier, buildings,
    parked cars and traffic lights (static prims, parked objects), in this draw order."""
    static, inner, verge = _sidewalk(rng, st, side, pave_col, kerb_col)
    static += _poles(rng, st, side)
    static += _roadside_trees(rng, st, side, inner, verge)
    static += _barrier(rng, st, side, inner + side * (verge + 0.15))
    static += _buildings(rng, st, side, inner, verge)
    parked = _parked(rng, st, side)
    static += _traffic_lights(rng, st, side)
    return static, parked


def _ego(rng: np.random.Generator, st: _Street) -> tuple[sc.EgoMotion, int]:
    """The camera's lane and trajectory (6 % of scenes stand still)."""
    lw = st.lane_width
    ego_lane = int(rng.integers(st.n_right))
    ego_x = (ego_lane + 0.5) * lw + rng.uniform(-0.3, 0.3)
    speed = 0.0 if rng.random() < 0.06 else float(rng.uniform(0.0, 20.0))
    ego = sc.EgoMotion(x0=ego_x, y0=0.0, yaw0=float(rng.normal(0.0, 0.02)), speed=speed,
                       yaw_rate=float(rng.normal(0.0, 0.06)) * (1.0 if speed > 0 else 0.0),
                       pitch0=float(rng.normal(0.0, 0.012)),
                       pitch_amp=float(rng.uniform(0.0, 0.006)),
                       pitch_freq=float(rng.uniform(0.5, 2.0)),
                       pitch_phase=float(rng.uniform(0, 2 * math.pi)))
    return ego, ego_lane


def _vehicle(rng: np.random.Generator) -> tuple[list[Prim], float]:
    """A moving vehicle's shape and the gap (m) it keeps: mostly cars, some trucks, buses."""
    r = rng.random()
    if r < 0.1:
        return truck(rng), 8.0
    if r < 0.17:
        return bus(rng), 11.0
    return car(rng), 4.5


def _lane_traffic(rng: np.random.Generator, st: _Street, ego_lane: int, speed: float
                  ) -> list[SceneObject]:
    """Same-direction traffic in the right lanes, then oncoming traffic in the left ones."""
    lw, out = st.lane_width, []
    for lane in range(st.n_right):
        y = rng.uniform(8.0, 25.0) if lane == ego_lane else rng.uniform(-12.0, 20.0)
        while y < 150.0:
            prims, length = _vehicle(rng)
            # never slower than us in our own lane, so sequences never run into it
            v = speed + rng.uniform(0.0, 5.0) if lane == ego_lane else \
                float(rng.uniform(0.0, 22.0))
            out.append(SceneObject("vehicle", prims, Motion(
                (lane + 0.5) * lw + rng.uniform(-0.3, 0.3), y,
                math.pi / 2 + rng.uniform(-0.02, 0.02), v)))
            y += length + rng.uniform(6.0, 40.0)
    for lane in range(st.n_left):
        y = rng.uniform(5.0, 30.0)
        while y < 200.0:
            prims, length = _vehicle(rng)
            out.append(SceneObject("vehicle", prims, Motion(
                -(lane + 0.5) * lw + rng.uniform(-0.3, 0.3), y,
                -math.pi / 2 + rng.uniform(-0.02, 0.02), float(rng.uniform(4.0, 18.0)))))
            y += length + rng.uniform(8.0, 50.0)
    return out


def _crossing_traffic(rng: np.random.Generator, st: _Street) -> list[SceneObject]:
    """Crossing traffic at the intersection and a car turning into our street (oncoming)."""
    g = st.ground
    if not g.has_crossing:
        return []
    out = []
    cy = (g.cross_y0 + g.cross_y1) / 2
    for _ in range(int(rng.integers(1, 4))):
        d = 1.0 if rng.random() < 0.5 else -1.0
        prims, _len = _vehicle(rng)
        lane_off = -d * rng.uniform(1.2, 2.5)
        out.append(SceneObject("vehicle", prims, Motion(
            float(-d * rng.uniform(5.0, 25.0)), cy + lane_off,
            0.0 if d > 0 else math.pi, float(rng.uniform(4.0, 12.0)))))
    if rng.random() < 0.7:
        v = float(rng.uniform(3.0, 7.0))
        out.append(SceneObject("vehicle", car(rng), Motion(
            float(rng.uniform(4.0, 10.0)), g.cross_y0 + 2.0, math.pi + rng.uniform(-0.3, 0.3),
            v, -v / rng.uniform(6.0, 12.0))))
    return out


def _people(rng: np.random.Generator, st: _Street) -> list[SceneObject]:
    """Pedestrians on the sidewalks and the zebra crossing, cyclists in the right lane."""
    g, out = st.ground, []
    for _ in range(int(rng.integers(0, 9))):
        side = 1 if rng.random() < 0.5 else -1
        x = st.edge(side) + side * rng.uniform(0.8, 1.8)
        heading = math.pi / 2 if rng.random() < 0.5 else -math.pi / 2
        out.append(SceneObject("person", pedestrian(rng), Motion(
            x, float(rng.uniform(4.0, 60.0)), heading + rng.uniform(-0.1, 0.1),
            float(rng.uniform(0.0, 1.8)) if rng.random() < 0.8 else 0.0)))
    if g.zebra and rng.random() < 0.7:
        out.append(SceneObject("person", pedestrian(rng), Motion(
            float(rng.uniform(g.road_left, g.road_right)), g.cross_y0 - 2.5,
            0.0 if rng.random() < 0.5 else math.pi, float(rng.uniform(0.8, 1.6)))))
    for _ in range(int(rng.choice([0, 0, 1, 2]))):
        out.append(SceneObject("cyclist", cyclist(rng), Motion(
            g.road_right - (2.6 if st.park_right else 0.6), float(rng.uniform(5.0, 60.0)),
            math.pi / 2, float(rng.uniform(3.0, 7.0)))))
    return out


def _sky(rng: np.random.Generator) -> dict:
    """Sun (elevation 20-65 degrees), ambient level and sky: the Scene's light fields."""
    elev = math.radians(rng.uniform(20.0, 65.0))
    azim = rng.uniform(0.0, 2.0 * math.pi)
    sun = (math.cos(elev) * math.cos(azim), math.cos(elev) * math.sin(azim), math.sin(elev))
    sky_top = pick_color(rng, [(0.30, 0.50, 0.85), (0.45, 0.60, 0.80), (0.60, 0.65, 0.72)], 0.05)
    return {"sun": sun, "ambient": float(rng.uniform(0.3, 0.6)), "sky_seed": draw_seed(rng),
            "sky_top": sky_top,
            "sky_horizon": pick_color(rng, [(0.80, 0.84, 0.90), (0.85, 0.85, 0.85)], 0.04),
            "cloudiness": float(rng.uniform(0.0, 1.0))}


def street_scene(seed: int) -> sc.Scene:
    """Generator 1's street of `seed` (a non-negative integer; deterministic): the road,
    then each side (right, left), the ego camera, traffic, people and the sky, drawn in
    this order from one `Generator(PCG64(seed))` (the order is what keeps a seed's scene)."""
    rng = np.random.Generator(np.random.PCG64(int(seed)))
    st = _street(rng)
    kerb_col = pick_color(rng, [(0.62, 0.62, 0.6), (0.7, 0.68, 0.64)])
    pave_col = pick_color(rng, [(0.55, 0.52, 0.5), (0.62, 0.58, 0.52), (0.5, 0.5, 0.52),
                        (0.58, 0.45, 0.40)])
    static: list[Prim] = []
    objects: list[SceneObject] = []
    for side in (1, -1):
        prims, parked = _roadside(rng, st, side, pave_col, kerb_col)
        static += prims
        objects += parked
    ego, ego_lane = _ego(rng, st)
    objects += _lane_traffic(rng, st, ego_lane, ego.speed)
    objects += _crossing_traffic(rng, st)
    objects += _people(rng, st)
    return sc.Scene(objects=[SceneObject("static", static), *objects], ground=st.ground,
                    ego=ego, seed=seed, **_sky(rng))
