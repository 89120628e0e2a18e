"""The colour model of an operator's box leaves out the table around the object."""

import cv2
import numpy as np
import pytest

from services.vision.histogram import back_project, hs_histogram, object_histogram

BEIGE, WHITE = (170, 200, 215), (235, 235, 235)


def _scene(angle=25.0):
    rng = np.random.default_rng(3)
    img = np.empty((400, 600, 3), np.uint8)
    img[:] = BEIGE
    img = np.clip(img + rng.normal(0, 3, img.shape), 0, 255).astype(np.uint8)
    boxes = {}
    # a printed yellow top spreads over many H-S bins (ink edges, noise on dark print);
    # the white one is low-saturation grey; the table is one beige bin
    hsv = np.empty(img.shape, np.uint8)
    hsv[..., 0] = rng.integers(20, 36, img.shape[:2])
    hsv[..., 1] = rng.integers(110, 256, img.shape[:2])
    hsv[..., 2] = 225
    yellow = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)
    for name, cx in (("yellow", 170), ("white", 430)):
        rect = ((cx, 200), (70, 150), angle)
        pts = cv2.boxPoints(rect).astype(np.int32)
        mask = np.zeros(img.shape[:2], np.uint8)
        cv2.fillConvexPoly(mask, pts, 1)
        if name == "yellow":
            img[mask.astype(bool)] = yellow[mask.astype(bool)]
        else:
            img[mask.astype(bool)] = WHITE
        boxes[name] = (pts, cv2.boundingRect(pts))
    return img, boxes


def _score(img, hist, pts):
    bp = back_project(img, hist)
    mask = np.zeros(img.shape[:2], np.uint8)
    cv2.fillConvexPoly(mask, pts, 1)
    return float(bp[mask.astype(bool)].mean())


def test_a_loose_box_still_models_the_object_not_the_table():
    img, boxes = _scene()
    ypts, yroi = boxes["yellow"]
    x, y, w, h = yroi
    plain = hs_histogram(img[y:y + h, x:x + w])
    model = object_histogram(img, yroi)
    wpts = boxes["white"][0]
    # with the plain histogram the table's bin dominates, and the yellow object scores
    # low on its own model; with the table weighted out it scores high, the white low
    assert _score(img, plain, ypts) < 100
    assert _score(img, model, ypts) > 150
    assert _score(img, model, wpts) < 20
    assert model.sum() == pytest.approx(1.0)


def test_an_object_coloured_like_its_surroundings_keeps_the_plain_histogram():
    img = np.full((200, 200, 3), WHITE, np.uint8)
    roi = (60, 60, 80, 80)
    assert np.array_equal(object_histogram(img, roi), hs_histogram(img[60:140, 60:140]))


def test_a_box_filling_the_image_has_no_ring_and_keeps_the_plain_histogram():
    img, _ = _scene()
    roi = (0, 0, img.shape[1], img.shape[0])
    assert np.array_equal(object_histogram(img, roi), hs_histogram(img))


def test_bad_roi_is_named():
    img, _ = _scene()
    with pytest.raises(ValueError, match=r"roi \(590, 0, 50, 50\) is not inside the 600x400"):
        object_histogram(img, (590, 0, 50, 50))
