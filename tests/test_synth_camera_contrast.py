"""Synthetic scene generator 3: generator 2's scenes with real-camera texture contrast and
tone. Generator 2 stays byte-identical (the long run's cache), generator 3 keeps its
geometry exactly (same flow, occlusion and labels), is deterministic, has more texture,
is cached under its own version and is written by `semarflow synth --generator 3`."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from _render_hash import PAIR_KEYS, pair_sha, sequence_sha

from semarflow_ros.cli import main
from training.datasets import build_dataset
from training.synth import (
    GENERATOR_VERSION_3,
    camera_detail,
    generate_scene,
    generator_name,
    render_pair,
    render_sequence,
)
from training.synth.tone import tone

# sha256 of generator-2 output recorded before generator 3 existed (the long run trains on
# runs/synth_cache/semarflow-synth-2: its pairs must never change)
V2_PAIR_SHA = {
    (3, (96, 320), True): "9216b4ebd2b7a0c33a7d43db5103735e431733565e11175c6aafb22c1217cb2b",
    (1000123, (64, 208), False):
        "9d168367cde675b377b98bfc9f36dfb7c5782adbf81d386f49e85a7156823e0e",
}
V2_SEQ_SHA = "58780bd804ad63e1e513eb9655ff3f56093513a082304afc4d814ea3244b6adb"
# sha256 of generator-3 output recorded while the long run trained on it
# (runs/synth_cache/semarflow-synth-3): a resumed run must keep rendering the same pairs
V3_PAIR_SHA = {
    (3, (96, 320), True): "ab53381b4eb0cf1d1128bc7a771b1c0e6ce05ad367f64200e20af1d7ee88332c",
    (1000123, (64, 208), False):
        "e45d20809bfbf0c9a81061a36d19d6cb7bdb1089d33d786b22e8c3db8abfd476",
}
V3_SEQ_SHA = "dc28d02448908b06b06a862385b0243e83ca7cd3716cf24f07e6d42bc8f319bb"
GEOMETRY_KEYS = ("sem1", "sem2", "flow_occ", "valid_occ", "valid_noc", "obj_map")
SIZE = (96, 320)
SEEDS = (3, 11, 20)


def _median_gradient(rgb: np.ndarray) -> float:
    grey = rgb.astype(np.float32).mean(axis=2)
    mag = np.hypot(cv2.Sobel(grey, cv2.CV_32F, 1, 0), cv2.Sobel(grey, cv2.CV_32F, 0, 1))
    return float(np.median(mag))


@pytest.fixture(scope="module")
def pairs() -> dict[int, list[dict]]:
    return {g: [render_pair(s, SIZE, noise=False, generator=g) for s in SEEDS] for g in (2, 3)}


def test_generator_2_is_byte_identical_to_before():
    for (seed, size, noise), sha in V2_PAIR_SHA.items():
        assert pair_sha(render_pair(seed, size, noise=noise, generator=2)) == sha
    seq = render_sequence(5, 3, (48, 96), noise=True, with_flow=True, generator=2)
    assert sequence_sha(seq) == V2_SEQ_SHA


def test_generator_3_is_byte_identical_to_before():
    for (seed, size, noise), sha in V3_PAIR_SHA.items():
        assert pair_sha(render_pair(seed, size, noise=noise, generator=3)) == sha
    seq = render_sequence(5, 3, (48, 96), noise=True, with_flow=True, generator=3)
    assert sequence_sha(seq) == V3_SEQ_SHA


def test_generator_3_keeps_generator_2_geometry_and_changes_appearance(pairs):
    assert generator_name(3) == GENERATOR_VERSION_3 == "semarflow-synth-3"
    for p2, p3 in zip(pairs[2], pairs[3], strict=True):
        for key in GEOMETRY_KEYS:
            assert np.array_equal(p2[key], p3[key]), key
        assert not np.array_equal(p2["image1"], p3["image1"])
        assert p3["meta"]["generator"] == GENERATOR_VERSION_3
    s2, s3 = generate_scene(3, 2), generate_scene(3, 3)
    assert s3.version == 3 and s2.objects == s3.objects and s2.ego == s3.ego
    lo, hi = camera_detail.TONE_CONTRAST
    assert lo <= s3.tone_contrast <= hi and (s2.tone_contrast, s2.tone_gamma) == (1.0, 1.0)


def test_generator_3_is_deterministic():
    a = render_pair(42, (64, 208), noise=True, generator=3)
    b = render_pair(42, (64, 208), noise=True, generator=3)
    for key in PAIR_KEYS:
        assert np.array_equal(a[key], b[key]), key


def test_generator_3_frames_carry_more_texture(pairs):
    """The point of generator 3: at the same scenes, a higher median gradient, fewer flat
    pixels and a wider brightness spread than generator 2 (at 256 x 832, 12 scenes:
    median gradient 8.9 -> 20.3, flat fraction 0.26 -> 0.16, std 54 -> 66)."""
    g2 = [_median_gradient(p["image1"]) for p in pairs[2]]
    g3 = [_median_gradient(p["image1"]) for p in pairs[3]]
    assert np.mean(g3) > 1.5 * np.mean(g2), (g2, g3)
    spread = [np.mean([p["image1"].std() for p in pairs[g]]) for g in (2, 3)]
    assert spread[1] > spread[0], spread


def test_tone_curve_is_identity_at_one_and_monotonic():
    x = np.linspace(0.0, 1.2, 50, dtype=np.float32)[:, None].repeat(3, 1)
    assert tone(x, 1.0, 1.0) is x
    y = tone(x, 1.3, 1.3)
    assert y.dtype == np.float32 and (np.diff(y[:, 0]) >= 0).all()
    assert tone(np.full((1, 3), 0.3, np.float32), 1.4, 1.0)[0, 0] == pytest.approx(0.3)


def test_generator_3_ground_truth_is_exact(pairs):
    """Frame 2 warped by the ground truth reproduces frame 1 far better than zero flow,
    with generator 3's sharper textures too (bilinear resampling of finer detail leaves
    a larger residual than generator 2's)."""
    h, w = SIZE
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    for d in pairs[3]:
        f = d["flow_occ"]
        warped = cv2.remap(d["image2"].astype(np.float32), xx + f[..., 0], yy + f[..., 1],
                           cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        i1 = d["image1"].astype(np.float32)
        noc = d["valid_noc"]
        e = np.abs(warped - i1).mean(-1)[noc]
        z = np.abs(d["image2"].astype(np.float32) - i1).mean(-1)[noc]
        assert np.median(e) < 3.0 and e.mean() < 0.4 * z.mean(), (np.median(e), e.mean(),
                                                                  z.mean())


def test_dataset_and_cli_use_generator_3(tmp_path):
    spec = {"type": "synthetic", "num_pairs": 1, "seed_offset": 5, "cache_dir": str(tmp_path),
            "generator": 3}
    ds = build_dataset(spec, (32, 96))
    ds[0]
    assert [p.name for p in tmp_path.iterdir()] == [GENERATOR_VERSION_3]
    ref = render_pair(5, (32, 96), noise=True, generator=3)
    with np.load(next((tmp_path / GENERATOR_VERSION_3).iterdir())) as z:
        assert np.array_equal(z["image1"], ref["image1"])
    out = tmp_path / "b"
    assert main(["synth", str(out), "--pairs", "1", "--seed", "9", "--size", "32x96",
                 "--generator", "3", "--no-progress"]) == 0
    assert json.loads((out / "meta.json").read_text())["generator"] == GENERATOR_VERSION_3
    img = cv2.imread(str(next((out / "image_2").glob("*_10.png"))))[..., ::-1]
    assert np.array_equal(img, render_pair(9, (32, 96), noise=False, generator=3)["image1"])
