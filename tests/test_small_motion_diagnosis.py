"""The pieces of benchmarks/small_motion_diagnosis.py that make its numbers: band counting,
masked block averaging onto the decoder's grid, hole filling of sparse ground truth."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "small_motion_diagnosis.py"
_spec = importlib.util.spec_from_file_location("small_motion_diagnosis", _PATH)
diag = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(diag)


def test_band_stats_pool_pixels_by_true_length():
    gt = np.zeros((2, 3, 2))
    gt[0, :, 0] = 1.0  # band 0-2
    gt[1, :, 0] = 30.0  # band 20-40
    pred = gt.copy()
    pred[1, :, 0] += 4.0  # 4 px error, under 5 % of 30? no: 4 > 1.5 and > 3 -> outliers
    stats = diag.BandStats()
    stats.add(pred, gt, np.ones((2, 3), bool))
    table = stats.table()
    assert table["0-2"]["EPE"] == 0 and table["0-2"]["share"] == 50
    assert table["20-40"]["EPE"] == 4 and table["20-40"]["Fl"] == 100
    assert table["all"]["EPE"] == 2


def test_block_average_ignores_invalid_pixels_and_reports_coverage():
    flow = np.zeros((8, 8, 2), np.float32)
    flow[..., 0] = 2.0
    flow[:4, :4, 0] = 100.0  # invalid pixels with a wrong value
    valid = np.ones((8, 8), bool)
    valid[:4, :4] = False
    avg, frac = diag.block_average(flow, valid, (2, 2))
    np.testing.assert_allclose(avg[1, 1], [2.0, 0.0], atol=1e-5)
    assert frac[0, 0] < 1e-6 and frac[1, 1] == 1.0
    filled = diag.fill_holes(avg, frac)
    np.testing.assert_allclose(filled[0, 0], [2.0, 0.0], atol=1e-4)


def test_magnitude_shares_sum_to_100():
    shares = diag.magnitude_shares(np.array([0.5, 3.0, 7.0, 15.0, 30.0, 90.0]))
    assert list(shares.values()) == [100 / 6] * 6
