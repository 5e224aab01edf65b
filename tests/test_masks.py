"""Tests of helpers.core.masks: hand-computed hull masks and boxes."""

import numpy as np
import pytest

from helpers.core.masks import bbox_xywh, hull_mask, mask_bbox


def test_hull_mask_of_a_square_and_a_triangle():
    # a square with corners on whole pixels: OpenCV fills the boundary too, 11 x 11 pixels
    m = hull_mask([[10, 20], [20, 20], [20, 30], [10, 30], [15, 25]], (64, 48))
    assert m.shape == (48, 64) and m.dtype == bool
    assert m.sum() == 121 and m[20:31, 10:21].all()
    assert mask_bbox(m) == [10, 20, 11, 11]
    # the right triangle (0, 0), (10, 0), (0, 10): row v holds u = 0 .. 10 - v, so sum_v (11 - v) = 66 pixels
    t = hull_mask([[0, 0], [10, 0], [0, 10]], (32, 32))
    assert t.sum() == 66
    assert all(t[v, : 11 - v].all() and not t[v, 11 - v:].any() for v in range(11))


def test_hull_mask_drops_non_finite_rows_and_rounds():
    uv = [[10.4, 20.4], [19.6, 20.0], [np.nan, 5.0], [20.0, 29.6], [9.8, 30.2], [np.inf, np.inf]]
    assert np.array_equal(hull_mask(uv, (64, 48)), hull_mask([[10, 20], [20, 20], [20, 30], [10, 30]], (64, 48)))
    assert not hull_mask([[1.0, 1.0], [5.0, 5.0], [np.nan, 0.0]], (16, 16)).any()  # fewer than 3 points
    assert not hull_mask(np.zeros((0, 2)), (16, 16)).any()


def test_mask_bbox_empty_and_bad_shape():
    assert mask_bbox(np.zeros((5, 7), dtype=bool)) == [-1, -1, -1, -1]
    m = np.zeros((5, 7), dtype=np.uint8)
    m[4, 6] = 255
    assert mask_bbox(m) == [6, 4, 1, 1]
    with pytest.raises(ValueError, match=r"mask must be \(H, W\)"):
        mask_bbox(np.zeros((5, 7, 3)))


def test_bbox_xywh_of_points_clipped_and_not():
    uv = np.array([[-5.0, 2.0], [30.0, 12.5], [np.nan, 100.0]])
    assert bbox_xywh(uv) == [-5.0, 2.0, 35.0, 10.5]  # BOP's bbox_obj: unclipped
    assert bbox_xywh(uv, (20, 10)) == [0.0, 2.0, 19.0, 7.0]  # clipped to x <= 19, y <= 9
    assert bbox_xywh([[50.0, 50.0], [60.0, 70.0]], (20, 10)) == [-1, -1, -1, -1]  # outside the image
    assert bbox_xywh(np.full((3, 2), np.nan)) == [-1, -1, -1, -1]
