"""Teaching models and the model library on disk."""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest

from services import paths
from services.settings import Settings
from services.vision.features import DetectorSettings
from services.vision.histogram import back_project, hs_histogram
from services.vision.identify import Identifier
from services.vision.models import (
    ImageReadError,
    Model,
    ModelExistsError,
    ModelFileError,
    ModelLibrary,
    ModelNameError,
    ModelNotFoundError,
    RoiError,
    Thresholds,
    TooFewKeypointsError,
    VisionInputError,
    read_image,
    teach,
    teach_preview,
)
from tests.vision import synthetic

SIFT = DetectorSettings.of("SIFT")
ROI = (245, 200, 150, 80)   # the patch pasted at (319.5, 239.5), unrotated


@pytest.fixture(scope="module")
def teach_image():
    patch = synthetic.tint(synthetic.print_pattern(1), synthetic.YELLOW)
    return synthetic.scene([(patch, (319.5, 239.5), 0.0)], seed=5)


def _model(teach_image, name="yellow", **kw):
    return teach(teach_image, ROI, name=name, detector=SIFT, **kw)


def test_teach_keeps_crop_roi_histogram_and_settings(teach_image):
    before = teach_image.copy()
    thr = Thresholds.from_settings(Settings().vision)
    m = _model(teach_image, thresholds=thr, grip_force_n=5.5)
    np.testing.assert_array_equal(teach_image, before)
    np.testing.assert_array_equal(m.crop, teach_image[200:280, 245:395])
    assert m.roi == ROI and m.name == "yellow" and m.grip_force_n == 5.5
    assert m.thresholds == thr and m.detector == SIFT
    assert m.histogram.shape == (16, 16) and m.histogram.sum() == pytest.approx(1.0)
    # The print is tinted yellow: hue 60 deg -> OpenCV hue ~ 26-30 -> hue bin 2.
    assert m.histogram[2].sum() > 0.6
    assert m.n_keypoints >= 2 * thr.min_inliers
    assert not m.crop.flags.writeable and not m.histogram.flags.writeable
    assert m.created.endswith("+00:00")


def test_preview_gives_keypoints_and_histogram_image(teach_image):
    p = teach_preview(teach_image, ROI, detector=SIFT)
    assert p.enough_keypoints and len(p.keypoints) > 24
    pts = p.keypoints.points
    assert pts.min() >= -0.5 and pts[:, 0].max() <= 150 and pts[:, 1].max() <= 80
    assert p.histogram_image.ndim == 3 and p.histogram_image.dtype == np.uint8


@pytest.mark.parametrize("roi, match", [
    ((10, 10, 0, 20), "empty"),
    ((10, 10, 20, -3), "empty"),
    ((600, 10, 100, 20), "not inside"),
    ((-1, 10, 20, 20), "not inside"),
    ((10, 10, 20), "four"),
    (("a", 1, 2, 3), "four numbers"),
    ((1.5, 1, 2, 3), "integers"),
])
def test_bad_roi_is_a_typed_error(teach_image, roi, match):
    with pytest.raises(RoiError, match=match):
        teach(teach_image, roi, name="x", detector=SIFT)


def test_flat_crop_has_too_few_keypoints(teach_image):
    with pytest.raises(TooFewKeypointsError, match=r"at least 24 are needed"):
        teach(teach_image, (10, 10, 120, 80), name="table", detector=SIFT)


@pytest.mark.parametrize("name", ["", "  ", "a/b", ".hidden", "x" * 65, "tab\there", 3])
def test_bad_names_are_refused(teach_image, name):
    with pytest.raises(ModelNameError):
        _model(teach_image, name=name)


def test_bad_thresholds_and_force_are_refused(teach_image):
    for kw in ({"min_inliers": 3}, {"min_colour_score": 300}, {"ratio": 1.0},
               {"min_inliers": 12.5}):
        with pytest.raises(VisionInputError):
            Thresholds(**kw)
    with pytest.raises(VisionInputError, match="grip_force_n"):
        _model(teach_image, grip_force_n=float("nan"))


def test_read_image_errors_name_the_file(tmp_path):
    with pytest.raises(ImageReadError, match="does not exist"):
        read_image(tmp_path / "nope.png")
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"not a png")
    with pytest.raises(ImageReadError, match="bad.png"):
        read_image(bad)


