"""Identification on synthetic scenes with exact ground truth: geometry, colour,
rejection reasons, several instances, shared frame features, the angle."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from services.vision import identify as identify_mod
from services.vision.colour import IGNORED, balance_gains, illuminant, light_bins, light_lut
from services.vision.features import DetectorSettings, RatioMatcher
from services.vision.histogram import back_project
from services.vision.identify import Identifier, OutlineLimits, outline_problem
from services.vision.models import Thresholds, teach
from services.vision.results import Rejection
from tests.vision import synthetic

SIFT = DetectorSettings.of("SIFT")
ROI = (245, 200, 150, 80)


def _patch(colour, seed=1):
    return synthetic.tint(synthetic.print_pattern(seed), colour)


@pytest.fixture(scope="module")
def yellow():
    img = synthetic.scene([(_patch(synthetic.YELLOW), (319.5, 239.5), 0.0)], seed=5)
    return teach(img, ROI, name="yellow", detector=SIFT)


@pytest.fixture(scope="module")
def identifier(yellow):
    return Identifier([yellow], detector=SIFT)


def _near(det, xy, tol=2.0):
    return det.centre is not None and float(np.hypot(*(det.centre - xy))) < tol


def _angle_diff(a, b):
    return abs((a - b + 180.0) % 360.0 - 180.0)


def test_yellow_found_white_rejected_for_colour(identifier):
    frame = synthetic.scene([(_patch(synthetic.YELLOW), (150, 330), 37.0),
                             (_patch(synthetic.WHITE), (460, 150), 200.0)], seed=11)
    before = frame.copy()
    res = identifier.identify(frame)
    np.testing.assert_array_equal(frame, before)
    acc = res.accepted
    assert len(acc) == 1 and _near(acc[0], (150, 330))
    assert _angle_diff(acc[0].angle_deg, 37.0) < 1.5
    assert acc[0].colour_score > 150 and acc[0].inliers >= 12
    white = [d for d in res.rejected if _near(d, (460, 150))]
    assert len(white) == 1 and white[0].reason is Rejection.WRONG_COLOUR
    assert white[0].colour_score < 20 and "colour" in white[0].detail

    # Without the colour check the white print passes on geometry alone.
    geo = Identifier([identifier.models[0]], detector=SIFT, check_colour=False).identify(frame)
    assert sorted(_near(d, (460, 150)) for d in geo.accepted) == [False, True]
    assert all(d.colour_score is None for d in geo.detections)


@pytest.mark.parametrize("angle", [0.0, 90.0, 145.0, 181.0, 270.0, 333.0])
def test_angle_is_the_model_x_axis_direction_in_0_360(identifier, angle):
    frame = synthetic.scene([(_patch(synthetic.YELLOW), (330, 240), angle)], seed=int(angle))
    (det,) = identifier.identify(frame).accepted
    assert 0.0 <= det.angle_deg < 360.0
    assert _angle_diff(det.angle_deg, angle) < 1.5
    assert _near(det, (330, 240), tol=1.5)
    # The outline is the crop's rectangle, turned by the angle about the centre.
    a = math.radians(angle)
    x_axis = det.corners[1] - det.corners[0]
    assert np.linalg.norm(x_axis) == pytest.approx(150, rel=0.03)
    np.testing.assert_allclose(x_axis / np.linalg.norm(x_axis), (math.cos(a), math.sin(a)),
                               atol=0.03)


def test_several_instances_are_all_found(identifier):
    spots = [(130, 120), (480, 130), (320, 370)]
    frame = synthetic.scene([(_patch(synthetic.YELLOW), xy, a)
                             for xy, a in zip(spots, (10.0, 100.0, 250.0), strict=True)], seed=3)
    res = identifier.identify(frame)
    assert len(res.accepted) == 3
    for xy in spots:
        assert sum(_near(d, xy) for d in res.accepted) == 1
    assert sorted(d.instance for d in res.accepted) == [0, 1, 2]


def test_scaled_instance_found_with_scale_in_the_outline(identifier):
    frame = synthetic.scene([(_patch(synthetic.YELLOW), (320, 240), 60.0, 1.4)], seed=4)
    (det,) = identifier.identify(frame).accepted
    assert np.linalg.norm(det.corners[1] - det.corners[0]) == pytest.approx(150 * 1.4, rel=0.03)


def test_no_object_reports_too_few_matches(identifier):
    res = identifier.identify(synthetic.scene([], seed=9))
    (det,) = res.detections
    assert det.reason is Rejection.TOO_FEW_MATCHES and det.corners is None
    assert "matches" in det.detail


def test_featureless_frame_reports_too_few_matches(identifier):
    res = identifier.identify(np.zeros((480, 640, 3), np.uint8))
    assert len(res.frame_features) == 0
    assert [d.reason for d in res.detections] == [Rejection.TOO_FEW_MATCHES]


def test_other_print_is_not_the_model(identifier):
    res = identifier.identify(synthetic.scene([(_patch(synthetic.YELLOW, seed=77),
                                                (320, 240), 20.0)], seed=2))
    assert res.accepted == ()


def test_implausible_outline_is_a_bad_homography(yellow):
    frame = synthetic.scene([(_patch(synthetic.YELLOW), (320, 240), 30.0)], seed=6)
    res = Identifier([yellow], detector=SIFT,
                     limits=OutlineLimits(max_scale=0.5)).identify(frame)
    assert res.accepted == ()
    bad = [d for d in res.detections if d.reason is Rejection.BAD_HOMOGRAPHY]
    assert bad and "scale" in bad[0].detail and bad[0].inliers >= 12


def test_min_inliers_is_per_model(yellow):
    frame = synthetic.scene([(_patch(synthetic.YELLOW), (320, 240), 30.0)], seed=6)
    # Thresholds are edited after teaching (the library's editor): a stricter copy.
    strict = dataclasses.replace(yellow, name="strict", thresholds=Thresholds(min_inliers=500))
    res = Identifier([yellow, strict], detector=SIFT).identify(frame)
    assert [d.model_name for d in res.accepted] == ["yellow"]
    (s,) = res.for_model("strict")
    assert s.reason is Rejection.TOO_FEW_MATCHES and "< 500" in s.detail


def test_frame_features_computed_once_for_all_models(yellow, monkeypatch):
    img = synthetic.scene([(_patch(synthetic.YELLOW), (319.5, 239.5), 0.0)], seed=5)
    models = [yellow] + [teach(img, ROI, name=f"m{k}", detector=SIFT) for k in range(4)]
    idf = Identifier(models, detector=SIFT)
    calls = []
    real = identify_mod.detect_features

    def counting(image, detector, **kw):
        calls.append(image.shape)
        return real(image, detector, **kw)

    monkeypatch.setattr(identify_mod, "detect_features", counting)
    frame = synthetic.scene([(_patch(synthetic.YELLOW), (200, 200), 45.0)], seed=8)
    res = idf.identify(frame)
    assert calls == [frame.shape]
    assert {d.model_name for d in res.accepted} == {"yellow", "m0", "m1", "m2", "m3"}
    assert len({d.timings.detect_ms for d in res.detections}) == 1


def test_results_carry_overlay_data_and_are_read_only(identifier, yellow):
    frame = synthetic.scene([(_patch(synthetic.YELLOW), (300, 250), 15.0)], seed=12)
    res = identifier.identify(frame, back_projections=True)
    (det,) = res.accepted
    assert det.model_points.shape == det.frame_points.shape == (det.n_matches, 2)
    assert det.inlier_mask.sum() == det.inliers and 0 < det.inlier_ratio <= 1
    assert det.homography.shape == (3, 3) and det.corners.shape == (4, 2)
    for a in (det.corners, det.centre, det.frame_points, res.frame_features.points):
        assert not a.flags.writeable
    np.testing.assert_array_equal(res.back_projections["yellow"],
                                  back_project(frame, yellow.histogram))
    # The colour score is the mean back projection over the outline's pixels, relative
    # to the model's own over its crop (200 = as the taught box).
    mask = np.zeros(frame.shape[:2], np.uint8)
    cv2.fillConvexPoly(mask, np.round(det.corners * 16).astype(np.int32), 1, cv2.LINE_8, shift=4)
    # A model taught now decides on its light-stable colour (services.vision.colour):
    # the frame corrected to the teaching light, the achromatic bin, clipped pixels out.
    gains = balance_gains(yellow.reference_bgr, illuminant(frame))
    light = light_lut(yellow.light_histogram)[light_bins(frame, gains)]
    counted = (mask > 0) & (light_bins(frame) != IGNORED)
    assert det.colour_score == pytest.approx(
        200 * light[counted].mean() / yellow.light_self_score, abs=1e-6)
    # A model of the second format (no light-stable colour) is scored the paper's way.
    old = dataclasses.replace(yellow, light_histogram=None, reference_bgr=None)
    (det_old,) = Identifier([old], detector=DetectorSettings.of("SIFT")).identify(frame).accepted
    bp = back_project(frame, yellow.histogram)
    assert det_old.colour_score == pytest.approx(
        200 * bp[mask > 0].mean() / yellow.colour_self_score, abs=1e-6)
    t = det.timings
    assert min(t.detect_ms, t.match_ms, t.homography_ms, t.colour_ms) > 0
    assert res.timings.total_ms >= t.total_ms
    assert len(res.frame_features) > 100 and res.detector == "SIFT"
    assert identifier.model_features("yellow").points.shape[1] == 2
    d = det.to_dict()
    assert d["accepted"] and d["reason"] is None and len(d["corners"]) == 4


@pytest.mark.parametrize("name", ["ORB", "AKAZE"])
def test_binary_detectors_work_too(name):
    det_settings = DetectorSettings.of(name)
    img = synthetic.scene([(_patch(synthetic.YELLOW), (319.5, 239.5), 0.0)], seed=5)
    m = teach(img, ROI, name="yellow", detector=det_settings)
    frame = synthetic.scene([(_patch(synthetic.YELLOW), (200, 300), 120.0),
                             (_patch(synthetic.WHITE), (470, 160), 10.0)], seed=13)
    res = Identifier([m], detector=det_settings).identify(frame)
    assert len(res.accepted) == 1 and _near(res.accepted[0], (200, 300), tol=3.0)
    assert _angle_diff(res.accepted[0].angle_deg, 120.0) < 2.0


def test_bad_input_is_refused_with_what_arrived(identifier, yellow):
    with pytest.raises(ValueError, match="uint8"):
        identifier.identify(np.zeros((48, 64, 3), np.float32))
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        identifier.identify(np.zeros((48, 64), np.uint8))
    with pytest.raises(KeyError, match="unknown models"):
        identifier.identify(synthetic.table(), names=["nope"])
    with pytest.raises(ValueError, match="unique"):
        Identifier([yellow, yellow], detector=SIFT)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ratio_matcher_equals_opencv_brute_force_knn(seed):
    rng = np.random.default_rng(seed)
    frame = rng.random((700, 64), np.float32)
    frame /= np.linalg.norm(frame, axis=1, keepdims=True)
    noisy = frame[rng.choice(700, 90)] + rng.normal(0, 0.03, (90, 64)).astype(np.float32)
    model = np.vstack([noisy, rng.random((60, 64), np.float32)]).astype(np.float32)
    ours = RatioMatcher(model, norm=cv2.NORM_L2).match(frame, ratio=0.75)
    knn = cv2.BFMatcher(cv2.NORM_L2).knnMatch(frame, model, k=2)
    ref = np.array([(m[0].queryIdx, m[0].trainIdx) for m in knn
                    if m[0].distance < 0.75 * m[1].distance]).reshape(-1, 2)
    assert len(ref) > 50
    np.testing.assert_array_equal(ours, ref)
    with pytest.raises(ValueError, match="ratio"):
        RatioMatcher(model, norm=cv2.NORM_L2).match(frame, ratio=1.0)
    with pytest.raises(ValueError, match="do not fit"):
        RatioMatcher(model, norm=cv2.NORM_L2).match(frame[:, :32], ratio=0.7)


def test_outline_checks():
    size = (100, 50)
    ok = np.array([[0, 0], [100, 0], [100, 50], [0, 50]], float) + 200
    assert outline_problem(ok, size) is None
    assert outline_problem(ok[::-1], size) == "mirrored"
    assert outline_problem(ok[[0, 2, 1, 3]], size) == "not convex"          # bow-tie
    assert "area" in outline_problem(ok * 0.01, size)
    assert "scale" in outline_problem((ok - 200) * 6, size)
    skew = np.array([[0, 0], [100, 0], [70, 50], [30, 50]], float)
    assert outline_problem(skew, size, limits=OutlineLimits(max_side_ratio=2.0)) is not None
    assert outline_problem(np.full((4, 2), np.nan), size) == "outline not finite"
