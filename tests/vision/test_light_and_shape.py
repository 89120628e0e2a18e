"""Issue 12 on synthetic scenes: the light-stable colour check, the texture-poor shape
method, second-format models and the findability report's wording."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from services.vision.colour import (
    ACHROMATIC,
    IGNORED,
    balance_gains,
    illuminant,
    light_bins,
)
from services.vision.features import DetectorSettings
from services.vision.findability import FindabilityReport, SelfTestView
from services.vision.identify import Identifier
from services.vision.models import ModelLibrary, teach
from services.vision.results import Rejection
from tests.vision import synthetic

SURF = DetectorSettings.of("SURF")
MAGENTA = (150, 40, 200)


def _cast(frame: np.ndarray, gains) -> np.ndarray:
    """The camera's white balance moved: one gain per channel (B, G, R), clipped."""
    return cv2.transform(frame, np.diag(np.asarray(gains, np.float32)))


def _plain(w: int, h: int, bgr=MAGENTA) -> np.ndarray:
    return np.full((h, w, 3), bgr, np.uint8)


def _white_clip_model():
    grey = synthetic.print_pattern(3)
    frame = synthetic.scene([(synthetic.tint(grey, synthetic.WHITE), (320, 240), 0.0)], seed=4)
    return teach(frame, (250, 205, 140, 70), name="white", detector=SURF), grey


def test_gains_undo_a_white_balance_shift_and_grey_stays_achromatic():
    frame = synthetic.scene([(_plain(80, 60, (200, 200, 200)), (300, 200), 0.0)], seed=1)
    ref = illuminant(frame)
    shifted = _cast(frame, (1.08, 1.0, 0.92))
    est = illuminant(shifted)
    np.testing.assert_allclose(balance_gains(ref, est), (1 / 1.08, 1.0, 1 / 0.92), rtol=0.02)
    grey = np.s_[185:215, 275:325]
    # uncorrected, an 8 % shift gives the grey patch a hue (saturation 0.15 > 0.1) ...
    assert np.mean(light_bins(shifted)[grey] == ACHROMATIC) < 0.2
    # ... corrected to the teaching light it is achromatic again
    assert np.mean(light_bins(shifted, balance_gains(ref, est))[grey] == ACHROMATIC) > 0.95
    # an over-exposed frame gives no estimate (its background clips): no correction
    assert illuminant(_cast(frame, (1.5, 1.5, 1.5))) is None
    # partly clipped pixels do not vote; wholly clipped ones are white (achromatic)
    px = np.array([[[40, 255, 255], [255, 255, 255], [40, 200, 230]]], np.uint8)
    assert light_bins(px)[0].tolist()[:2] == [IGNORED, ACHROMATIC]
    assert light_bins(px)[0, 2] < 256


@pytest.mark.parametrize("gains", [(1.0, 1.0, 1.0), (1.06, 1.0, 0.94), (0.93, 1.0, 1.07),
                                   (0.7, 0.7, 0.7), (1.25, 1.25, 1.25)])
def test_white_clip_is_accepted_and_yellow_rejected_under_light_changes(gains):
    """The issue's complaint: a white object under a 4-8 % white-balance shift scored
    34-116 (< 120) on its own model. Corrected to the teaching light, with an
    achromatic bin, it keeps its score; the yellow clip of the same print stays out."""
    model, grey = _white_clip_model()
    frame = synthetic.scene([(synthetic.tint(grey, synthetic.WHITE), (200, 150), 35.0),
                             (synthetic.tint(grey, synthetic.YELLOW), (440, 320), 120.0)],
                            seed=9)
    res = Identifier([model], detector=SURF).identify(_cast(frame, gains))
    near = {k: [d for d in res.detections if d.centre is not None
                and np.hypot(*(d.centre - xy)) < 8] for k, xy in
            (("white", (200, 150)), ("yellow", (440, 320)))}
    assert any(d.accepted and d.colour_score > 150 for d in near["white"]), res.detections
    assert near["yellow"] and not any(d.accepted for d in near["yellow"])
    assert all(d.reason is Rejection.WRONG_COLOUR for d in near["yellow"])


def _block_scene(items, seed=3):
    return synthetic.scene(items, seed=seed)