def test_library_round_trip_is_human_readable(teach_image, tmp_path):
    lib = ModelLibrary(tmp_path / "lib")
    m = _model(teach_image, grip_force_n=4.0)
    folder = lib.add(m)
    assert folder.parent == lib.root
    meta = json.loads((folder / "model.json").read_text())
    assert meta["name"] == "yellow" and meta["roi"] == list(ROI)
    assert meta["detector"] == {"name": "SIFT", "params": {"nfeatures": 1500}}
    assert len(meta["histogram"]["values"]) == 16 and meta["histogram"]["hue_range"] == [0, 180]
    (back,), problems = lib.load()
    assert problems == []
    np.testing.assert_array_equal(back.crop, m.crop)
    np.testing.assert_allclose(back.histogram, m.histogram, atol=1e-5)
    assert (back.name, back.roi, back.created, back.detector, back.thresholds,
            back.grip_force_n, back.n_keypoints) == \
        (m.name, m.roi, m.created, m.detector, m.thresholds, m.grip_force_n, m.n_keypoints)
    assert not [p for p in lib.root.iterdir() if p.name.startswith(".")]


def test_default_library_is_in_the_user_data_directory(teach_image):
    lib = ModelLibrary(paths.library_dir())
    lib.add(_model(teach_image))
    assert (paths.data_dir() / "models").is_dir()
    assert lib.names() == ["yellow"]


def test_edit_rename_delete_and_reteach(teach_image, tmp_path):
    lib = ModelLibrary(tmp_path)
    m = _model(teach_image)
    lib.add(m)
    with pytest.raises(ModelExistsError):
        lib.add(_model(teach_image))
    edited = dataclasses.replace(m, thresholds=Thresholds(20, 90.0, 0.7), grip_force_n=12.0)
    lib.save(edited)
    got = lib.get("yellow")
    assert got.thresholds == Thresholds(20, 90.0, 0.7) and got.grip_force_n == 12.0

    renamed = lib.rename("yellow", "yellow clip")
    assert renamed.name == "yellow clip" and lib.names() == ["yellow clip"]
    assert (tmp_path / "yellow_clip" / "model.json").is_file()
    with pytest.raises(ModelNotFoundError):
        lib.get("yellow")

    # Re-teach from another box: new crop, same name, thresholds and force.
    new = lib.reteach("yellow clip", teach_image, (255, 205, 130, 70))
    got = lib.get("yellow clip")
    assert got.roi == (255, 205, 130, 70) and got.crop.shape == (70, 130, 3)
    assert got.thresholds == Thresholds(20, 90.0, 0.7) and got.grip_force_n == 12.0
    assert new.roi == got.roi and lib.names() == ["yellow clip"]

    lib.add(_model(teach_image, name="other"))
    lib.delete("yellow clip")
    assert lib.names() == ["other"]
    with pytest.raises(ModelNotFoundError, match="no model named"):
        lib.delete("yellow clip")
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_failed_reteach_saves_nothing(teach_image, tmp_path):
    lib = ModelLibrary(tmp_path)
    lib.add(_model(teach_image))
    before = (tmp_path / "yellow" / "model.json").read_text()
    with pytest.raises(TooFewKeypointsError):
        lib.reteach("yellow", teach_image, (10, 10, 100, 60))
    assert (tmp_path / "yellow" / "model.json").read_text() == before


def test_corrupt_or_missing_files_skip_only_that_model(teach_image, tmp_path):
    lib = ModelLibrary(tmp_path)
    for name in ("a", "b", "c", "d", "e"):
        lib.add(_model(teach_image, name=name))
    (tmp_path / "a" / "model.json").write_text("{ not json")
    (tmp_path / "b" / "crop.png").unlink()
    (tmp_path / "c" / "crop.png").write_bytes(b"garbage")
    meta = json.loads((tmp_path / "d" / "model.json").read_text())
    meta["histogram"]["values"] = [[1, 2]]
    (tmp_path / "d" / "model.json").write_text(json.dumps(meta))
    (tmp_path / "stray").mkdir()                           # a folder with no model.json
    (tmp_path / ".tmp-unfinished").mkdir()                 # a half-written model: ignored
    models, problems = lib.load()
    assert [m.name for m in models] == ["e"]
    joined = "\n".join(problems)
    for f in ("a/model.json", "b/crop.png", "c/crop.png", "d/model.json", "stray/model.json"):
        assert str(tmp_path / f) in joined, (f, joined)
    assert len(problems) == 5


