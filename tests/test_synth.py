"""Synthetic street scenes: exactness of the ground truth, determinism, variety."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from semarflow_core import labels as L
from training.synth import Intrinsics, generate_scene, render_pair
from training.synth import scene as sc
from training.synth.render import flow_between, render_frame

SIZE = (96, 320)


def _bilinear(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return cv2.remap(img.astype(np.float32), x.astype(np.float32), y.astype(np.float32),
                     cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def _static_scene(seed: int, **ego) -> sc.Scene:
    s = generate_scene(seed).frozen()
    e = dataclasses.replace(s.ego, yaw0=0.0, pitch0=0.0, pitch_amp=0.0, **ego)
    return dataclasses.replace(s, ego=e)


@pytest.fixture(scope="module")
def pairs() -> list[dict]:
    return [render_pair(seed, SIZE, noise=False) for seed in (3, 11, 20)]


def test_pair_contents(pairs):
    for d in pairs:
        h, w = SIZE
        assert d["image1"].shape == (h, w, 3) and d["image1"].dtype == np.uint8
        assert d["sem1"].shape == (h, w) and d["sem1"].dtype == np.uint8
        assert d["flow_occ"].shape == (h, w, 2) and d["flow_occ"].dtype == np.float32
        assert set(np.unique(d["sem1"])) <= set(range(19))
        # sky has no ground truth; everything else is defined unless it went behind the camera
        sky = d["sem1"] == L.SKY
        assert not d["valid_occ"][sky].any()
        assert d["valid_occ"][~sky].mean() > 0.95
        assert (d["valid_noc"] <= d["valid_occ"]).all()
        assert 0.3 < d["valid_noc"].mean() <= d["valid_occ"].mean()
        assert (d["flow_occ"][~d["valid_occ"]] == 0).all()
        assert np.abs(d["flow_occ"]).max() < 500  # representable in KITTI 16-bit PNGs
        moving = d["obj_map"] > 0
        assert moving.any() and (d["valid_occ"] | ~moving | sky).all()
        assert np.isin(d["sem1"][moving], (*L.VEHICLES, *L.PERSONS, *L.TWO_WHEELERS)).all()


def test_photometric_consistency(pairs):
    """Frame 2 sampled at p + F(p) reproduces frame 1 on non-occluded pixels.

    Measured (96x320, seeds 3/11/20): median |error| ~0.35 of 255 levels against a zero-flow
    difference of ~10; the residual sits at object boundaries (mixed pixels) and in fine
    texture resampled by the bilinear warp."""
    gt_err, zero_err, interior_err = [], [], []
    for d in pairs:
        h, w = SIZE
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        f = d["flow_occ"]
        warped = _bilinear(d["image2"], xx + f[..., 0], yy + f[..., 1])
        noc = d["valid_noc"]
        i1 = d["image1"].astype(np.float32)
        err = np.abs(warped - i1).mean(-1)
        e = err[noc]
        z = np.abs(d["image2"].astype(np.float32) - i1).mean(-1)[noc]
        sem = d["sem1"]
        box = np.ones((5, 5), np.uint8)
        same = (cv2.dilate(sem, box) == sem) & (cv2.erode(sem, box) == sem)
        interior_err.append(err[noc & same])
        gt_err.append(e)
        zero_err.append(z)
        assert np.median(e) < 1.0, np.median(e)
    e, z, ei = np.concatenate(gt_err), np.concatenate(zero_err), np.concatenate(interior_err)
    assert e.mean() < 3.0, e.mean()
    assert e.mean() < 0.3 * z.mean(), (e.mean(), z.mean())
    assert np.median(ei) < 0.6 and np.percentile(ei, 90) < 6.0, (np.median(ei),
                                                                np.percentile(ei, 90))


def test_forward_motion_matches_ground_plane_formula():
    speed = 12.0
    s = _static_scene(5, speed=speed, yaw_rate=0.0)
    d = render_pair(5, SIZE, noise=False, scene=s)
    k = Intrinsics.kitti_like(*SIZE)
    h, w = SIZE
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    road = (d["sem1"] == L.ROAD) & d["valid_occ"] & (yy > k.cy + 2)
    assert road.sum() > 2000
    z = k.fy * sc.CAMERA_HEIGHT / (yy - k.cy)  # depth of the road plane at row v
    x = (xx - k.cx) * z / k.fx
    z2 = z - speed * sc.FRAME_DT
    u2 = k.cx + k.fx * x / z2
    v2 = k.cy + k.fy * sc.CAMERA_HEIGHT / z2
    err_u = np.abs(d["flow_occ"][..., 0] - (u2 - xx))[road]
    err_v = np.abs(d["flow_occ"][..., 1] - (v2 - yy))[road]
    assert err_u.max() < 2e-3 and err_v.max() < 2e-3
    assert np.abs(d["flow_occ"][..., 1][road]).max() > 5.0  # large motion near the bottom


def test_pure_yaw_gives_depth_independent_rotation_flow():
    yaw_rate = 0.4  # rad/s -> 0.04 rad between frames, camera standing still
    s = _static_scene(8, speed=0.0, yaw_rate=0.0)
    s = dataclasses.replace(s, ego=dataclasses.replace(s.ego, yaw_rate=yaw_rate, speed=0.0))
    d = render_pair(8, SIZE, noise=False, scene=s)
    k = Intrinsics.kitti_like(*SIZE)
    h, w = SIZE
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    # camera rotates left about its -y axis by a: a point's direction turns right
    a = yaw_rate * sc.FRAME_DT
    xc, yc = (xx - k.cx) / k.fx, (yy - k.cy) / k.fy
    x2 = math.cos(a) * xc + math.sin(a)
    z2 = -math.sin(a) * xc + math.cos(a)
    u2, v2 = k.cx + k.fx * x2 / z2, k.cy + k.fy * yc / z2
    valid = d["valid_occ"]
    assert valid.mean() > 0.5
    err = np.hypot(d["flow_occ"][..., 0] - (u2 - xx), d["flow_occ"][..., 1] - (v2 - yy))
    assert err[valid].max() < 2e-3
    assert np.abs(d["flow_occ"][..., 0][valid]).mean() > 5.0
    # nothing moves relative to the scene, so only the frame border hides pixels
    tu, tv = xx + d["flow_occ"][..., 0], yy + d["flow_occ"][..., 1]
    inside = (tu <= w - 1) & (tu >= 0) & (tv <= h - 1) & (tv >= 0)
    assert (d["valid_noc"] == (valid & inside)).mean() > 0.999


def test_car_passing_in_front_of_a_pole_occludes_it():
    pole = sc.Prim(sc.BOX, (0.5, 14.0, 3.0), (0.25, 0.25, 3.0), sc.M_POLE, L.POLE,
                   (0.5, 0.5, 0.5))
    wall = sc.Prim(sc.BOX, (0.0, 40.0, 5.0), (30.0, 0.5, 5.0), sc.M_BUILDING, L.BUILDING,
                   (0.7, 0.6, 0.5), (0.2, 0.2, 0.3), params=(3.0, 3.0, 0.5, 0.0))
    from training.synth.layout import car

    rng = np.random.Generator(np.random.PCG64(1))
    # the car drives left -> right 7 m ahead; its front edge sweeps over the pole
    moving = sc.SceneObject("vehicle", car(rng), sc.Motion(-2.5, 7.0, 0.0, 15.0))
    scene = sc.Scene([sc.SceneObject("static", [pole, wall]), moving], sc.GroundLayout(),
                     sc.EgoMotion(x0=0.0, speed=0.0))
    k = Intrinsics.kitti_like(*SIZE)
    f1, f2 = render_frame(scene, 0.0, k), render_frame(scene, 0.1, k)
    gt = flow_between(f1, f2, k)
    pole1 = (f1.semantic == L.POLE) & gt["valid_occ"]
    assert pole1.sum() > 50
    h, w = SIZE
    yy, xx = np.mgrid[0:h, 0:w]
    tu = np.rint(xx + gt["flow"][..., 0]).astype(int).clip(0, w - 1)
    tv = np.rint(yy + gt["flow"][..., 1]).astype(int).clip(0, h - 1)
    car2 = cv2.dilate((f2.semantic == L.CAR).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    car2_core = cv2.erode((f2.semantic == L.CAR).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    hidden = pole1 & car2_core[tv, tu]
    free = pole1 & ~car2[tv, tu]
    assert hidden.sum() > 20 and free.sum() > 20
    assert not gt["valid_noc"][hidden].any()
    assert gt["valid_noc"][free].all()
    # the pole is static: its flow is zero (camera at rest), also where it is hidden
    assert np.abs(gt["flow"][pole1]).max() < 1e-4
    # the car itself is a moving object and moves right
    car1 = f1.semantic == L.CAR
    assert (gt["obj_map"][car1] > 0).all() and gt["flow"][..., 0][car1].mean() > 1.0


def test_determinism_and_variety():
    a = render_pair(42, (64, 208), noise=True)
    b = render_pair(42, (64, 208), noise=True)
    for key in ("image1", "image2", "sem1", "sem2", "flow_occ", "valid_noc", "obj_map"):
        assert np.array_equal(a[key], b[key]), key
    c = render_pair(43, (64, 208), noise=True)
    assert not np.array_equal(a["sem1"], c["sem1"])
    seen = set()
    for seed in range(6):
        s = generate_scene(seed)
        tab = s.table(0.0)
        seen |= set(int(x) for x in tab.train_id)
        sems = render_pair(seed, (64, 208), noise=False)["sem1"]
        seen |= set(int(x) for x in np.unique(sems))
    for cls in (L.ROAD, L.SIDEWALK, L.BUILDING, L.VEGETATION, L.POLE, L.TRAFFIC_SIGN, L.SKY,
                L.CAR, L.PERSON, L.TERRAIN):
        assert cls in seen, L.TRAIN_CLASSES[cls]
