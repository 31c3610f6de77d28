"""Geometry tests of occlusion and semantics-gated motion boundaries (hand-made flow)."""

import numpy as np
import pytest
import torch

from semarflow_core.boundaries import (
    BoundarySettings,
    flow_difference,
    motion_boundaries,
    occlusion_from_fb,
    semantic_edges,
)
from semarflow_core.errors import InputError
from semarflow_core.labels import BUILDING, CAR, ROAD, SIDEWALK

H, W = 40, 60
Y0, Y1, X0, X1 = 10, 30, 20, 40  # the object's box (rows Y0..Y1-1, cols X0..X1-1)
DX = 6.0  # the object moves right by 6 px, the background is static


def scene():
    """Flow and trainIds of a car moving right over a static road/building scene."""
    fw = np.zeros((H, W, 2), np.float32)
    fw[Y0:Y1, X0:X1, 0] = DX
    bw = np.zeros((H, W, 2), np.float32)
    bw[Y0:Y1, X0 + int(DX):X1 + int(DX), 0] = -DX  # frame-2 pixels of the car
    labels = np.full((H, W), BUILDING, np.uint8)
    labels[H // 2:] = ROAD
    labels[Y0:Y1, X0:X1] = CAR
    return fw, bw, labels


def box_edge_distance(shape=(H, W)):
    """Chebyshev distance of each pixel to the two-pixel band straddling the box edge."""
    yy, xx = np.mgrid[:shape[0], :shape[1]]
    inside = (yy >= Y0) & (yy < Y1) & (xx >= X0) & (xx < X1)
    d_in = np.minimum.reduce([yy - Y0, Y1 - 1 - yy, xx - X0, X1 - 1 - xx])
    d_out = np.maximum(np.maximum(Y0 - yy, yy - (Y1 - 1)), np.maximum(X0 - xx, xx - (X1 - 1)))
    return np.where(inside, d_in, d_out - 1)


def test_occlusion_marks_background_covered_by_the_moving_car():
    fw, bw, _ = scene()
    occ = occlusion_from_fb(fw, bw)
    assert occ.dtype == bool and occ.shape == (H, W)
    # in frame 1, background just right of the car is covered in frame 2 (the car moves on it)
    expected = np.zeros((H, W), bool)
    expected[Y0:Y1, X1:X1 + int(DX)] = True
    np.testing.assert_array_equal(occ, expected)


def test_occlusion_consistent_flow_is_visible_and_out_of_frame_is_occluded():
    fw = np.full((8, 10, 2), 2.0, np.float32)
    bw = -fw
    occ = occlusion_from_fb(fw, bw)
    # pixels whose target leaves the frame see zero backward flow (zero padding) -> occluded
    assert occ[:, -2:].all() and occ[-2:].all()
    assert not occ[:5, :7].any()


def test_occlusion_numpy_and_torch_agree():
    rng = np.random.default_rng(1)
    fw = rng.normal(0, 3, (24, 32, 2)).astype(np.float32)
    bw = rng.normal(0, 3, (24, 32, 2)).astype(np.float32)
    occ_np = occlusion_from_fb(fw, bw)
    t = lambda a: torch.from_numpy(a).permute(2, 0, 1)[None]  # noqa: E731
    occ_t = occlusion_from_fb(t(fw), t(bw))
    assert occ_t.shape == (1, 24, 32) and occ_t.dtype == torch.bool
    # cv2.remap interpolates with 1/32 px weights: allow a handful of borderline pixels
    assert (occ_t[0].numpy() != occ_np).mean() < 0.01
    fw_s, bw_s, _ = scene()
    np.testing.assert_array_equal(occlusion_from_fb(t(fw_s), t(bw_s))[0].numpy(),
                                  occlusion_from_fb(fw_s, bw_s))


def test_occlusion_rejects_bad_shapes():
    with pytest.raises(InputError):
        occlusion_from_fb(np.zeros((4, 4, 2)), np.zeros((4, 5, 2)))
    with pytest.raises(InputError):
        occlusion_from_fb(torch.zeros(1, 3, 4, 4), torch.zeros(1, 3, 4, 4))


def test_flow_difference_is_zero_on_smooth_flow_and_dx_at_edges():
    fw, _, _ = scene()
    d = flow_difference(fw)
    dist = box_edge_distance()
    np.testing.assert_allclose(d[dist == 0], DX)
    assert (d[dist > 0] == 0).all()


def test_ungated_boundary_is_the_two_pixel_band_on_the_object_edge():
    fw, _, _ = scene()
    mb = motion_boundaries(fw)
    np.testing.assert_array_equal(mb, box_edge_distance() == 0)


def test_relative_threshold_ignores_smooth_large_flow():
    # forward ego motion: flow grows linearly from the centre (0.8 px per px), no edges
    yy, xx = np.mgrid[:H, :W].astype(np.float32)
    fw = np.dstack([(xx - W / 2) * 0.8, (yy - H / 2) * 0.8]).astype(np.float32)
    assert motion_boundaries(fw, threshold=1.0, relative=0.0).any()  # 3x3 range = 2.26 px
    far = np.hypot(xx - W / 2, yy - H / 2) * 0.8 > 2.26 / 0.1
    mb = motion_boundaries(fw, threshold=1.0, relative=0.1)
    assert not mb[far].any()


def test_semantic_gate_keeps_car_edges_and_drops_non_class_edges():
    fw, _, labels = scene()
    # a spurious flow edge along the road/building border (no boundary class involved)
    fw[H // 2:, :, 1] += 3.0
    fw[Y0:Y1, X0:X1, 1] = 0.0
    ungated = motion_boundaries(fw)
    assert ungated[H // 2, :10].all()
    gated = motion_boundaries(fw, labels, semantic_radius=2)
    dist = box_edge_distance()
    assert gated[dist == 0].all()  # all of the car's edge
    assert not gated[dist > 2].any()  # the road/building edge only near the car
    assert gated[H // 2, X1 + 1:X1 + 3].all() and not gated[H // 2, X1 + 3:].any()
    gated0 = motion_boundaries(fw, labels, semantic_radius=0)
    assert gated0.sum() < gated.sum() and gated0[dist == 0].all()


def test_semantic_radius_limits_the_distance_to_a_class_edge():
    fw, _, labels = scene()
    shifted = np.roll(labels, 4, axis=1)  # segmentation 4 px off the flow edge
    assert not motion_boundaries(fw, shifted, semantic_radius=1)[:, :X0 - 1].any()
    assert motion_boundaries(fw, shifted, semantic_radius=6).sum() > 0
    only_road = np.where(labels == CAR, SIDEWALK, labels).astype(np.uint8)
    assert not motion_boundaries(fw, only_road).any()  # no class edges at all
    assert motion_boundaries(fw, only_road, classes=(SIDEWALK,)).any()


def test_semantic_edges_involve_a_class():
    lab = np.zeros((5, 6), np.uint16)
    lab[:, 3:] = 1
    lab[2, 0] = CAR
    e = semantic_edges(lab, (CAR,))
    assert e[1:4, 0:2].all() and not e[:, 3:].any()


@pytest.mark.parametrize("kwargs", [dict(threshold=-1), dict(relative=float("nan")),
                                    dict(semantic_radius=-1), dict(semantic_radius=1.5),
                                    dict(classes=(19,))])
def test_invalid_settings_rejected(kwargs):
    with pytest.raises(InputError):
        BoundarySettings(**kwargs)
    with pytest.raises(InputError):
        motion_boundaries(np.zeros((4, 4, 2), np.float32), **kwargs)


def test_shape_errors():
    with pytest.raises(InputError, match="differ in size"):
        motion_boundaries(np.zeros((4, 4, 2), np.float32), np.zeros((4, 5), np.uint8))
    with pytest.raises(InputError):
        motion_boundaries(np.zeros((4, 4), np.float32))
    with pytest.raises(InputError):
        semantic_edges(np.zeros((4, 4), np.float32), (CAR,))


def test_radius_paths_agree_with_a_brute_force_distance():
    from semarflow_core.boundaries import _within_radius

    rng = np.random.default_rng(3)
    edges = rng.random((30, 40)) > 0.97
    pts = np.argwhere(edges)
    yy, xx = np.mgrid[:30, :40]
    d2 = ((yy[..., None] - pts[:, 0]) ** 2 + (xx[..., None] - pts[:, 1]) ** 2).min(axis=2)
    for r in (1, 3, 10, 11, 14):
        np.testing.assert_array_equal(_within_radius(edges, r), d2 <= r * r)


def test_non_finite_flow_is_treated_as_zero():
    fw, _, _ = scene()
    fw[0, 0] = np.nan
    assert motion_boundaries(fw).sum() == (box_edge_distance() == 0).sum()