def test_save_refuses_a_model_with_another_crop(teach_image, tmp_path):
    lib = ModelLibrary(tmp_path)
    m = _model(teach_image)
    lib.add(m)
    other = teach(teach_image, (255, 205, 130, 70), name="yellow", detector=SIFT)
    with pytest.raises(VisionInputError, match="re-teach"):
        lib.save(other)


def test_model_validates_its_fields(teach_image):
    m = _model(teach_image)
    with pytest.raises(VisionInputError, match="histogram"):
        dataclasses.replace(m, histogram=np.zeros((16, 16)))
    with pytest.raises(VisionInputError, match="crop"):
        dataclasses.replace(m, crop=np.zeros((4, 4), np.uint8))
    assert isinstance(m, Model)


# -- the colour model: background out, self-score, the first format -----------------------

def _two_clips(seed=11):
    return synthetic.scene([(synthetic.tint(synthetic.print_pattern(1), synthetic.YELLOW),
                             (170, 300), 33.0),
                            (synthetic.tint(synthetic.print_pattern(1), synthetic.WHITE),
                             (470, 160), 210.0)], seed=seed)


def _scores(model, frame):
    res = Identifier([model], detector=SIFT).identify(frame)
    near = {"yellow": (170, 300), "white": (470, 160)}
    return {k: [(d.accepted, round(d.colour_score)) for d in res.detections
                if d.colour_score is not None and np.hypot(*(d.centre - xy)) < 3]
            for k, xy in near.items()}


def test_a_loose_box_takes_the_table_out_and_scores_the_clip_as_a_tight_one(tmp_path):
    # the patch turned 30 deg, boxed 30 % larger than its bounding box
    img = synthetic.scene([(synthetic.tint(synthetic.print_pattern(1), synthetic.YELLOW),
                            (320, 240), 30.0)], seed=5)
    loose = teach(img, (205, 160, 230, 160), name="loose", detector=SIFT)
    tight = _model(teach_image=synthetic.scene(
        [(synthetic.tint(synthetic.print_pattern(1), synthetic.YELLOW), (319.5, 239.5), 0.0)],
        seed=5), name="tight")
    assert loose.background_share > 0.4 and tight.background_share < 0.2
    # the self-score is the model's mean back projection over its own crop
    bp = back_project(loose.crop, loose.histogram)
    assert loose.colour_self_score == pytest.approx(bp.mean())
    frame = _two_clips()
    for m in (loose, tight):
        s = _scores(m, frame)
        assert len(s["yellow"]) == 1 and s["yellow"][0][0], (m.name, s)
        assert 185 <= s["yellow"][0][1] <= 225, (m.name, s)
        assert s["white"] and not any(a for a, _ in s["white"]), (m.name, s)
        assert max(v for _, v in s["white"]) < 20, (m.name, s)
    # for contrast, the whole loose box's histogram lets the white clip in (the table
    # in its corners is in the white clip's outline too)
    plain = dataclasses.replace(loose, histogram=hs_histogram(loose.crop), background_share=None,
                                light_histogram=None, reference_bgr=None)
    assert any(a for a, _ in _scores(plain, frame)["white"])
    # stored and read back: the share and the self-score survive
    lib = ModelLibrary(tmp_path)
    folder = lib.add(loose)
    meta = json.loads((folder / "model.json").read_text())
    assert meta["format"] == "gripsight-model/3"
    assert meta["colour"]["background_share"] == pytest.approx(loose.background_share, abs=1e-4)
    back = lib.get("loose")
    assert back.background_share == pytest.approx(loose.background_share, abs=1e-4)
    assert back.colour_self_score == pytest.approx(loose.colour_self_score, rel=1e-3)


def _write_first_version(folder, crop, *, name, roi, thresholds):
    """A model folder exactly as the first version wrote it: crop.png and a model.json
    with ``"format": "gripsight-model/1"`` and no colour section; its histogram is the
    whole crop's."""
    folder.mkdir(parents=True)
    assert cv2.imwrite(str(folder / "crop.png"), crop)
    hist = hs_histogram(crop)
    meta = {
        "format": "gripsight-model/1", "name": name, "created": "2026-11-30T09:12:00+00:00",
        "roi": list(roi), "crop": {"file": "crop.png", "width": crop.shape[1],
                                   "height": crop.shape[0]},
        "detector": SIFT.as_dict(), "keypoints": 90, "thresholds": thresholds,
        "grip_force_n": 6.0,
        "histogram": {"hue_bins": 16, "hue_range": [0, 180], "sat_bins": 16,
                      "sat_range": [0, 256], "rows": "hue", "columns": "saturation",
                      "values": [[round(float(v), 6) for v in row] for row in hist]},
    }
    (folder / "model.json").write_text(json.dumps(meta, indent=2))
    return hist


