"""The teach dialog on a synthetic image: preview, keypoint count, histogram, Save."""

from __future__ import annotations

import json

import cv2
import numpy as np
from PySide6 import QtCore

from services.vision.features import DetectorSettings
from services.vision.models import ModelLibrary, Thresholds, teach
from widgets.teach_dialog import TeachDialog

SURF = DetectorSettings.of("SURF")


def scene(seed: int = 0) -> np.ndarray:
    """A flat grey table with one textured yellow patch at (200, 100), 160 x 120 px."""
    rng = np.random.default_rng(seed)
    img = np.full((480, 640, 3), (70, 72, 75), np.uint8)
    small = rng.integers(0, 256, (15, 20), dtype=np.uint8)
    g = cv2.GaussianBlur(cv2.resize(small, (160, 120), interpolation=cv2.INTER_NEAREST),
                         (3, 3), 0).astype(np.float32)
    img[100:220, 200:360] = np.stack([g * 0.2, g * 0.85, g * 0.95], -1).astype(np.uint8)
    return img


PATCH = (200, 100, 160, 120)
FLAT = (420, 300, 100, 100)


def _dialog(qtbot, tmp_path, roi, **kw):
    lib = ModelLibrary(tmp_path / "models")
    dlg = TeachDialog(scene(), roi, lib, detector=SURF, thresholds=Thresholds(), **kw)
    qtbot.addWidget(dlg)
    dlg.show()
    return dlg, lib


def test_preview_shows_keypoints_and_histogram_and_save_writes_the_model(qtbot, tmp_path):
    dlg, lib = _dialog(qtbot, tmp_path, PATCH, grip_force_n=6.5)
    n = len(dlg.preview.keypoints)
    assert n >= 24
    assert f"{n} keypoints" in dlg.count_label.text()
    assert dlg.histogram.image.shape == (192, 192, 3)   # 16 x 16 bins, 12 px each
    assert not dlg.histogram.picture.pixmap().isNull()
    # the patch is yellow (hue ~27 of 180): the brightest cell is in hue bin 2 (22-33)
    cell = dlg.histogram.image[::12, ::12].max(axis=2)
    assert np.unravel_index(np.argmax(cell), cell.shape)[0] == 2
    assert not dlg.crop_label.pixmap().isNull()
    assert not dlg.save_button.isEnabled(), "no name yet"
    assert "Name" in dlg.message.text()

    qtbot.keyClicks(dlg.name_edit, "yellow clip")
    assert dlg.save_button.isEnabled()
    with qtbot.waitSignal(dlg.saved, timeout=3000) as sig:
        qtbot.mouseClick(dlg.save_button, QtCore.Qt.MouseButton.LeftButton)
    assert sig.args[0].name == "yellow clip"
    folder = tmp_path / "models" / "yellow_clip"
    meta = json.loads((folder / "model.json").read_text())
    assert meta["name"] == "yellow clip" and meta["roi"] == list(PATCH)
    assert meta["grip_force_n"] == 6.5
    assert (folder / "crop.png").is_file()
    again = ModelLibrary(tmp_path / "models").get("yellow clip")
    assert again.crop.shape == (120, 160, 3) and again.n_keypoints == n
    assert dlg.result() == dlg.DialogCode.Accepted


def test_too_few_keypoints_disables_save_and_says_so(qtbot, tmp_path):
    dlg, lib = _dialog(qtbot, tmp_path, FLAT)
    assert len(dlg.preview.keypoints) < dlg.preview.min_keypoints
    qtbot.keyClicks(dlg.name_edit, "table")
    assert not dlg.save_button.isEnabled()
    assert "Too few keypoints" in dlg.message.text()
    dlg.save()  # even if called directly: nothing is written
    assert lib.load() == ([], [])
    assert not (tmp_path / "models").exists() or not any((tmp_path / "models").iterdir())


def test_empty_or_outside_box_cannot_be_saved(qtbot, tmp_path):
    for roi in ((10, 10, 0, 40), (600, 400, 100, 100)):
        dlg, lib = _dialog(qtbot, tmp_path, roi)
        qtbot.keyClicks(dlg.name_edit, "thing")
        assert dlg.preview is None
        assert "Cannot teach this box" in dlg.message.text()
        assert not dlg.save_button.isEnabled()
        assert lib.load() == ([], [])


def test_existing_name_is_refused_and_reteach_replaces_the_crop(qtbot, tmp_path):
    lib = ModelLibrary(tmp_path / "models")
    old = teach(scene(), PATCH, name="clip", detector=SURF, thresholds=Thresholds(20, 90, 0.7),
                grip_force_n=12.0)
    lib.add(old)
    dlg, _ = _dialog(qtbot, tmp_path, (210, 110, 140, 100))
    qtbot.keyClicks(dlg.name_edit, "clip")
    assert not dlg.save_button.isEnabled() and "exists" in dlg.message.text()

    re = TeachDialog(scene(), (210, 110, 140, 100), lib, detector=SURF, reteach=old)
    qtbot.addWidget(re)
    qtbot.addWidget(re)
    assert re.name_edit.isReadOnly() and re.name_edit.text() == "clip"
    assert re.save_button.isEnabled()
    qtbot.mouseClick(re.save_button, QtCore.Qt.MouseButton.LeftButton)
    new = ModelLibrary(tmp_path / "models").get("clip")
    assert new.roi == (210, 110, 140, 100) and new.crop.shape == (100, 140, 3)
    assert new.thresholds == Thresholds(20, 90, 0.7) and new.grip_force_n == 12.0
    assert lib.names() == ["clip"]


