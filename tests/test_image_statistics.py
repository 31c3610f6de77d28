"""benchmarks/image_statistics.py: the texture statistics tell flat from textured frames."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import cv2
import numpy as np

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "image_statistics.py"
_spec = importlib.util.spec_from_file_location("image_statistics", SCRIPT)
image_statistics = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(image_statistics)


def test_flat_noise_and_blurred_frames_are_told_apart():
    rng = np.random.default_rng(0)
    flat = np.full((128, 256, 3), 90, np.uint8)
    noise = rng.integers(0, 256, (128, 256, 3)).astype(np.uint8)
    blurred = cv2.GaussianBlur(noise, (0, 0), 3)
    f, n, b = (image_statistics.frame_statistics(x, (128, 256)) for x in (flat, noise, blurred))
    assert f["flat_fraction"] == 1.0 and f["local_std"] < 1e-3 and f["grad_median"] < 1e-3
    assert n["flat_fraction"] < 0.05 and n["local_std"] > b["local_std"] > f["local_std"]
    assert abs(n["psd_slope"]) < 0.5 < -b["psd_slope"]  # white noise is flat, blur steepens
    assert f["chroma"] == 0.0 and n["chroma"] > 50


def test_sources_are_kitti_folders_or_the_training_cache(tmp_path):
    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (32, 64, 3)).astype(np.uint8)
    (tmp_path / "png").mkdir()
    cv2.imwrite(str(tmp_path / "png" / "000000_10.png"), img[:, :, ::-1])
    cv2.imwrite(str(tmp_path / "png" / "000000_11.png"), img)  # second frames are not read
    (tmp_path / "cache").mkdir()
    np.savez(tmp_path / "cache" / "7_32x64_1.npz", image1=img, image2=img)
    (png,) = image_statistics.source_frames(tmp_path / "png", 10)
    (cached,) = image_statistics.source_frames(tmp_path / "cache", 10)
    assert np.array_equal(png, img) and np.array_equal(cached, img)
