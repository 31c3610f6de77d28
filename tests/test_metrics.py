import numpy as np
import pytest

from semarflow_core import metrics
from semarflow_core.errors import InputError


def test_outlier_rule_needs_both_3px_and_5_percent():
    gt = np.array([[[100.0, 0.0], [10.0, 0.0], [10.0, 0.0], [100.0, 0.0]]], np.float32)
    pred = gt.copy()
    pred[0, 0, 0] += 4.0  # 4 px > 3 px but < 5 % of 100  -> inlier
    pred[0, 1, 0] += 3.0  # exactly 3 px -> inlier (strictly greater required)
    pred[0, 2, 0] += 3.5  # > 3 px and > 0.5 px -> outlier
    pred[0, 3, 0] += 5.5  # > 3 px and > 5 px -> outlier
    np.testing.assert_array_equal(metrics.outliers(pred, gt), [[False, False, True, True]])
    res = metrics.evaluate_pair(pred, gt, np.ones((1, 4), bool))
    assert res["Fl_all"] == pytest.approx(50.0)
    assert res["EPE_all"] == pytest.approx((4 + 3 + 3.5 + 5.5) / 4)


def test_regions_noc_occ_fg_bg_and_per_class():
    gt = np.zeros((2, 2, 2), np.float32)
    pred = gt.copy()
    pred[0, 0] = (6.0, 8.0)  # error 10, outlier
    valid = np.array([[True, True], [True, False]])
    noc = np.array([[False, True], [True, False]])
    obj = np.array([[1, 0], [0, 0]], np.uint8)
    sem = np.array([[13, 0], [0, 0]], np.uint8)
    res = metrics.evaluate_pair(pred, gt, valid, noc, obj, sem)
    assert res["EPE_all"] == pytest.approx(10 / 3)
    assert res["Fl_all"] == pytest.approx(100 / 3)
    assert res["EPE_noc"] == 0 and res["Fl_noc"] == 0
    assert res["EPE_occ"] == pytest.approx(10.0) and res["Fl_occ"] == 100
    assert res["Fl_fg"] == 100 and res["Fl_bg"] == 0
    assert res["per_class"]["car"] == {"share": pytest.approx(100 / 3), "EPE": 10.0,
                                       "Fl": 100.0, "pixels": 1}
    assert res["per_class"]["road"]["pixels"] == 2


def test_aggregate_per_image_vs_pooled():
    gt = np.zeros((1, 4, 2), np.float32)
    a = gt.copy()
    a[0, 0] = (10, 0)  # image 1: 1 of 4 outliers
    b = np.zeros((1, 2, 2), np.float32)
    b_pred = b.copy()
    b_pred[0, :] = (10, 0)  # image 2: 2 of 2 outliers
    r1 = metrics.evaluate_pair(a, gt, np.ones((1, 4), bool))
    r2 = metrics.evaluate_pair(b_pred, b, np.ones((1, 2), bool))
    per_image = metrics.aggregate([r1, r2])
    pooled = metrics.aggregate([r1, r2], pooled=True)
    assert per_image["Fl_all"] == pytest.approx((25 + 100) / 2)
    assert pooled["Fl_all"] == pytest.approx(100 * 3 / 6)
    assert per_image["EPE_all"] == pytest.approx((2.5 + 10) / 2)
    assert pooled["EPE_all"] == pytest.approx(30 / 6)


def test_size_mismatch_is_an_input_error():
    with pytest.raises(InputError, match="prediction is 3x2, ground truth 4x2"):
        metrics.evaluate_pair(np.zeros((2, 3, 2)), np.zeros((2, 4, 2)), np.ones((2, 4), bool))


def test_by_magnitude_bands_and_length_bias():
    # one row of pixels: |gt| 2, 8, 30 px (bands 0-5, 5-10, 20-40) and one 30 px pixel
    # that is not visible (noc False: left out of the table)
    gt = np.array([[[2.0, 0.0], [0.0, 8.0], [30.0, 0.0], [30.0, 0.0]]], np.float32)
    pred = gt * 0.8  # every flow 20 % too short
    valid = np.ones((1, 4), bool)
    noc = np.array([[True, True, True, False]])
    res = metrics.evaluate_pair(pred, gt, valid, noc)
    table = res["by_magnitude"]
    assert list(table) == ["0-5", "5-10", "20-40"]
    assert all(row["scale"] == pytest.approx(0.8) for row in table.values())
    assert table["20-40"] == {"share": pytest.approx(100 / 3), "EPE": pytest.approx(6.0),
                              "Fl": 100.0, "scale": pytest.approx(0.8), "pixels": 1}
    assert table["0-5"]["Fl"] == 0.0  # 0.4 px off: an inlier
    # pooled over images: a second image whose 30 px flow is 10 % too long
    gt2 = np.array([[[30.0, 0.0]]], np.float32)
    res2 = metrics.evaluate_pair(gt2 * 1.1, gt2, np.ones((1, 1), bool))  # no noc: all valid
    band = metrics.aggregate([res, res2])["by_magnitude"]["20-40"]
    assert band["pixels"] == 2 and band["scale"] == pytest.approx((24 + 33) / 60)
    assert band["EPE"] == pytest.approx((6 + 3) / 2)
