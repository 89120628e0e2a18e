"""The hue–saturation histogram model and its back projection (paper III-B)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from services.vision.histogram import (
    MIN_OBJECT_SHARE,
    TAUGHT_SCORE,
    HistogramError,
    back_project,
    back_project_bins,
    back_projection_lut,
    background_ring,
    colour_model,
    histogram_image,
    hs_bin_index,
    hs_histogram,
    mean_back_projection,
    remove_background,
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
    with pytest.raises(HistogramError):
        histogram_image(hist, cell_px=0)


# -- the object's colour: background taken out, scores relative to the model's own ------

TABLE, BRIGHT_YELLOW, DARK_YELLOW = (168, 190, 205), (40, 215, 240), (8, 43, 48)


def _table(shape=(300, 400), seed=0):
    rng = np.random.default_rng(seed)
    img = np.empty((*shape, 3), np.uint8)
    img[:] = TABLE
    return np.clip(img + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8)


def _put(img, centre, angle, colour, *, size=(60, 120), print_colour=None, seed=1):
    """A rotated rectangle of ``colour``, its print (random squares) in ``print_colour``;
    returns its (4, 2) int32 corners."""
    pts = cv2.boxPoints((centre, size, angle)).astype(np.int32)
    mask = np.zeros(img.shape[:2], np.uint8)
    cv2.fillConvexPoly(mask, pts, 1)
    img[mask.astype(bool)] = colour
    if print_colour is not None:
        rng = np.random.default_rng(seed)
        ink = np.zeros(img.shape[:2], np.uint8)
        for _ in range(40):
            x, y = (rng.uniform(-0.4, 0.4, 2) * size).round().astype(int) + np.asarray(centre, int)
            ink[y - 3:y + 3, x - 3:x + 3] = 1
        img[(ink & mask).astype(bool)] = print_colour
    return pts


def _score(img, model, pts):
    mask = np.zeros(img.shape[:2], np.uint8)
    cv2.fillConvexPoly(mask, pts.astype(np.int32), 1)
    bp = back_project(img, model.histogram)
    return TAUGHT_SCORE * float(bp[mask.astype(bool)].mean()) / model.self_score


def _box_quad(roi):
    x, y, w, h = roi
    return np.array([[x, y], [x + w - 1, y], [x + w - 1, y + h - 1], [x, y + h - 1]])


def test_background_share_is_the_intersection_with_the_ring():
    table = np.zeros((16, 16))
    table[1, 2], table[1, 3] = 0.6, 0.4
    obj = np.zeros((16, 16))
    obj[2, 13], obj[2, 12] = 0.8, 0.2
    box = 0.3 * table + 0.7 * obj
    kept, share = remove_background(box, table)
    assert share == pytest.approx(0.3)
    np.testing.assert_allclose(kept, 0.7 * obj, atol=1e-12)
    # a neighbouring white object in the ring neither hides the table's share (a
    # minimum-ratio estimate min(box / ring) would be 0 because of its bins) nor leaves
    # table in the object (as subtracting share x ring would: the ring is 60 % table)
    white = np.zeros((16, 16))
    white[5, 0] = 1.0
    kept, share = remove_background(box * 7, 0.6 * table + 0.4 * white)   # any scale
    assert share == pytest.approx(0.3)
    np.testing.assert_allclose(kept, 0.7 * obj, atol=1e-12)
    # all background: nothing is left
    kept, share = remove_background(table, table)
    assert share == pytest.approx(1.0) and kept.sum() == pytest.approx(0.0)
    for bad in (np.zeros((16, 16)), np.ones((4, 4)), -table):
        with pytest.raises(HistogramError):
            remove_background(bad, table)
        with pytest.raises(HistogramError):
            remove_background(box, bad)


def test_ring_around_a_box_is_clipped_at_the_border_or_missing():
    img = _table()
    hist, n = background_ring(img, (100, 100, 80, 40))
    assert hist.sum() == pytest.approx(1.0)
    assert n == (80 + 2 * 20) * (40 + 2 * 10) - 80 * 40         # 25 % each side
    hist, n = background_ring(img, (0, 0, 80, 40))               # clipped at the corner
    assert n == (80 + 20) * (40 + 10) - 80 * 40
    assert background_ring(img, (0, 0, 400, 300)) is None         # the box fills the image
    with pytest.raises(HistogramError, match=r"roi \(390, 0, 20, 20\) is empty or not inside"):
        background_ring(img, (390, 0, 20, 20))
    with pytest.raises(HistogramError, match="ring"):
        background_ring(img, (10, 10, 20, 20), ring=0.0)
    with pytest.raises(HistogramError, match="four integers"):
        background_ring(img, (10, 10, 20))


def test_colour_score_does_not_depend_on_how_loose_the_box_is():
    img = _table((300, 580))
    taught = _put(img, (110, 150), 30.0, BRIGHT_YELLOW, print_colour=DARK_YELLOW)
    _put(img, (290, 150), 30.0, BRIGHT_YELLOW, print_colour=DARK_YELLOW)   # another one
    _put(img, (470, 150), 30.0, (235, 235, 235), print_colour=(40, 40, 40))  # white
    x, y, w, h = cv2.boundingRect(taught)
    boxes = {"inside": (x + 22, y + 22, w - 44, h - 44), "bounding": (x, y, w, h),
             "loose": (x - 12, y - 12, w + 24, h + 24)}
    for name, roi in boxes.items():
        m = colour_model(img, roi)
        assert m.histogram.sum() == pytest.approx(1.0) and not m.background_like
        assert m.object_share == pytest.approx(1 - m.background_share)
        # the box scores TAUGHT_SCORE on itself by construction ...
        assert _score(img, m, _box_quad(roi)) == pytest.approx(TAUGHT_SCORE, rel=1e-9)
        # ... and the other yellow clip as much, in the box moved onto it (the outline
        # identification draws), however loose the box; the white clip nothing
        assert _score(img, m, _box_quad(roi) + (180, 0)) == pytest.approx(TAUGHT_SCORE,
                                                                          rel=0.03), name
        assert _score(img, m, _box_quad(roi) + (360, 0)) < 5, name
        # the table around scores nothing; around the box inside the clip is clip
        assert (m.ring_score > 50) if name == "inside" else (m.ring_score < 10), \
            (name, m.ring_score)
    assert colour_model(img, boxes["loose"]).background_share > 0.5
    # The whole box's histogram (no background taken out) lets the white clip in
    # through the table in the loose box's corners.
    lx, ly, lw, lh = boxes["loose"]
    lut = back_projection_lut(hs_histogram(img[ly:ly + lh, lx:lx + lw]))
    bins = hs_bin_index(img)
    own = mean_back_projection(bins[ly:ly + lh, lx:lx + lw], lut)
    on_white = np.zeros(img.shape[:2], bool)
    on_white[ly:ly + lh, lx + 360:lx + 360 + lw] = True
    assert TAUGHT_SCORE * mean_back_projection(bins, lut, mask=on_white) / own > 100


def test_an_object_coloured_like_its_surroundings_keeps_the_whole_box():
    img = _table()
    roi = (100, 100, 80, 60)
    m = colour_model(img, roi)
    assert m.background_like and m.background_share > 1 - MIN_OBJECT_SHARE
    np.testing.assert_array_equal(m.histogram, m.box_histogram)
    assert m.ring_score > 150                                      # the table passes
    # a box filling the image has no ring: the whole box, no share
    m = colour_model(img, (0, 0, 400, 300))
    assert m.ring_histogram is None and m.background_share is None and m.ring_score is None
    assert m.object_share == 1.0 and not m.background_like
    np.testing.assert_array_equal(m.histogram, hs_histogram(img))


def test_colour_model_bad_input_is_named_and_input_not_modified():
    img = _table()
    before = img.copy()
    colour_model(img, (10, 10, 50, 50))
    np.testing.assert_array_equal(img, before)
    with pytest.raises(HistogramError, match=r"\(H, W, 3\) uint8"):
        colour_model(img[..., 0], (10, 10, 5, 5))
    with pytest.raises(HistogramError, match="empty or not inside"):
        colour_model(img, (10, 10, 0, 5))
    with pytest.raises(HistogramError, match="no pixel"):
        mean_back_projection(hs_bin_index(img), back_projection_lut(np.ones((16, 16))),
                             mask=np.zeros(img.shape[:2], bool))
    with pytest.raises(HistogramError, match="mask must be"):
        mean_back_projection(hs_bin_index(img), back_projection_lut(np.ones((16, 16))),
                             mask=np.zeros((3, 3), bool))


@settings(max_examples=40, deadline=None)
@given(arrays(np.uint8, (24, 30, 3)), st.integers(0, 29), st.integers(0, 23),
       st.integers(1, 30), st.integers(1, 24))
def test_colour_model_of_any_box_is_a_distribution_with_a_positive_self_score(img, x, y, w, h):
    w, h = min(w, 30 - x), min(h, 24 - y)
    m = colour_model(img, (x, y, w, h))
    assert m.histogram.sum() == pytest.approx(1.0) and np.all(m.histogram >= 0)
    assert m.self_score > 0
    assert (m.background_share is None) == (m.ring_histogram is None) == (m.ring_score is None)
    if m.background_share is not None:
        assert 0.0 <= m.background_share <= 1.0 and m.ring_score >= 0
