import numpy as np

from semarflow_core.flow_viz import error_image, flow_to_color


def _hue(rgb):
    import colorsys

    return colorsys.rgb_to_hsv(*(np.asarray(rgb) / 255.0))[0] * 360


def test_colour_wheel_directions_match_middlebury():
    flow = np.array([[[1, 0], [0, 1], [-1, 0], [0, -1], [0, 0]]], np.float32)
    img = flow_to_color(flow)
    right, down, left, up, zero = img[0]
    np.testing.assert_array_equal(right, (255, 0, 0))  # red
    assert 45 <= _hue(down) <= 65  # yellow
    assert 180 <= _hue(left) <= 200  # cyan-blue
    assert 250 <= _hue(up) <= 290  # violet
    np.testing.assert_array_equal(zero, (255, 255, 255))  # white at zero motion


def test_saturation_grows_with_magnitude_and_max_flow_normalises():
    flow = np.array([[[1, 0], [4, 0]]], np.float32)
    img = flow_to_color(flow)
    assert img[0, 0, 1] > img[0, 1, 1]  # smaller motion is paler
    same = flow_to_color(flow * 2, max_flow=8.0)
    np.testing.assert_array_equal(flow_to_color(flow, max_flow=4.0), same)


def test_error_image_blue_for_small_red_for_large_black_for_invalid():
    gt = np.zeros((1, 3, 2), np.float32)
    pred = gt.copy()
    pred[0, 1] = (60.0, 0.0)  # normalised error 20 -> last bin
    valid = np.array([[True, True, False]])
    img = error_image(pred, gt, valid)
    np.testing.assert_array_equal(img[0, 0], (49, 54, 149))
    np.testing.assert_array_equal(img[0, 1], (165, 0, 38))
    np.testing.assert_array_equal(img[0, 2], (0, 0, 0))
