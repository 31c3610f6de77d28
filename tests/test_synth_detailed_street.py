"""Synthetic scene generator 2: generator 1 unchanged, generator 2 different, deterministic,
with exact ground truth, thin structures, people, stronger ego motion; the dataset caches
it under its own version and `semarflow synth --generator 2` writes it."""

from __future__ import annotations

import dataclasses
import json
import math

import cv2
import numpy as np
import pytest
from _render_hash import PAIR_KEYS, pair_sha, sequence_sha

from semarflow_core import labels as L
from semarflow_core.errors import DatasetError, InputError
from semarflow_ros.cli import main
from training.datasets import build_dataset
from training.synth import (
    GENERATOR_VERSION,
    GENERATOR_VERSION_2,
    generate_scene,
    generator_name,
    render_pair,
    render_sequence,
)
from training.synth import scene as sc

# sha256 of generator-1 output recorded before generator 2 existed: the long training run's
# cache (runs/synth_cache/semarflow-synth-1) and synth-val must stay byte-identical.
V1_SHA = {
    (3, (96, 320), True): "2c0e9025119c1728838273e4bb8c8ad3e5882bf73c69c75d99239ff583c23e06",
    (1000000, (256, 832), False):
        "60786b26599da9edfc3e05279db2a2b7d97333708d6bd4f977b0d506d479a3c0",
}
V1_SEQ_SHA = "65f6b830c4a44e4415762b5ea189403286d7f16d2f3a8ca0c33f92b8b1ae2304"
SIZE = (96, 320)
SEEDS = (3, 11, 20)


def _seq_sha(**kw) -> str:
    return sequence_sha(render_sequence(5, 3, (48, 96), noise=True, with_flow=True, **kw))


