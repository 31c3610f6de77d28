"""What generator 2 adds to a street: a generator-1 street, then more realism from a
second RNG.

`enrich(scene, seed)` takes the street `layout.street_scene` builds (whose random draws
are left untouched, so generator 1 stays byte-identical) and, from its own
`Generator(PCG64([seed, 2]))`, adds what real driving frames have and generator 1 lacks:

- per-scene facade palettes (old town, brick, modern, suburban);
- thin structures: sign posts (2.5-4.5 cm) with one or two signs, bollard rows, railings
  built from real posts and rails (see-through, class fence), young trees with thin trunks;
  poles, trunks and signs cast shadows;
- articulated pedestrians (torso, head, two legs, two arms, sometimes a backpack) standing,
  walking along and crossing the road at many distances; cyclists with wheels and
  motorcyclists, also oncoming;
- ego motion of a car on a real road: stronger pitch oscillation, roll oscillation,
  vertical bounce, more yaw-rate variety;
- light: sun elevation 8-70 degrees with a warm low sun, overcast scenes (bright ambient,
  weak shadows, grey sky), sun and sky-light colours, aerial haze.

Everything added is rigid geometry with planar motion, so the ground truth stays exact.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from semarflow_core import labels as L

from . import scene as sc
from .scene import BOX, ELLIPSOID, Motion, Prim, SceneObject
from .shapes import draw_seed as _seed
from .shapes import pick_color

_PALETTES = {
    "old_town": [(0.85, 0.70, 0.45), (0.90, 0.84, 0.70), (0.72, 0.38, 0.28), (0.88, 0.66, 0.60),
                 (0.93, 0.80, 0.55), (0.70, 0.62, 0.48)],
    "brick": [(0.55, 0.25, 0.18), (0.62, 0.33, 0.24), (0.45, 0.22, 0.17), (0.70, 0.45, 0.32),
              (0.50, 0.35, 0.28)],
    "modern": [(0.92, 0.92, 0.90), (0.60, 0.62, 0.64), (0.25, 0.26, 0.28), (0.78, 0.76, 0.72),
               (0.45, 0.50, 0.55)],
    "suburban": [(0.86, 0.82, 0.68), (0.92, 0.88, 0.72), (0.70, 0.74, 0.66), (0.80, 0.72, 0.60),
                 (0.95, 0.93, 0.88)],
}
_CLOTHES = [(0.12, 0.12, 0.14), (0.60, 0.10, 0.10), (0.18, 0.28, 0.55), (0.82, 0.80, 0.74),
            (0.30, 0.45, 0.25), (0.72, 0.55, 0.30), (0.45, 0.20, 0.45), (0.25, 0.30, 0.38),
            (0.85, 0.60, 0.15), (0.50, 0.50, 0.52)]
_SKIN = [(0.85, 0.65, 0.50), (0.60, 0.42, 0.30), (0.40, 0.27, 0.18), (0.92, 0.75, 0.62)]
_METAL = [(0.45, 0.47, 0.50), (0.30, 0.32, 0.30), (0.62, 0.62, 0.60), (0.20, 0.30, 0.22),
          (0.55, 0.50, 0.20)]
_SIGNS = [((0.80, 0.08, 0.08), (0.95, 0.95, 0.95)), ((0.10, 0.25, 0.70), (0.95, 0.95, 0.95)),
          ((0.95, 0.80, 0.10), (0.10, 0.10, 0.10)), ((0.95, 0.95, 0.95), (0.80, 0.08, 0.08)),
          ((0.10, 0.45, 0.20), (0.95, 0.95, 0.95)), ((0.95, 0.95, 0.95), (0.10, 0.10, 0.10))]
_VEHICLE_COLORS = [(0.75, 0.75, 0.78), (0.08, 0.08, 0.09), (0.92, 0.92, 0.93),
                   (0.55, 0.05, 0.05), (0.10, 0.18, 0.45), (0.80, 0.62, 0.15)]


def _c(rng: np.random.Generator, palette, jitter: float = 0.08) -> tuple[float, float, float]:
    return pick_color(rng, palette, jitter)


def _sidewalks(scene: sc.Scene) -> dict[int, tuple[float, float, float]]:
    """Per side (+1 right, -1 left): kerb x, outer x of the sidewalk, its height."""
    out: dict[int, tuple[float, float, float]] = {}
    g = scene.ground
    for p in scene.objects[0].prims:
        if p.material != sc.M_SIDEWALK:
            continue
        side = 1 if p.center[0] > 0 else -1
        edge = g.road_right if side > 0 else g.road_left
        out[side] = (edge, edge + side * 2 * p.half[0], 2 * p.half[2])
    return out


def _free(scene: sc.Scene, y: float, margin: float) -> bool:
    g = scene.ground
    return not (g.has_crossing and g.cross_y0 - margin < y < g.cross_y1 + margin)


# ------------------------------------------------------------------------ object shapes
def pedestrian(rng: np.random.Generator) -> list[Prim]:
    """A person with legs and arms apart (x forward); origin on the ground."""
    h = rng.uniform(1.5, 1.95)
    top, legs, skin = _c(rng, _CLOTHES), _c(rng, _CLOTHES), _c(rng, _SKIN)
    leg_h = 0.47 * h
    torso_h = 0.33 * h
    stride = rng.uniform(0.0, 0.25)  # legs apart front/back (a frozen walking pose)
    prims = []
    for sgn in (1, -1):
        prims.append(Prim(ELLIPSOID, (sgn * stride / 2, sgn * 0.09, leg_h / 2),
                          (0.075, 0.07, leg_h / 2 + 0.03), sc.M_CLOTH, L.PERSON, legs, legs,
                          tex_seed=_seed(rng)))
        prims.append(Prim(ELLIPSOID, (-sgn * stride / 3, sgn * 0.25, leg_h + torso_h * 0.45),
                          (0.05, 0.05, torso_h * 0.48), sc.M_CLOTH, L.PERSON, top, top,
                          tex_seed=_seed(rng)))
    prims.append(Prim(ELLIPSOID, (0.0, 0.0, leg_h + torso_h / 2), (0.14, 0.21, torso_h / 2 + 0.03),
                      sc.M_CLOTH, L.PERSON, top, top, tex_seed=_seed(rng), casts_shadow=True))
    prims.append(Prim(ELLIPSOID, (0.02, 0.0, h - 0.11), (0.1, 0.09, 0.12), sc.M_SKIN, L.PERSON,
                      skin, tex_seed=_seed(rng)))
    if rng.random() < 0.3:  # backpack
        prims.append(Prim(BOX, (-0.2, 0.0, leg_h + torso_h * 0.55), (0.08, 0.15, 0.2),
                          sc.M_CLOTH, L.PERSON, _c(rng, _CLOTHES), _c(rng, _CLOTHES),
                          tex_seed=_seed(rng)))
    return prims


def two_wheeler(rng: np.random.Generator, motor: bool) -> list[Prim]:
    """A bicycle (or motorcycle) with its rider: two wheel discs, a frame, the rider."""
    r = rng.uniform(0.32, 0.36) if not motor else rng.uniform(0.3, 0.34)
    base = 0.55 if not motor else 0.7
    col = _c(rng, _VEHICLE_COLORS)
    cls = L.MOTORCYCLE if motor else L.BICYCLE
    tyre = (0.05, 0.05, 0.05)
    prims = [Prim(ELLIPSOID, (sgn * base, 0.0, r), (r, 0.025 if not motor else 0.06, r),
                  sc.M_BIKE, cls, tyre, tex_seed=_seed(rng), casts_shadow=True)
             for sgn in (1, -1)]
    if motor:
        prims.append(Prim(BOX, (0.0, 0.0, r + 0.25), (0.55, 0.17, 0.2), sc.M_CAR_BODY, cls,
                          col, (0.1, 0.1, 0.1), tex_seed=_seed(rng), params=(r + 0.05, 0, 0, 0),
                          casts_shadow=True))
    else:
        prims.append(Prim(BOX, (0.0, 0.0, r + 0.15), (base * 0.8, 0.02, 0.02), sc.M_BIKE, cls,
                          col, tex_seed=_seed(rng)))
        prims.append(Prim(BOX, (-0.15, 0.0, r + 0.1), (0.02, 0.02, 0.25), sc.M_BIKE, cls, col,
                          tex_seed=_seed(rng)))
    seat = r + (0.45 if not motor else 0.5)
    top, legs = _c(rng, _CLOTHES), _c(rng, _CLOTHES)
    for sgn in (1, -1):
        prims.append(Prim(ELLIPSOID, (0.1, sgn * 0.13, seat - 0.25), (0.2, 0.06, 0.3),
                          sc.M_CLOTH, L.RIDER, legs, legs, tex_seed=_seed(rng)))
    prims.append(Prim(ELLIPSOID, (0.0, 0.0, seat + 0.3), (0.22, 0.2, 0.35), sc.M_CLOTH, L.RIDER,
                      top, top, tex_seed=_seed(rng), casts_shadow=True))
    head_col = _c(rng, _VEHICLE_COLORS) if motor else _c(rng, _SKIN)
    prims.append(Prim(ELLIPSOID, (0.08, 0.0, seat + 0.78), (0.13, 0.12, 0.14),
                      sc.M_CAR_BODY if motor else sc.M_SKIN, L.RIDER, head_col,
                      tex_seed=_seed(rng)))
    return prims


def _sign_post(rng: np.random.Generator, x: float, y: float, side: int, z0: float
               ) -> list[Prim]:
    """A thin post (2.5-4.5 cm radius) with one or two signs facing the traffic."""
    h = rng.uniform(2.0, 3.2)
    r = rng.uniform(0.025, 0.045)
    col = _c(rng, _METAL, 0.05)
    out = [Prim(BOX, (x, y, z0 + h / 2), (r, r, h / 2), sc.M_POLE, L.POLE, col,
                tex_seed=_seed(rng), casts_shadow=True)]
    top = z0 + h
    for _ in range(int(rng.integers(1, 3))):
        a, b = _SIGNS[int(rng.integers(len(_SIGNS)))]
        hw, hh = rng.uniform(0.2, 0.45), rng.uniform(0.2, 0.4)
        if rng.random() < 0.3:  # a street-name plate across the post
            hw, hh = rng.uniform(0.4, 0.7), rng.uniform(0.1, 0.15)
        out.append(Prim(BOX, (x, y - r - 0.02, top - hh), (0.015, hw, hh), sc.M_SIGN,
                        L.TRAFFIC_SIGN, a, b, yaw=-math.pi / 2, tex_seed=_seed(rng),
                        casts_shadow=True))
        top -= 2 * hh + 0.08
    return out


def _railing(rng: np.random.Generator, x: float, ya: float, yb: float, z0: float
             ) -> list[Prim]:
    """Posts every 1.2-2.5 m and two rails (see-through; class fence)."""
    col = _c(rng, _METAL, 0.05)
    h = rng.uniform(0.85, 1.15)
    pr = rng.uniform(0.02, 0.035)
    step = rng.uniform(1.2, 2.5)
    seed = _seed(rng)
    out = []
    for y in np.arange(ya, yb + 1e-6, step):
        out.append(Prim(BOX, (x, float(y), z0 + h / 2), (pr, pr, h / 2), sc.M_POLE, L.FENCE, col,
                        tex_seed=seed))
    length = (yb - ya) / 2
    for zr, th in ((h - 0.02, 0.025), (h * 0.5, 0.015)):
        out.append(Prim(BOX, (x, (ya + yb) / 2, z0 + zr), (th, length, th), sc.M_POLE, L.FENCE,
                        col, tex_seed=seed + 1))
    return out


def _young_tree(rng: np.random.Generator, x: float, y: float, z0: float) -> list[Prim]:
    th = rng.uniform(1.8, 3.0)
    tw = rng.uniform(0.035, 0.07)
    r = rng.uniform(0.6, 1.3)
    green = _c(rng, [(0.22, 0.42, 0.12), (0.30, 0.46, 0.16), (0.35, 0.40, 0.12),
                     (0.18, 0.34, 0.12)], 0.15)
    return [Prim(BOX, (x, y, z0 + th / 2), (tw, tw, th / 2), sc.M_TRUNK, L.VEGETATION,
                 _c(rng, [(0.35, 0.25, 0.16), (0.28, 0.24, 0.2)]), tex_seed=_seed(rng),
                 casts_shadow=True),
            Prim(ELLIPSOID, (x, y, z0 + th + r * 0.7), (r, r * rng.uniform(0.8, 1.2),
                                                         r * rng.uniform(0.9, 1.4)),
                 sc.M_FOLIAGE, L.VEGETATION, green, tuple(c * 0.3 for c in green),
                 tex_seed=_seed(rng), casts_shadow=True)]


# ----------------------------------------------------------------------------- enrich
def _recolor(rng: np.random.Generator, prims: list[Prim]) -> list[Prim]:
    """Facades and walls in this scene's palettes; thin static things cast shadows."""
    names = sorted(_PALETTES)
    fam = [_PALETTES[names[int(i)]] for i in rng.choice(len(names), 2, replace=False)]
    out = []
    for p in prims:
        if p.material in (sc.M_BUILDING, sc.M_WALL):
            p = dataclasses.replace(p, color=_c(rng, fam[0] if rng.random() < 0.7 else fam[1]))
        elif p.material in (sc.M_POLE, sc.M_TRUNK, sc.M_SIGN, sc.M_TLIGHT):
            p = dataclasses.replace(p, casts_shadow=True)
        out.append(p)
    return out


