"""The generator versions behind one interface: registered by number in one place, the
renderer shades a scene with its own generator's sky, materials and light, and every
seed's scene (not only the few whose renders are pinned) stays what it was."""

from __future__ import annotations

import dataclasses
import hashlib
import re
from pathlib import Path

import numpy as np
import pytest

from semarflow_core.errors import InputError
from training.synth import GENERATORS, Intrinsics, generate_scene, generator_name
from training.synth import generators as gens
from training.synth import scene as sc
from training.synth.render import SKY_TRAIN_ID, render_frame

SYNTH = Path(__file__).resolve().parents[1] / "training" / "synth"
# sha256 over the primitive tables (t = 0 and 0.1 s), ego poses and light of the scenes of
# seeds 0..39 and three evaluation seeds, recorded before the generators were split into
# modules: every seed's street, objects, motion and light must stay exactly as they were
SCENE_SHA = {
    1: "b597c5718f8200ac0c24bd2bcc0e638e1a8c14a77d191dffab5d8b565664518c",
    2: "b51a93ff38dca2faac88c0391ef4d542971f99858fe6edcbdb2cc9a7c5f60969",
    3: "a3b975d941af6c4e9a131583f2248d530004b2c5efa5c6020be6879c875b5427",
}
SCENE_SEEDS = (*range(40), 1_000_000, 1_000_001, 1_000_199)


def scene_sha(generator: int) -> str:
    """sha256 of what the scenes of SCENE_SEEDS are made of (arrays, not reprs)."""
    m = hashlib.sha256()
    for seed in SCENE_SEEDS:
        s = generate_scene(seed, generator)
        for t in (0.0, 0.1):
            tab = s.table(t)
            for name in ("shape", "center", "cos", "sin", "half", "material", "train_id",
                         "color", "color2", "tex_seed", "params", "shadow", "obj",
                         "obj_pose", "obj_moving"):
                m.update(np.ascontiguousarray(getattr(tab, name)).tobytes())
            p = s.ego.pose(t)
            m.update(np.array([p.x, p.y, p.z, p.yaw, p.pitch, p.roll]).tobytes())
        light = (*s.sun, s.ambient, s.sky_seed, *s.sky_top, *s.sky_horizon, s.cloudiness,
                 *s.sun_color, *s.sky_light, s.haze_dist, s.tone_contrast, s.tone_gamma)
        m.update(np.array(light, np.float64).tobytes())
        m.update(repr(sorted(s.ground.to_dict().items())).encode())
        m.update(f"{s.version} {s.ground.zebra} {s.ground.dashed}".encode())
    return m.hexdigest()


@pytest.mark.parametrize("generator", sorted(SCENE_SHA))
def test_every_seed_keeps_its_scene(generator):
    assert scene_sha(generator) == SCENE_SHA[generator]


def test_generators_are_registered_by_number_in_one_place():
    assert sorted(gens.BY_NUMBER) == sorted(GENERATORS) == [1, 2, 3]
    for number, gen in gens.BY_NUMBER.items():
        assert gen.number == number and gen.name == generator_name(number)
        assert gen.name == f"semarflow-synth-{number}"
        assert generate_scene(7, number).version == number
        assert set(gen.materials) == set(range(1, sc.NUM_MATERIALS))
    assert gens.get(3) is gens.BY_NUMBER[3]
    for bad in (0, 4, True, "1", [1]):
        with pytest.raises(InputError, match="generator must be 1, 2 or 3"):
            gens.get(bad)


def test_no_module_is_named_by_version_or_over_500_lines():
    files = sorted(SYNTH.rglob("*.py"))
    names = [p.relative_to(SYNTH).as_posix() for p in files]
    assert "generators/camera_contrast.py" in names
    assert not [n for n in names if re.search(r"_v\d", n)], names
    long = [n for n, p in zip(names, files) if len(p.read_text().splitlines()) > 500]
    assert not long, long


class _Unlit:
    """A light model that leaves albedos as they are."""

    def receivers(self, mat, face):
        return np.zeros(mat.shape, bool)

    def ray_start(self, w, n):
        return w

    def combine(self, alb, scene, nwz, diffuse, t):
        return alb


def test_the_renderer_shades_with_the_scenes_generator(monkeypatch):
    """A generator registered under a new number is what renders a scene stamped with it:
    its sky, its ground and materials, its light model (flat colours, no shading)."""
    sky_col, surf_col = (0.2, 0.4, 0.8), (0.5, 0.5, 0.5)

    def sky(dx, dy, dz, scene):
        return np.tile(np.array(sky_col, np.float32), (dx.size, 1))

    def flat(s, *_):
        alb = np.tile(np.array(surf_col, np.float32), (s.a.size, 1))
        return alb if not _ else (alb, np.zeros(s.a.size, np.uint8))

    test_gen = dataclasses.replace(
        gens.BY_NUMBER[1], number=9, name="test", sky=sky, ground=flat,
        materials=dict.fromkeys(range(1, sc.NUM_MATERIALS), flat), lighting=_Unlit())
    monkeypatch.setitem(gens.BY_NUMBER, 9, test_gen)
    scene = test_gen.scene(4)
    assert scene.version == 9
    f = render_frame(scene, 0.0, Intrinsics.kitti_like(32, 96), supersample=False)
    sky_px = f.semantic == SKY_TRAIN_ID
    assert sky_px.any() and (~sky_px).any()
    assert np.allclose(f.rgb[sky_px], sky_col) and np.allclose(f.rgb[~sky_px], surf_col)