def _visible_warning(dlg) -> str:
    return dlg.colour_warning.text() if dlg.colour_warning.isVisible() else ""


def test_colour_self_check_for_a_tight_and_a_loose_box(qtbot, tmp_path):
    dlg, _ = _dialog(qtbot, tmp_path, PATCH)
    text = dlg.colour_label.text()
    assert "Colour self-check" in text and "surroundings score 0" in text, text
    assert "taught box 200, min colour 120" in text
    assert "background 0 % of the box" in text, text
    assert _visible_warning(dlg) == ""
    # 30 px of table all round: about half the box is taken out as background, the
    # table still scores nothing, nothing to warn about, and Save works
    loose = (170, 70, 220, 180)
    dlg, lib = _dialog(qtbot, tmp_path, loose)
    share = 1 - 160 * 120 / (220 * 180)
    assert f"background {100 * share:.0f} % of the box" in dlg.colour_label.text()
    assert "surroundings score 0" in dlg.colour_label.text()
    assert _visible_warning(dlg) == ""
    qtbot.keyClicks(dlg.name_edit, "clip")
    with qtbot.waitSignal(dlg.saved, timeout=3000) as sig:
        qtbot.mouseClick(dlg.save_button, QtCore.Qt.MouseButton.LeftButton)
    assert abs(sig.args[0].background_share - share) < 0.02
    assert abs(lib.get("clip").background_share - share) < 0.02


def test_colour_warnings_show_but_do_not_block_save(qtbot, tmp_path):
    # the plain table: its colours are its surroundings'
    dlg, _ = _dialog(qtbot, tmp_path, FLAT)
    assert "colours of its surroundings" in _visible_warning(dlg)
    assert "the whole box is kept" in dlg.colour_label.text()
    # a box far larger than the patch: mostly background, a warning, Save still allowed
    dlg, lib = _dialog(qtbot, tmp_path, (120, 20, 400, 300))
    assert "mostly background" in _visible_warning(dlg), _visible_warning(dlg)
    qtbot.keyClicks(dlg.name_edit, "patch")
    assert dlg.save_button.isEnabled() and dlg.message.text() == ""
    # a box that cuts through the patch: the ring around it is patch
    dlg, _ = _dialog(qtbot, tmp_path, (225, 115, 120, 80))
    assert "cuts through the object" in _visible_warning(dlg), _visible_warning(dlg)
    # the whole image: no ring around it
    dlg, _ = _dialog(qtbot, tmp_path, (0, 0, 640, 480))
    assert "no room for a background ring" in dlg.colour_label.text()
    assert "no surroundings to score" in dlg.colour_label.text()


def test_an_unteachable_box_shows_no_colour_check(qtbot, tmp_path):
    dlg, _ = _dialog(qtbot, tmp_path, (600, 400, 100, 100))
    assert dlg.preview is None and dlg.colour_label.text() == ""
    assert _visible_warning(dlg) == ""


def test_the_dialog_says_where_the_fingers_will_close(qtbot, tmp_path):
    # a loose box: the patch's outline is found, its short side is its 120 px height
    dlg, _ = _dialog(qtbot, tmp_path, (170, 70, 220, 180))
    axis = dlg.preview.axis
    assert axis is not None and abs((axis.short_axis_deg - 90.0 + 90.0) % 180.0 - 90.0) < 2.0
    assert "found from its outline" in dlg.grasp_label.text()
    # the box is the patch itself: no outline inside it, the box's side is used
    dlg2, _ = _dialog(qtbot, tmp_path, PATCH)
    assert dlg2.preview.axis is None
    assert "box's shorter side (its height" in dlg2.grasp_label.text()


def test_findability_self_test_is_shown_before_save(qtbot, tmp_path):
    """The dialog runs the self-test off the GUI thread, with progress, and shows its
    report ("found in k of n test views ...") while Save is still to be clicked."""
    dlg, lib = _dialog(qtbot, tmp_path, PATCH)
    assert "by features" in dlg.method_label.text()
    assert "achromatic" in dlg.method_label.text()   # what the colour decision uses
    assert dlg.findability_label.text().startswith("Findability self-test")
    qtbot.waitUntil(lambda: dlg.report is not None, timeout=180000)  # a loaded machine
    text = dlg.findability_label.text()
    r = dlg.report
    assert text.startswith(f"Findability: Found in {r.found} of {r.total} test views"), text
    assert r.total == 17 and r.found >= 9, r.summary()
    assert lib.load() == ([], []), "nothing is saved before Save"
    qtbot.keyClicks(dlg.name_edit, "patch")
    with qtbot.waitSignal(dlg.saved, timeout=3000):
        qtbot.mouseClick(dlg.save_button, QtCore.Qt.MouseButton.LeftButton)
    assert [m.name for m in lib.load()[0]] == ["patch"]
