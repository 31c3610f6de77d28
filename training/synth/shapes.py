"""The rigid objects generator 1's street is built from, each in its own frame (x forward,
origin on the ground): `car`, `truck`, `bus`, `pedestrian`, `cyclist`, `tree`; and the
palettes and seeded draws (`pick_color`, `draw_seed`) the street uses too.
"""

from __future__ import annotations

import numpy as np

from semarflow_core import labels as L

from . import scene as sc
from .scene import BOX, ELLIPSOID, Prim

FACADES = [(0.72, 0.66, 0.55), (0.80, 0.78, 0.72), (0.55, 0.32, 0.25), (0.62, 0.60, 0.58),
           (0.85, 0.80, 0.62), (0.45, 0.47, 0.50), (0.70, 0.50, 0.38), (0.90, 0.88, 0.84),
           (0.58, 0.62, 0.66), (0.76, 0.60, 0.45)]
_CAR_COLORS = [(0.75, 0.75, 0.78), (0.08, 0.08, 0.09), (0.92, 0.92, 0.93), (0.55, 0.05, 0.05),
               (0.10, 0.18, 0.45), (0.35, 0.36, 0.38), (0.15, 0.32, 0.20), (0.80, 0.62, 0.15),
               (0.45, 0.30, 0.20), (0.20, 0.45, 0.70)]
SIGN_COLORS = [((0.80, 0.08, 0.08), (0.95, 0.95, 0.95)), ((0.10, 0.25, 0.70), (0.95, 0.95, 0.95)),
               ((0.95, 0.80, 0.10), (0.10, 0.10, 0.10)), ((0.95, 0.95, 0.95), (0.80, 0.08, 0.08)),
               ((0.10, 0.45, 0.20), (0.95, 0.95, 0.95))]
_CLOTHES = [(0.15, 0.15, 0.18), (0.60, 0.10, 0.10), (0.20, 0.30, 0.60), (0.80, 0.80, 0.75),
            (0.30, 0.45, 0.25), (0.70, 0.55, 0.30), (0.45, 0.20, 0.45)]
_SKIN = [(0.85, 0.65, 0.50), (0.60, 0.42, 0.30), (0.40, 0.27, 0.18), (0.92, 0.75, 0.62)]


def pick_color(rng: np.random.Generator, palette, jitter: float = 0.06
               ) -> tuple[float, float, float]:
    """A palette colour, each channel scaled by a random factor within 1 +- jitter."""
    base = np.asarray(palette[int(rng.integers(len(palette)))])
    col = np.clip(base * (1.0 + rng.uniform(-jitter, jitter, 3)), 0.0, 1.0)
    return tuple(float(x) for x in col)


def draw_seed(rng: np.random.Generator) -> int:
    """A texture seed for one primitive."""
    return int(rng.integers(1, 2**31 - 1))


def car(rng: np.random.Generator) -> list[Prim]:
    """A car in its own frame (x forward, origin on the ground at the centre)."""
    length, width = rng.uniform(3.9, 4.9), rng.uniform(1.7, 1.95)
    body_h, bottom = rng.uniform(0.75, 0.95), 0.15
    cabin_h, cabin_l = rng.uniform(0.45, 0.6), length * rng.uniform(0.48, 0.6)
    col = pick_color(rng, _CAR_COLORS)
    glass = pick_color(rng, [(0.10, 0.12, 0.15), (0.18, 0.22, 0.28)])
    seed = draw_seed(rng)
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
    col, col2 = pick_color(rng, _CAR_COLORS), pick_color(rng, _CAR_COLORS)
    glass = (0.12, 0.14, 0.17)
    seed = draw_seed(rng)
    cargo_l = length - cab_l - 0.2
    cargo = Prim(BOX, (-length / 2 + cargo_l / 2, 0.0, 0.6 + cargo_h / 2),
                 (cargo_l / 2, width / 2, cargo_h / 2), sc.M_TRUCK, L.TRUCK,
                 pick_color(rng, [(0.9, 0.9, 0.9), (0.7, 0.7, 0.7), (0.3, 0.4, 0.6)]), col2,
                 tex_seed=seed, casts_shadow=True)
    cab = Prim(BOX, (length / 2 - cab_l / 2, 0.0, 0.35 + 1.1), (cab_l / 2, width / 2, 1.1),
               sc.M_CAR_CABIN, L.TRUCK, col, glass, tex_seed=seed + 1, casts_shadow=True)
    chassis = Prim(BOX, (0.0, 0.0, 0.45), (length / 2, width / 2 - 0.1, 0.25), sc.M_CAR_BODY,
                   L.TRUCK, (0.12, 0.12, 0.12), glass, tex_seed=seed + 2, params=(0.2, 0, 0, 0))
    return [cargo, cab, chassis]