def _thin_structures(rng: np.random.Generator, scene: sc.Scene) -> list[Prim]:
    out: list[Prim] = []
    walks = _sidewalks(scene)
    g = scene.ground
    for side, (edge, outer, swh) in sorted(walks.items()):
        # sign posts near the kerb
        y = rng.uniform(-5.0, 12.0)
        while y < 160.0:
            if _free(scene, y, 1.0):
                out += _sign_post(rng, edge + side * rng.uniform(0.25, 0.6), y, side, swh)
            y += rng.uniform(8.0, 25.0)
        # bollard rows
        for _ in range(int(rng.integers(0, 3))):
            y0 = rng.uniform(0.0, 80.0)
            step = rng.uniform(1.3, 3.0)
            r = rng.uniform(0.04, 0.08)
            bh = rng.uniform(0.7, 1.1)
            col = _c(rng, _METAL, 0.05)
            for k in range(int(rng.integers(4, 12))):
                yb = y0 + k * step
                if _free(scene, yb, 0.5):
                    out.append(Prim(BOX, (edge + side * 0.3, yb, swh + bh / 2), (r, r, bh / 2),
                                    sc.M_POLE, L.POLE, col, tex_seed=_seed(rng)))
        # a railing along the kerb or the back of the sidewalk
        if rng.random() < 0.45:
            ya = rng.uniform(-5.0, 60.0)
            yb = ya + rng.uniform(8.0, 35.0)
            xr = edge + side * 0.12 if rng.random() < 0.5 else outer - side * 0.15
            if not g.has_crossing or yb < g.cross_y0 - 1 or ya > g.cross_y1 + 1:
                out += _railing(rng, xr, ya, yb, swh)
        # young trees with thin trunks
        if rng.random() < 0.5:
            y = rng.uniform(-10.0, 10.0)
            xt = edge + side * rng.uniform(0.8, max(0.9, abs(outer - edge) - 0.5))
            while y < 150.0:
                if _free(scene, y, 2.0):
                    out += _young_tree(rng, xt, y, swh)
                y += rng.uniform(6.0, 14.0)
    # bollards on the crossing's corners
    if g.has_crossing and walks:
        for side, (edge, _outer, swh) in sorted(walks.items()):
            for yc in (g.cross_y0 - 0.6, g.cross_y1 + 0.6):
                for k in range(3):
                    out.append(Prim(BOX, (edge + side * (0.3 + 0.9 * k), yc, swh + 0.45),
                                    (0.05, 0.05, 0.45), sc.M_POLE, L.POLE, (0.25, 0.26, 0.27),
                                    tex_seed=_seed(rng)))
    return out


