"""Teaching models and the model library on disk."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from services import paths
from services.settings import Settings
from services.vision.features import DetectorSettings
from services.vision.models import (
    ImageReadError,
    Model,
    ModelExistsError,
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


def _model(img, name="yellow", **kw):
    return teach(img, ROI, name=name, detector=SIFT, **kw)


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
