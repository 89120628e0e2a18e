"""The hue–saturation histogram model and its back projection (paper III-B)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis.extra.numpy import arrays

from services.vision.histogram import (
    back_project,
    back_project_bins,
    back_projection_lut,
    histogram_image,
    hs_bin_index,
    hs_histogram,
)


def _bgr_of_hsv(h, s, v=255):
    return cv2.cvtColor(np.array([[[h, s, v]]], np.uint8), cv2.COLOR_HSV2BGR)[0, 0]


def test_bins_follow_opencv_hue_0_180_and_saturation_0_255():
    # Hue 30 (60 deg, yellow) -> bin 30*16//180 = 2; saturation 255 -> bin 15.
    img = np.array([[_bgr_of_hsv(30, 255), _bgr_of_hsv(179, 0), _bgr_of_hsv(0, 16)]], np.uint8)
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    idx = hs_bin_index(img)
    for k in range(3):
        h, s = int(hsv[0, k, 0]), int(hsv[0, k, 1])
        assert idx[0, k] == (h * 16 // 180) * 16 + s // 16
    assert idx[0, 0] == 2 * 16 + 15


def test_histogram_is_a_probability_distribution_matching_calchist():
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (37, 53, 3), dtype=np.uint8)
    hist = hs_histogram(img)
    assert hist.shape == (16, 16)
    assert hist.sum() == pytest.approx(1.0)
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    ref = cv2.calcHist([hsv], [0, 1], None, [16, 16], [0, 180, 0, 256])
    np.testing.assert_allclose(hist, ref / ref.sum(), atol=1e-12)


def test_histogram_mask_counts_only_selected_pixels():
    img = np.zeros((4, 4, 3), np.uint8)
    img[:2] = _bgr_of_hsv(30, 255)
    img[2:] = _bgr_of_hsv(120, 255)
    mask = np.zeros((4, 4), bool)
    mask[:2] = True
    hist = hs_histogram(img, mask=mask)
    assert hist[2, 15] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="no pixel"):
        hs_histogram(img, mask=np.zeros((4, 4), bool))
    with pytest.raises(ValueError, match="mask must be"):
        hs_histogram(img, mask=np.ones((3, 4), bool))


def test_back_projection_normalised_to_255_at_the_modal_bin():
    yellow, blue, grey = _bgr_of_hsv(30, 230), _bgr_of_hsv(110, 230), np.array([128] * 3, np.uint8)
    crop = np.zeros((10, 10, 3), np.uint8)
    crop[:] = yellow
    crop[:, :2] = blue   # 20 % blue, 80 % yellow
    hist = hs_histogram(crop)
    frame = np.stack([np.array([yellow, blue, grey], np.uint8)] * 2)
    bp = back_project(frame, hist)
    assert bp.dtype == np.uint8 and bp.shape == (2, 3)
    assert bp[0, 0] == 255                         # the model's most probable colour
    assert bp[0, 1] == round(255 * 0.2 / 0.8)      # relative probability
    assert bp[0, 2] == 0                           # a colour the model never saw


@settings(max_examples=40, deadline=None)
@given(arrays(np.uint8, (12, 17, 3)), arrays(np.uint8, (9, 11, 3)))
def test_back_projection_equals_opencv_calcbackproject(frame, crop):
    hist = hs_histogram(crop)
    ours = back_project(frame, hist)
    hsv = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)
    ref = cv2.calcBackProject([hsv], [0, 1], hist.astype(np.float32), [0, 180, 0, 256],
                              scale=255.0 / hist.max())
    # Same bins; at most one grey level apart from rounding a float32 product.
    assert np.abs(ours.astype(int) - ref.astype(int)).max() <= 1


def test_inputs_are_not_modified_and_bad_input_is_named():
    img = np.random.default_rng(0).integers(0, 256, (8, 8, 3), dtype=np.uint8)
    before = img.copy()
    hist = hs_histogram(img)
    hist_before = hist.copy()
    back_project(img, hist)
    np.testing.assert_array_equal(img, before)
    np.testing.assert_array_equal(hist, hist_before)
    with pytest.raises(ValueError, match=r"\(H, W, 3\) uint8"):
        hs_bin_index(img.astype(np.float32))
    with pytest.raises(ValueError, match=r"\(H, W, 3\) uint8"):
        hs_bin_index(img[..., 0])
    with pytest.raises(ValueError, match="histogram must be"):
        back_projection_lut(np.ones((8, 8)))
    with pytest.raises(ValueError, match="non-negative"):
        back_projection_lut(-np.ones((16, 16)))
    with pytest.raises(ValueError, match="bin_index"):
        back_project_bins(np.zeros((4, 4), np.int32), back_projection_lut(hist))


def test_histogram_image_shows_bins_by_colour_and_weight():
    hist = np.zeros((16, 16))
    hist[2, 15] = 1.0          # saturated yellow
    img = histogram_image(hist, cell_px=4)
    assert img.shape == (64, 64, 3) and img.dtype == np.uint8
    cell = img[2 * 4 + 1, 15 * 4 + 1]
    hsv = cv2.cvtColor(cell.reshape(1, 1, 3), cv2.COLOR_BGR2HSV)[0, 0].astype(int)
    assert hsv[0] * 16 // 180 == 2 and hsv[1] // 16 == 15 and hsv[2] == 255
    assert img[0:4, 0:4].max() == 0   # an empty bin is black
    with pytest.raises(ValueError):
        histogram_image(hist, cell_px=0)