def _people(rng: np.random.Generator, scene: sc.Scene) -> list[SceneObject]:
    out: list[SceneObject] = []
    g = scene.ground
    walks = _sidewalks(scene)
    sides = sorted(walks) or [1]
    for _ in range(int(rng.integers(2, 12))):
        side = sides[int(rng.integers(len(sides)))]
        edge, outer, swh = walks.get(side, (g.road_right, g.road_right + 2.0, 0.0))
        x = edge + side * rng.uniform(0.5, max(0.6, abs(outer - edge) - 0.4))
        y = float(rng.uniform(3.0, 120.0) if rng.random() < 0.8 else rng.uniform(120.0, 200.0))
        heading = (math.pi / 2 if rng.random() < 0.5 else -math.pi / 2) + rng.normal(0, 0.15)
        v = float(rng.uniform(0.6, 2.0)) if rng.random() < 0.75 else 0.0
        if v == 0.0:
            heading = float(rng.uniform(0, 2 * math.pi))
        prims = [dataclasses.replace(p, center=(p.center[0], p.center[1], p.center[2] + swh))
                 for p in pedestrian(rng)]
        out.append(SceneObject("person", prims, Motion(x, y, heading, v)))
    # people crossing the road (not only on zebras)
    for _ in range(int(rng.choice([0, 0, 1, 1, 2]))):
        d = 1.0 if rng.random() < 0.5 else -1.0
        out.append(SceneObject("person", pedestrian(rng), Motion(
            float(rng.uniform(g.road_left, g.road_right)), float(rng.uniform(12.0, 70.0)),
            (0.0 if d > 0 else math.pi) + rng.normal(0, 0.3), float(rng.uniform(0.8, 1.8)))))
    # cyclists and motorcyclists on the road, both directions
    for _ in range(int(rng.choice([0, 1, 1, 2, 3]))):
        motor = rng.random() < 0.35
        same = rng.random() < 0.6
        x = g.road_right - 0.9 if same else g.road_left + 0.9
        v = float(rng.uniform(3.0, 7.0) if not motor else rng.uniform(6.0, 15.0))
        out.append(SceneObject("cyclist", two_wheeler(rng, motor), Motion(
            x + rng.uniform(-0.3, 0.3), float(rng.uniform(6.0, 110.0)),
            (math.pi / 2 if same else -math.pi / 2) + rng.normal(0, 0.03), v)))
    return out