def bus(rng: np.random.Generator) -> list[Prim]:
    length, width, height = rng.uniform(10.0, 12.5), 2.5, rng.uniform(2.9, 3.2)
    col = pick_color(rng, [(0.85, 0.75, 0.15), (0.80, 0.15, 0.10), (0.90, 0.90, 0.90),
                           (0.2, 0.4, 0.7)])
    body = Prim(BOX, (0.0, 0.0, 0.3 + height / 2), (length / 2, width / 2, height / 2),
                sc.M_BUS, L.BUS, col, (0.10, 0.12, 0.15), tex_seed=draw_seed(rng),
                params=(0.3, 0, 0, 0), casts_shadow=True)
    return [body]


def pedestrian(rng: np.random.Generator) -> list[Prim]:
    h = rng.uniform(1.55, 1.9)
    top, legs = pick_color(rng, _CLOTHES), pick_color(rng, _CLOTHES)
    body_h = h - 0.25
    body = Prim(ELLIPSOID, (0.0, 0.0, body_h / 2), (0.22, 0.28, body_h / 2), sc.M_CLOTH,
                L.PERSON, top, legs, tex_seed=draw_seed(rng))
    head = Prim(ELLIPSOID, (0.0, 0.0, h - 0.12), (0.11, 0.1, 0.13), sc.M_SKIN, L.PERSON,
                pick_color(rng, _SKIN), tex_seed=draw_seed(rng))
    return [body, head]


def cyclist(rng: np.random.Generator) -> list[Prim]:
    bike = Prim(BOX, (0.0, 0.0, 0.5), (0.85, 0.04, 0.45), sc.M_BIKE, L.BICYCLE,
                pick_color(rng, _CAR_COLORS), tex_seed=draw_seed(rng))
    rider = Prim(ELLIPSOID, (-0.1, 0.0, 1.25), (0.3, 0.22, 0.45), sc.M_CLOTH, L.RIDER,
                 pick_color(rng, _CLOTHES), pick_color(rng, _CLOTHES), tex_seed=draw_seed(rng))
    head = Prim(ELLIPSOID, (0.05, 0.0, 1.82), (0.12, 0.11, 0.14), sc.M_SKIN, L.RIDER,
                pick_color(rng, _SKIN), tex_seed=draw_seed(rng))
    return [bike, rider, head]


def tree(rng: np.random.Generator, x: float, y: float) -> list[Prim]:
    trunk_h = rng.uniform(2.0, 3.5)
    r = rng.uniform(1.4, 2.8)
    green = pick_color(rng, [(0.20, 0.40, 0.12), (0.28, 0.45, 0.15), (0.18, 0.32, 0.10)], 0.15)
    dark = tuple(c * 0.35 for c in green)
    tw = rng.uniform(0.12, 0.22)
    return [Prim(BOX, (x, y, trunk_h / 2 + 0.5), (tw, tw, trunk_h / 2 + 0.5), sc.M_TRUNK,
                 L.VEGETATION, pick_color(rng, [(0.35, 0.25, 0.16), (0.28, 0.24, 0.2)]),
                 tex_seed=draw_seed(rng)),
            Prim(ELLIPSOID, (x, y, trunk_h + r * 0.8), (r, r * rng.uniform(0.85, 1.15),
                                                           r * rng.uniform(0.8, 1.2)),
                 sc.M_FOLIAGE, L.VEGETATION, green, dark, tex_seed=draw_seed(rng),
                 casts_shadow=True)]
