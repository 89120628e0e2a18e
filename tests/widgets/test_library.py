"""The library panel: thumbnails, rename, delete, re-teach request, persisted thresholds,
and a corrupt model folder reported while the others load."""

from __future__ import annotations

import json

from PySide6 import QtCore, QtWidgets

from services.vision.features import DetectorSettings
from services.vision.models import ModelLibrary, Thresholds, teach
from tests.widgets.test_teach_dialog import PATCH, scene
from widgets.library import LibraryWidget

SURF = DetectorSettings.of("SURF")


def _library(tmp_path, names=("blue box", "yellow clip")) -> ModelLibrary:
    lib = ModelLibrary(tmp_path / "models")
    for i, name in enumerate(names):
        lib.add(teach(scene(i), PATCH, name=name, detector=SURF))
    return lib


def _widget(qtbot, lib):
    w = LibraryWidget(lib)
    qtbot.addWidget(w)
    w.show()
    problems = []
    w.problem.connect(lambda level, m: problems.append((level, m)))
    changed = []
    w.models_changed.connect(changed.append)
    w.reload()
    return w, problems, changed


def test_lists_models_with_thumbnails(qtbot, tmp_path):
    w, problems, changed = _widget(qtbot, _library(tmp_path))
    assert w.list.count() == 2
    assert [w.list.item(i).data(QtCore.Qt.ItemDataRole.UserRole) for i in range(2)] == \
        ["blue box", "yellow clip"]
    assert not w.list.item(0).icon().isNull()
    assert "blue box" in w.list.item(0).text()
    assert [m.name for m in changed[-1]] == ["blue box", "yellow clip"]
    assert problems == []
    w.set_status("yellow clip", "seen ✓ 40 inliers")
    assert "seen ✓ 40 inliers" in w.list.item(1).text()


def test_threshold_and_force_edits_are_persisted(qtbot, tmp_path):
    lib = _library(tmp_path)
    w, _, changed = _widget(qtbot, lib)
    w.select("yellow clip")
    w.min_inliers.setValue(20)
    w.min_colour.setValue(150)
    w.ratio.setValue(0.65)
    w.grip_force.setValue(11.5)
    qtbot.mouseClick(w.apply_button, QtCore.Qt.MouseButton.LeftButton)
    fresh = ModelLibrary(tmp_path / "models").get("yellow clip")
    assert fresh.thresholds == Thresholds(20, 150.0, 0.65)
    assert fresh.grip_force_n == 11.5
    assert ModelLibrary(tmp_path / "models").get("blue box").thresholds == Thresholds()
    assert next(m for m in changed[-1] if m.name == "yellow clip").thresholds.min_inliers == 20
    assert w.selected_name() == "yellow clip"


def test_rename_through_the_name_field(qtbot, tmp_path):
    lib = _library(tmp_path)
    w, problems, changed = _widget(qtbot, lib)
    w.select("blue box")
    w.name_edit.clear()
    qtbot.keyClicks(w.name_edit, "cyan box")
    qtbot.mouseClick(w.apply_button, QtCore.Qt.MouseButton.LeftButton)
    assert ModelLibrary(tmp_path / "models").names() == ["cyan box", "yellow clip"]
    assert w.selected_name() == "cyan box"
    # a name that is taken is refused, said, and nothing changes
    w.name_edit.setText("yellow clip")
    qtbot.mouseClick(w.apply_button, QtCore.Qt.MouseButton.LeftButton)
    assert ModelLibrary(tmp_path / "models").names() == ["cyan box", "yellow clip"]
    assert "already exists" in w.message.text()
    assert problems and problems[-1][0] == "error"


def test_delete_asks_first_and_removes_the_folder(qtbot, tmp_path):
    lib = _library(tmp_path)
    w, _, changed = _widget(qtbot, lib)
    w.select("blue box")
    qtbot.mouseClick(w.delete_button, QtCore.Qt.MouseButton.LeftButton)
    box = w.findChild(QtWidgets.QMessageBox, "confirm_delete")
    assert box is not None and box.isVisible()
    qtbot.mouseClick(box.button(QtWidgets.QMessageBox.StandardButton.No),
                     QtCore.Qt.MouseButton.LeftButton)
    assert lib.names() == ["blue box", "yellow clip"]
    qtbot.mouseClick(w.delete_button, QtCore.Qt.MouseButton.LeftButton)
    box = w._confirm
    qtbot.mouseClick(box.button(QtWidgets.QMessageBox.StandardButton.Yes),
                     QtCore.Qt.MouseButton.LeftButton)
    assert ModelLibrary(tmp_path / "models").names() == ["yellow clip"]
    assert not (tmp_path / "models" / "blue_box").exists()
    assert w.list.count() == 1 and [m.name for m in changed[-1]] == ["yellow clip"]


def test_reteach_button_asks_for_the_selected_model(qtbot, tmp_path):
    w, _, _ = _widget(qtbot, _library(tmp_path))
    w.select("yellow clip")
    with qtbot.waitSignal(w.reteach_requested, timeout=1000) as sig:
        qtbot.mouseClick(w.reteach_button, QtCore.Qt.MouseButton.LeftButton)
    assert sig.args == ["yellow clip"]
    with qtbot.waitSignal(w.teach_requested, timeout=1000):
        qtbot.mouseClick(w.teach_button, QtCore.Qt.MouseButton.LeftButton)


def test_corrupt_folder_is_reported_by_file_name_and_the_others_load(qtbot, tmp_path):
    lib = _library(tmp_path)
    bad = tmp_path / "models" / "yellow_clip" / "model.json"
    meta = json.loads(bad.read_text())
    bad.write_text(json.dumps(meta)[:-40])  # cut short: not JSON any more
    (tmp_path / "models" / "broken").mkdir()  # a folder with no model.json
    w, problems, changed = _widget(qtbot, lib)
    assert w.list.count() == 1 and w.selected_name() == "blue box"
    assert [m.name for m in changed[-1]] == ["blue box"]
    texts = [m for _, m in problems]
    assert len(texts) == 2, texts
    assert any(str(bad) in t for t in texts)
    assert any(str(tmp_path / "models" / "broken" / "model.json") in t for t in texts)
    w.reload()
    assert len(problems) == 2, "the same problem is reported once"


def test_empty_library_disables_the_editor(qtbot, tmp_path):
    w, problems, changed = _widget(qtbot, ModelLibrary(tmp_path / "none"))
    assert w.list.count() == 0 and changed[-1] == ()
    assert not w.editor.isEnabled() and not w.delete_button.isEnabled()
    assert w.teach_button.isEnabled()


def test_a_texture_poor_model_is_shown_with_its_method(qtbot, tmp_path):
    """A plain block (one flat colour, no keypoints) is taught for the shape method, and
    the library says so; the textured patch says it is found by features."""
    img = scene(0)
    img[300:360, 420:520] = (150, 40, 200)          # a plain magenta block on the table
    lib = ModelLibrary(tmp_path / "models")
    lib.add(teach(img, (430, 305, 80, 50), name="plain", detector=SURF))  # box inside it
    lib.add(teach(img, PATCH, name="patch", detector=SURF))
    w, problems, _ = _widget(qtbot, lib)
    assert problems == []
    texts = {w.list.item(i).data(QtCore.Qt.ItemDataRole.UserRole): w.list.item(i)
             for i in range(2)}
    assert "shape (0 kp)" in texts["plain"].text()
    assert "colour region and outline" in texts["plain"].toolTip()
    assert "inliers" in texts["patch"].text() and "by features" in texts["patch"].toolTip()