def _ego(rng: np.random.Generator, ego: sc.EgoMotion) -> sc.EgoMotion:
    """A car's camera on a real road: pitch on bumps, roll, bounce, varied yaw rate."""
    yaw_rate = ego.yaw_rate
    if ego.speed > 0 and rng.random() < 0.25:
        # turning or weaving: larger yaw rates at lower speeds (|yaw rate| * speed <= 2.5)
        lim = min(0.3, 2.5 / max(ego.speed, 1.0))
        yaw_rate = float(np.clip(rng.normal(0.0, lim / 2), -lim, lim))
    moving = ego.speed > 0
    return dataclasses.replace(
        ego, yaw_rate=yaw_rate,
        pitch0=float(rng.normal(0.0, 0.015)),
        pitch_amp=float(rng.uniform(0.001, 0.012)) * (1.0 if moving else 0.3),
        pitch_freq=float(rng.uniform(0.6, 2.5)),
        pitch_phase=float(rng.uniform(0, 2 * math.pi)),
        roll_amp=float(rng.uniform(0.0005, 0.006)) * (1.0 if moving else 0.3),
        roll_freq=float(rng.uniform(0.4, 2.0)),
        roll_phase=float(rng.uniform(0, 2 * math.pi)),
        bounce_amp=float(rng.uniform(0.002, 0.03)) * (1.0 if moving else 0.2),
        bounce_freq=float(rng.uniform(1.0, 3.0)),
        bounce_phase=float(rng.uniform(0, 2 * math.pi)))