def _warp_errors(d: dict) -> tuple[np.ndarray, np.ndarray]:
    """|frame 2 sampled at p + F(p) - frame 1| and |frame 2 - frame 1| on flow_noc pixels."""
    h, w = d["image1"].shape[:2]
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    f = d["flow_occ"]
    warped = cv2.remap(d["image2"].astype(np.float32), xx + f[..., 0], yy + f[..., 1],
                       cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    i1 = d["image1"].astype(np.float32)
    noc = d["valid_noc"]
    return (np.abs(warped - i1).mean(-1)[noc],
            np.abs(d["image2"].astype(np.float32) - i1).mean(-1)[noc])


@pytest.fixture(scope="module")
def pairs() -> dict[int, list[dict]]:
    return {g: [render_pair(s, SIZE, noise=False, generator=g) for s in SEEDS] for g in (1, 2)}


def test_generator_1_is_byte_identical_to_before():
    for (seed, size, noise), sha in V1_SHA.items():
        assert pair_sha(render_pair(seed, size, noise=noise)) == sha
    assert pair_sha(render_pair(3, SIZE, noise=True, generator=1)) == V1_SHA[(3, SIZE, True)]
    assert _seq_sha() == V1_SEQ_SHA and _seq_sha(generator=1) == V1_SEQ_SHA
    assert generator_name(1) == GENERATOR_VERSION == "semarflow-synth-1"
    assert generator_name(2) == GENERATOR_VERSION_2 == "semarflow-synth-2"


def test_generator_2_differs_is_deterministic_and_checked(pairs):
    a = render_pair(42, (64, 208), noise=True, generator=2)
    b = render_pair(42, (64, 208), noise=True, generator=2)
    for key in PAIR_KEYS:
        assert np.array_equal(a[key], b[key]), key
    assert a["meta"]["generator"] == GENERATOR_VERSION_2
    assert "generator" not in render_pair(42, (64, 208), noise=True)["meta"]
    for p1, p2 in zip(pairs[1], pairs[2], strict=True):
        assert not np.array_equal(p1["image1"], p2["image1"])
    assert _seq_sha(generator=2) != V1_SEQ_SHA
    for bad in (0, 4, True, "2"):
        with pytest.raises(InputError, match="generator must be one of 1, 2, 3"):
            render_pair(1, (32, 96), generator=bad)
    with pytest.raises(InputError, match="generator must be 1, 2 or 3"):
        generate_scene(1, 4)


def test_generator_2_contents(pairs):
    for d in pairs[2]:
        assert set(np.unique(d["sem1"])) <= set(range(19))
        sky = d["sem1"] == L.SKY
        assert not d["valid_occ"][sky].any() and d["valid_occ"][~sky].mean() > 0.9
        assert (d["valid_noc"] <= d["valid_occ"]).all()
        assert (d["flow_occ"][~d["valid_occ"]] == 0).all()
        moving = d["obj_map"] > 0
        assert moving.any()
        assert np.isin(d["sem1"][moving], (*L.VEHICLES, *L.PERSONS, *L.TWO_WHEELERS)).all()


def test_generator_2_ground_truth_is_exact(pairs):
    """Frame 2 warped by the ground truth reproduces frame 1 on non-occluded pixels.

    Strict on generator 2's geometry and motion (thin structures, people, ego roll and
    bounce) rendered with generator 1's textures (measured 96x320, seeds 3/20: median
    0.40-0.49 levels, as generator 1); with generator 2's finer textures the bilinear warp
    itself leaves more (median 0.4-1.1), still far below the zero-flow difference."""
    for seed in SEEDS:
        geo = dataclasses.replace(generate_scene(seed, 2), version=1)
        e, z = _warp_errors(render_pair(seed, SIZE, noise=False, scene=geo))
        assert np.median(e) < 0.8 and e.mean() < 0.3 * z.mean(), (seed, np.median(e), e.mean())
    errs, zeros = [], []
    for d in pairs[2]:
        e, z = _warp_errors(d)
        assert np.median(e) < 1.5, np.median(e)
        errs.append(e)
        zeros.append(z)
    e, z = np.concatenate(errs), np.concatenate(zeros)
    assert e.mean() < 4.0 and e.mean() < 0.3 * z.mean(), (e.mean(), z.mean())


def test_camera_roll_and_bounce_give_the_ground_plane_flow():
    """Static world, camera rolling, pitching and bouncing: road flow = the closed form of
    a ray hitting z = 0 seen from pose 1, projected with pose 2."""
    s = generate_scene(7, 2).frozen()
    ego = dataclasses.replace(s.ego, roll_amp=0.02, roll_freq=1.3, bounce_amp=0.05,
                              bounce_freq=2.0, pitch_amp=0.01, pitch_freq=1.7)
    s = dataclasses.replace(s, ego=ego)
    d = render_pair(7, SIZE, noise=False, scene=s)
    k, p1, p2 = d["meta"]["intrinsics"], s.ego.pose(0.0), s.ego.pose(0.1)
    assert p1.roll != p2.roll and p1.z != p2.z
    road = (d["sem1"] == L.ROAD) & d["valid_occ"]
    v, u = np.nonzero(road)
    r1, r2 = p1.rotation(), p2.rotation()
    ray = np.stack([(u - k["cx"]) / k["fx"], (v - k["cy"]) / k["fy"], np.ones(u.shape)], -1)
    dw = ray @ r1.T
    t = -p1.z / dw[:, 2]
    x = p1.origin() + t[:, None] * dw
    c = (x - p2.origin()) @ r2
    u2, v2 = k["cx"] + k["fx"] * c[:, 0] / c[:, 2], k["cy"] + k["fy"] * c[:, 1] / c[:, 2]
    flow = d["flow_occ"][road]
    assert road.sum() > 1000
    assert np.abs(flow[:, 0] - (u2 - u)).max() < 2e-3
    assert np.abs(flow[:, 1] - (v2 - v)).max() < 2e-3


def test_thin_structures_and_people(pairs):
    def share(g, cls):
        return float(np.mean([(d["sem1"] == cls).mean() for d in pairs[g]]))

    assert share(2, L.POLE) > 1.3 * share(1, L.POLE) and share(2, L.POLE) > 0.01
    seen = set()
    for d in pairs[2]:
        seen |= set(np.unique(d["sem1"]).tolist())
    assert {L.POLE, L.TRAFFIC_SIGN, L.VEGETATION, L.PERSON} <= seen
    n_thin = {1: 0, 2: 0}
    classes = set()
    for seed in range(6):
        for g in (1, 2):
            prims = [p for o in generate_scene(seed, g).objects for p in o.prims]
            thin = [p for p in prims if p.shape == sc.BOX and p.half[2] > 0.3
                    and max(p.half[0], p.half[1]) <= 0.05]
            n_thin[g] += len(thin)
            if g == 2:
                classes |= {p.train_id for p in thin}
                classes |= {p.train_id for p in prims}
    assert n_thin[2] > 3 * n_thin[1], n_thin
    # posts of railings are fence, sign posts pole, thin trunks vegetation; riders and
    # two-wheelers appear
    assert {L.FENCE, L.POLE, L.VEGETATION, L.RIDER} <= classes
    assert classes & {L.BICYCLE, L.MOTORCYCLE}


def test_ego_pitch_roll_and_bounce_are_stronger():
    def motion(g):
        dp, dr, dz = [], [], []
        for seed in range(40):
            e = generate_scene(seed, g).ego
            a, b = e.pose(0.0), e.pose(0.1)
            dp.append(abs(b.pitch - a.pitch))
            dr.append(abs(b.roll - a.roll))
            dz.append(abs(b.z - a.z))
        return np.mean(dp), np.mean(dr), np.mean(dz)

    p1, r1, z1 = motion(1)
    p2, r2, z2 = motion(2)
    assert r1 == 0.0 and z1 == 0.0 and r2 > 0 and z2 > 0
    assert p2 > 1.3 * p1
    # at KITTI's full resolution (fx ~ 721 px) the pitch change alone is several pixels of
    # near-uniform vertical flow on many pairs
    px = [721.0 * abs(generate_scene(s, 2).ego.pose(0.1).pitch
                      - generate_scene(s, 2).ego.pose(0.0).pitch) for s in range(40)]
    assert np.mean(np.array(px) > 2.0) > 0.25, np.mean(np.array(px) > 2.0)
    assert math.isfinite(p2)


def test_dataset_caches_generator_2_under_its_version(tmp_path):
    spec = {"type": "synthetic", "num_pairs": 1, "seed_offset": 5, "cache_dir": str(tmp_path),
            "generator": 2}
    ds = build_dataset(spec, (32, 96))
    a = ds[0]
    assert [p.name for p in tmp_path.iterdir()] == [GENERATOR_VERSION_2]
    assert len(list((tmp_path / GENERATOR_VERSION_2).iterdir())) == 1
    ref = render_pair(5, (32, 96), noise=True, generator=2)
    with np.load(next((tmp_path / GENERATOR_VERSION_2).iterdir())) as z:
        assert np.array_equal(z["image1"], ref["image1"])
    v1 = build_dataset({**spec, "generator": 1}, (32, 96))
    v1[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == [GENERATOR_VERSION,
                                                           GENERATOR_VERSION_2]
    assert not np.array_equal(v1[0]["img1"], a["img1"])
    with pytest.raises(DatasetError, match="generator must be one of 1, 2, 3"):
        build_dataset({**spec, "generator": 4}, (32, 96))


def test_cli_writes_a_generator_2_benchmark(tmp_path, capsys):
    out = tmp_path / "b"
    assert main(["synth", str(out), "--pairs", "1", "--seed", "9", "--size", "32x96",
                 "--generator", "2", "--no-progress"]) == 0
    meta = json.loads((out / "meta.json").read_text())
    assert meta["generator"] == GENERATOR_VERSION_2
    img = cv2.imread(str(next((out / "image_2").glob("*_10.png"))))[..., ::-1]
    assert np.array_equal(img, render_pair(9, (32, 96), noise=False, generator=2)["image1"])
    with pytest.raises(SystemExit) as exc:
        main(["synth", str(tmp_path / "c"), "--pairs", "1", "--generator", "4"])
    assert exc.value.code == 2