def test_a_plain_block_is_taught_for_shape_and_found_turned_with_its_angle():
    teach_frame = _block_scene([(_plain(100, 60), (320, 240), 0.0)])
    m = teach(teach_frame, (276, 216, 88, 48), name="block", detector=SURF)  # box inside it
    assert m.method == "shape" and m.n_keypoints < 24
    idf = Identifier([m], detector=SURF)
    for angle in (0.0, 37.0, 90.0, 161.0, 250.0, 333.0):
        frame = _block_scene([(_plain(100, 60), (250, 200), angle, 0.9),
                              (_plain(60, 60), (480, 330), 10.0)], seed=int(angle))
        res = idf.identify(frame)
        ok = res.accepted
        assert len(ok) == 1, [(d.reason, d.detail) for d in res.detections]
        d = ok[0]
        assert d.method == "shape" and d.shape_score > 0.9
        assert np.hypot(*(d.centre - (250, 200))) < 1.0
        # a plain rectangle is the same turned half round: the angle modulo 180
        assert abs((d.angle_deg - angle + 90.0) % 180.0 - 90.0) < 1.5
        assert d.corners.shape == (4, 2) and d.homography.shape == (3, 3)
        # the square of the same colour is reported, not accepted: wrong outline
        sq = [x for x in res.detections if x.centre is not None
              and np.hypot(*(x.centre - (480, 330))) < 5]
        assert sq and sq[0].reason is Rejection.WRONG_SHAPE


def test_shape_method_finds_several_instances_and_gates_colour():
    teach_frame = _block_scene([(_plain(100, 60), (320, 240), 0.0)])
    m = teach(teach_frame, (276, 216, 88, 48), name="block", detector=SURF)
    frame = _block_scene([(_plain(100, 60), (150, 150), 20.0),
                          (_plain(100, 60), (450, 300), 75.0),
                          (_plain(100, 60, (40, 200, 60)), (450, 120), 0.0)])  # green
    res = Identifier([m], detector=SURF).identify(frame)
    found = sorted((round(d.centre[0]), round(d.centre[1])) for d in res.accepted)
    assert len(found) == 2 and np.hypot(*np.subtract(found[0], (150, 150))) < 2 \
        and np.hypot(*np.subtract(found[1], (450, 300))) < 2
    empty = Identifier([m], detector=SURF).identify(synthetic.scene([], seed=5))
    assert [d.reason for d in empty.detections] == [Rejection.NO_REGION]


def test_a_second_format_model_file_loads_and_identifies_the_papers_way(tmp_path):
    grey = synthetic.print_pattern(3)
    frame = synthetic.scene([(synthetic.tint(grey, synthetic.YELLOW), (320, 240), 0.0)], seed=4)
    lib = ModelLibrary(tmp_path)
    folder = lib.add(teach(frame, (250, 205, 140, 70), name="yellow", detector=SURF))
    meta = json.loads((folder / "model.json").read_text())
    for key in ("light_colour", "method"):
        meta.pop(key)
    meta["shape"].pop("outline_px")
    meta["format"] = "gripsight-model/2"
    (folder / "model.json").write_text(json.dumps(meta))
    old = lib.get("yellow")
    assert old.light_histogram is None and old.method == "features"
    scene = synthetic.scene([(synthetic.tint(grey, synthetic.YELLOW), (200, 300), 60.0),
                             (synthetic.tint(grey, synthetic.WHITE), (450, 150), 200.0)],
                            seed=6)
    res = Identifier([old], detector=SURF).identify(scene)
    assert [tuple(np.round(d.centre, -1)) for d in res.accepted] == [(200.0, 300.0)]
    assert any(d.reason is Rejection.WRONG_COLOUR for d in res.rejected)


def _report(found_at):
    views = tuple(SelfTestView(s, 10.0 * i, "teaching light", s in found_at, "" if s in found_at
                           else "too few matches: 5 matches < 12 needed")
                  for i, s in enumerate((0.6, 0.7, 0.85, 1.0, 1.25, 1.5)))
    views += (SelfTestView(1.0, 0.0, "blur 1.5 px", False, "too few matches: 7 < 12"),)
    return FindabilityReport(views, 1.0, "features")


def test_findability_report_says_where_and_why_it_fails():
    r = _report({0.7, 0.85, 1.0, 1.25, 1.5})
    s = r.summary()
    assert s.startswith("found in 5 of 7 test views; fails below 0.7× scale: move the "
                        "camera closer or teach from nearer"), s
    assert "fails under blur 1.5 px: keep the camera still" in s
    d = r.to_dict()
    assert d["found"] == 5 and d["total"] == 7 and len(d["views"]) == 7
    assert "fails above 1× scale" in _report({0.6, 0.7, 0.85, 1.0}).summary()
