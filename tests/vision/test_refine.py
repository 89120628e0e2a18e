import dataclasses

import cv2
import numpy as np
import pytest

from services.vision.identify import in_plane_angle
from services.vision.refine import refine_detection
from services.vision.results import Detection


def _texture(rng, h=90, w=160):
    img = np.full((h, w, 3), 200, np.uint8)
    for _ in range(40):
        c = tuple(int(v) for v in rng.integers(0, 255, 3))
        cv2.circle(img, tuple(int(v) for v in rng.integers(0, (w, h))), int(rng.integers(3, 15)),
                   c, -1, cv2.LINE_AA)
        cv2.line(img, tuple(int(v) for v in rng.integers(0, (w, h))),
                 tuple(int(v) for v in rng.integers(0, (w, h))), c, 2, cv2.LINE_AA)
    return img


def _detection(hom, w, h):
    c = np.array([(w - 1) / 2, (h - 1) / 2])
    centre = cv2.perspectiveTransform(c.reshape(1, 1, 2), hom).reshape(2)
    e = np.zeros((0, 2), np.float32)
    return Detection("clip", None, "test", 0, 20, 20, 1.0, 200.0, None, centre,
                     in_plane_angle(hom, c), hom, e, e, np.zeros(0, bool))


def _scene(seed):
    rng = np.random.default_rng(seed)
    crop = _texture(rng)
    h, w = crop.shape[:2]
    ang = np.radians(rng.uniform(0, 360))
    s = rng.uniform(0.7, 1.3)
    true_h = np.array([[s * np.cos(ang), -s * np.sin(ang), 320.3],
                       [s * np.sin(ang), s * np.cos(ang), 241.7], [0, 0, 1.0]])
    true_h = true_h @ np.array([[1, 0, -(w - 1) / 2], [0, 1, -(h - 1) / 2], [0, 0, 1.0]])
    frame = np.full((480, 640, 3), 120, np.uint8)
    frame = cv2.warpPerspective(crop, true_h, (640, 480), dst=frame,
                                borderMode=cv2.BORDER_TRANSPARENT, flags=cv2.INTER_CUBIC)
    noise = rng.normal(0, 2.0, frame.shape)
    frame = np.clip(frame + noise, 0, 255).astype(np.uint8)
    return crop, frame, true_h


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_refinement_recovers_a_half_pixel_offset(seed):
    crop, frame, true_h = _scene(seed)
    h, w = crop.shape[:2]
    off = np.array([[1, 0, 0.6], [0, 1, -0.5], [0, 0, 1.0]])
    det = _detection(off @ true_h, w, h)
    truth = cv2.perspectiveTransform(np.array([[[(w - 1) / 2, (h - 1) / 2]]]), true_h).ravel()
    before = np.linalg.norm(det.centre - truth)
    res = refine_detection(frame, crop, det)
    assert res.refined and res.correlation > 0.9
    after = np.linalg.norm(res.detection.centre - truth)
    assert before > 0.7 and after < 0.1, (before, after)
    assert abs(res.detection.angle_deg - det.angle_deg) < 1.0
    assert "ECC-refined" in res.detection.detail


def test_the_centre_is_taken_at_the_objects_centre_when_the_model_has_one():
    # a model taught from an off-centre box knows where the object's centre is in its
    # crop; the refined centre must be that point, not the crop's centre (which would be
    # 25 px off and be thrown out as a wild jump)
    crop, frame, true_h = _scene(5)
    h, w = crop.shape[:2]
    obj = np.array([(w - 1) / 2 - 20.0, (h - 1) / 2 + 15.0])
    truth = cv2.perspectiveTransform(obj.reshape(1, 1, 2), true_h).reshape(2)
    off = np.array([[1, 0, 0.6], [0, 1, -0.5], [0, 0, 1.0]])
    det = _detection(off @ true_h, w, h)
    det = dataclasses.replace(det, centre=cv2.perspectiveTransform(
        obj.reshape(1, 1, 2), off @ true_h).reshape(2))
    res = refine_detection(frame, crop, det, centre_px=obj)
    assert res.refined, res
    assert np.linalg.norm(res.detection.centre - truth) < 0.1
    assert not refine_detection(frame, crop, det).refined  # the crop's centre: a jump


def test_a_wild_jump_is_not_trusted():
    crop, frame, true_h = _scene(4)
    h, w = crop.shape[:2]
    det = _detection(true_h, w, h)
    res = refine_detection(frame, crop, det, max_shift_px=1e-6)
    assert not res.refined and res.detection is det


def test_inputs_are_checked_and_not_modified():
    crop, frame, true_h = _scene(5)
    det = _detection(true_h, *crop.shape[1::-1])
    f0, c0 = frame.copy(), crop.copy()
    refine_detection(frame, crop, det)
    assert np.array_equal(frame, f0) and np.array_equal(crop, c0)
    with pytest.raises(ValueError, match="frame must be a uint8.*float64"):
        refine_detection(frame.astype(float), crop, det)
    with pytest.raises(ValueError, match="inset"):
        refine_detection(frame, crop, det, inset=0.5)
    import dataclasses

    with pytest.raises(ValueError, match="no homography"):
        refine_detection(frame, crop, dataclasses.replace(det, homography=None))