def test_a_first_version_model_loads_and_identifies(teach_image, tmp_path):
    x, y, w, h = ROI
    crop = teach_image[y:y + h, x:x + w]
    thr = {"min_inliers": 12, "min_colour_score": 120.0, "ratio": 0.75}
    hist = _write_first_version(tmp_path / "yellow", crop, name="yellow", roi=ROI,
                                thresholds=thr)
    (old,), problems = ModelLibrary(tmp_path).load()
    assert problems == []
    assert old.background_share is None                 # no background was taken out
    np.testing.assert_allclose(old.histogram, hist, atol=1e-5)
    # the self-score is derived from the stored crop
    assert old.colour_self_score == pytest.approx(back_project(crop, hist).mean(), rel=1e-3)
    s = _scores(old, _two_clips())
    assert s["yellow"] and s["yellow"][0][0] and s["yellow"][0][1] > 185, s
    assert s["white"] and not any(a for a, _ in s["white"]), s
    # a threshold edit rewrites it in the current format, saying nothing was taken out
    lib = ModelLibrary(tmp_path)
    lib.save(dataclasses.replace(old, thresholds=Thresholds(12, 130.0, 0.75)))
    meta = json.loads((tmp_path / "yellow" / "model.json").read_text())
    assert meta["format"] == "gripsight-model/3"
    assert meta["colour"]["background_share"] is None
    assert meta["colour"]["background_removed"] is False
    again = lib.get("yellow")
    assert again.background_share is None and again.thresholds.min_colour_score == 130.0
    np.testing.assert_allclose(again.histogram, hist, atol=1e-5)


def test_bad_colour_fields_and_formats_are_typed_errors(teach_image, tmp_path):
    m = _model(teach_image)
    for share in (-0.1, 1.5, float("nan"), "half", True):
        with pytest.raises(VisionInputError, match="background_share"):
            dataclasses.replace(m, background_share=share)
    # a histogram that holds none of the crop's colours cannot normalise a score
    blue = np.zeros((16, 16))
    blue[11, 15] = 1.0
    with pytest.raises(VisionInputError, match="mean back projection of 0"):
        dataclasses.replace(m, histogram=blue)
    lib = ModelLibrary(tmp_path)
    for name, edit, match in (("f", lambda d: d.update(format="gripsight-model/9"), "format"),
                              ("c", lambda d: d.pop("colour"), "missing field 'colour'")):
        folder = lib.add(_model(teach_image, name=name))
        meta = json.loads((folder / "model.json").read_text())
        edit(meta)
        (folder / "model.json").write_text(json.dumps(meta))
        with pytest.raises(ModelFileError, match=match):
            lib.get(name)


def test_preview_colour_self_check_warns_about_background(teach_image):
    fine = teach_preview(teach_image, ROI, detector=SIFT)
    assert fine.colour_problems() == () and fine.colour.ring_score < 20
    # plain table: its colours are those around it
    flat = teach_preview(teach_image, (10, 10, 120, 80), detector=SIFT)
    assert flat.colour.background_like
    assert "colours of its surroundings" in flat.colour_problems()[0]
    # a box with nearly six times the patch's area: mostly background
    loose = teach_preview(teach_image, (150, 140, 340, 200), detector=SIFT)
    assert loose.colour.object_share < 0.2
    assert any("mostly background" in p for p in loose.colour_problems())
    # a box inside the patch: the ring around it is mostly patch, or all of it
    cut = teach_preview(teach_image, (260, 210, 120, 60), detector=SIFT)
    assert cut.colour.ring_score > 60
    assert any("cuts through the object" in p for p in cut.colour_problems()), \
        cut.colour_problems()
    inside = teach_preview(teach_image, (285, 220, 70, 40), detector=SIFT)
    assert inside.colour.background_like
    assert any("inside a larger object" in p for p in inside.colour_problems())


# -- the object's short side (services.vision.shape) ---------------------------------------