def _light(rng: np.random.Generator) -> dict:
    """Sun, sky and haze: clear (low to high sun) or overcast."""
    overcast = rng.random() < 0.25
    elev = math.radians(rng.uniform(8.0, 70.0))
    azim = rng.uniform(0.0, 2.0 * math.pi)
    sun = (math.cos(elev) * math.cos(azim), math.cos(elev) * math.sin(azim), math.sin(elev))
    low = max(0.0, min(1.0, (math.radians(25.0) - elev) / math.radians(17.0)))
    sun_color = (1.0, 1.0 - 0.15 * low, 1.0 - 0.35 * low)
    if overcast:
        grey = float(rng.uniform(0.55, 0.8))
        return {"sun": sun, "ambient": float(rng.uniform(0.7, 0.9)),
                "sky_top": (grey * 0.92, grey * 0.95, grey),
                "sky_horizon": (grey * 1.1, grey * 1.1, grey * 1.12),
                "cloudiness": float(rng.uniform(0.85, 1.0)),
                "sun_color": (0.9, 0.9, 0.92), "sky_light": (0.97, 0.98, 1.02),
                "haze_dist": float(rng.uniform(120.0, 350.0))}
    top = _c(rng, [(0.25, 0.45, 0.85), (0.40, 0.58, 0.85), (0.55, 0.65, 0.78)], 0.06)
    hor = _c(rng, [(0.78, 0.84, 0.92), (0.86, 0.86, 0.84), (0.92, 0.84, 0.72)], 0.04)
    if low > 0.5:
        hor = (0.95, 0.80, 0.62)
    return {"sun": sun, "ambient": float(rng.uniform(0.25, 0.55)), "sky_top": top,
            "sky_horizon": hor, "cloudiness": float(rng.uniform(0.0, 0.8)),
            "sun_color": sun_color, "sky_light": (0.85, 0.92, 1.08),
            "haze_dist": float(rng.uniform(250.0, 900.0))}


def enrich(scene: sc.Scene, seed: int) -> sc.Scene:
    """The generator-1 `scene` of `seed` with generator 2's additions (see module doc);
    the caller stamps the generator's number on it."""
    rng = np.random.Generator(np.random.PCG64([int(seed), 2]))
    static = _recolor(rng, scene.objects[0].prims)
    static += _thin_structures(rng, scene)
    others = [o if o.kind != "person" else SceneObject(o.kind, [  # the body casts a shadow
        dataclasses.replace(p, casts_shadow=p.material == sc.M_CLOTH) for p in o.prims],
        o.motion) for o in scene.objects[1:]]
    objects = [SceneObject("static", static), *others, *_people(rng, scene)]
    return dataclasses.replace(scene, objects=objects, ego=_ego(rng, scene.ego),
                               sky_seed=_seed(rng), **_light(rng))