def _turned_card(seed: int):
    """A printed yellow card 70 x 150 px turned 30 deg, centred at (240, 180) on a noisy
    table; returns the image, the card's corners and its cv2 rotated rectangle."""
    rng = np.random.default_rng(seed)
    img = np.clip(rng.normal((170, 190, 200), 6, (360, 480, 3)), 0, 255).astype(np.uint8)
    card = synthetic.tint(synthetic.print_pattern(1), synthetic.YELLOW)
    rect = ((240.0, 180.0), (70.0, 150.0), 30.0)
    pts = cv2.boxPoints(rect).astype(np.float32)
    h, w = card.shape[:2]
    warp = cv2.getPerspectiveTransform(
        np.float32([[0, h - 1], [0, 0], [w - 1, 0], [w - 1, h - 1]]), pts)
    mask = cv2.warpPerspective(np.full((h, w), 255, np.uint8), warp, (480, 360)) > 0
    img[mask] = cv2.warpPerspective(card, warp, (480, 360))[mask]
    return img, pts, rect


def test_short_axis_is_taught_saved_and_loaded(tmp_path):
    # a yellow card turned 30 deg on a noisy table, boxed loosely: the model keeps the
    # card's short side (from its silhouette), not the box's
    img, pts, _rect = _turned_card(2)
    x0, y0 = pts.min(0).astype(int) - 15
    x1, y1 = pts.max(0).astype(int) + 15
    m = teach(img, (int(x0), int(y0), int(x1 - x0), int(y1 - y0)), name="card",
              detector=DetectorSettings.of("SIFT"))
    assert m.short_axis_deg is not None
    assert abs((m.short_axis_deg - 30.0 + 90.0) % 180.0 - 90.0) < 1.5, m.short_axis_deg
    lib = ModelLibrary(tmp_path / "lib")
    folder = lib.add(m)
    meta = json.loads((folder / "model.json").read_text())
    assert meta["shape"]["source"] == "silhouette"
    (back,), problems = lib.load()
    assert problems == [] and back.short_axis_deg == pytest.approx(m.short_axis_deg, abs=1e-3)
    # a model saved before the silhouette was measured: no "shape", the box is used
    del meta["shape"]
    (folder / "model.json").write_text(json.dumps(meta))
    (old,), problems = lib.load()
    assert problems == [] and old.short_axis_deg is None
    meta["shape"] = {"short_axis_deg": 200.0}
    (folder / "model.json").write_text(json.dumps(meta))
    models, problems = lib.load()
    assert models == [] and "short_axis_deg must be in [0, 180)" in problems[0]
    with pytest.raises(VisionInputError, match="short_axis_deg"):
        dataclasses.replace(m, short_axis_deg=float("nan"))


def test_an_off_centre_box_still_reports_the_objects_centre(tmp_path):
    # the operator's loose box sits 25 px right of and 15 px below the card's centre: the
    # model keeps the card's centre (from its edges), so identification reports the
    # card's centre, not the box's, and saving and loading keeps it
    img, pts, rect = _turned_card(4)
    x0, y0 = pts.min(0).astype(int) - 15 + (25, 15)
    x1, y1 = pts.max(0).astype(int) + 15 + (25, 15)
    roi = (int(x0), int(y0), int(x1 - x0), int(y1 - y0))
    m = teach(img, roi, name="card", detector=DetectorSettings.of("SIFT"))
    true = np.array(rect[0]) - roi[:2]
    assert m.centre_px is not None
    assert np.hypot(*(np.array(m.centre_px) - true)) < 1.0, (m.centre_px, true)
    box_centre = np.array([(roi[2] - 1) / 2, (roi[3] - 1) / 2])
    assert np.hypot(*(box_centre - true)) > 25  # the box's centre is far off
    lib = ModelLibrary(tmp_path / "lib")
    folder = lib.add(m)
    (back,), problems = lib.load()
    assert problems == [] and back.centre_px == pytest.approx(m.centre_px, abs=1e-3)
    det = next(d for d in Identifier([back], detector=DetectorSettings.of("SIFT"))
               .identify(img).detections if d.accepted)
    assert np.hypot(*(np.array(det.centre) - rect[0])) < 1.5, det.centre
    # bad values are refused with their value named; a model without one uses the crop's
    meta = json.loads((folder / "model.json").read_text())
    meta["shape"]["centre_px"] = [1e6, 3.0]
    (folder / "model.json").write_text(json.dumps(meta))
    models, problems = lib.load()
    assert models == [] and "centre_px must lie in the" in problems[0]
    with pytest.raises(VisionInputError, match="centre_px must be two numbers"):
        dataclasses.replace(m, centre_px=("a", None))
    del meta["shape"]["centre_px"]
    (folder / "model.json").write_text(json.dumps(meta))
    (old,), problems = lib.load()
    assert problems == [] and old.centre_px is None
