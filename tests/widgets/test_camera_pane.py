import numpy as np
import pytest

from tests.widgets.helpers import mouse_drag
from widgets.camera_pane import CameraPane


def _frame(h=480, w=640):
    img = np.zeros((h, w, 3), np.uint8)
    img[100:200, 300:420] = (0, 200, 255)
    return img


def test_frames_update_the_one_image_item(qtbot):
    pane = CameraPane()
    qtbot.addWidget(pane)
    pane.resize(800, 640)
    pane.show()
    item = pane.image_item
    for _ in range(3):
        pane.set_frame(_frame())
    assert pane.image_item is item
    assert pane.frames_shown == 3
    # BGR in, RGB shown: the orange patch is red-dominant in the item's image
    shown = item.image
    assert shown.shape == (480, 640, 3)
    assert tuple(shown[150, 350]) == (255, 200, 0)


def test_drag_in_teach_mode_selects_image_roi(qtbot):
    pane = CameraPane()
    qtbot.addWidget(pane)
    pane.resize(800, 640)
    pane.show()
    qtbot.waitExposed(pane)
    pane.set_frame(_frame())
    qtbot.wait(50)
    pane.set_teach_mode(True)
    start = pane.image_to_widget(300, 100)
    end = pane.image_to_widget(420, 200)
    with qtbot.waitSignal(pane.roi_selected, timeout=2000) as sig:
        mouse_drag(qtbot, pane.view.viewport(), start, end)
    x, y, w, h = sig.args[0]
    assert abs(x - 300) <= 3 and abs(y - 100) <= 3
    assert abs(w - 120) <= 4 and abs(h - 100) <= 4


def test_drag_outside_teach_mode_selects_nothing(qtbot):
    pane = CameraPane()
    qtbot.addWidget(pane)
    pane.resize(800, 640)
    pane.show()
    qtbot.waitExposed(pane)
    pane.set_frame(_frame())
    got = []
    pane.roi_selected.connect(got.append)
    mouse_drag(qtbot, pane.view.viewport(), pane.image_to_widget(10, 10),
               pane.image_to_widget(200, 200))
    qtbot.wait(50)
    assert got == []


def test_drag_beyond_the_image_is_clipped(qtbot):
    pane = CameraPane()
    qtbot.addWidget(pane)
    pane.resize(800, 640)
    pane.show()
    qtbot.waitExposed(pane)
    pane.set_frame(_frame())
    pane.set_teach_mode(True)
    with qtbot.waitSignal(pane.roi_selected, timeout=2000) as sig:
        mouse_drag(qtbot, pane.view.viewport(), pane.image_to_widget(600, 400),
                   pane.image_to_widget(700, 560))
    x, y, w, h = sig.args[0]
    assert x + w <= 640 and y + h <= 480
    assert w > 0 and h > 0


def test_fps_label_counts_from_the_first_frame(qtbot, monkeypatch):
    # the pane made at t = 0, the camera's first frame at t = 0.5 s, then 25 fps: the
    # label shows the camera's rate, not the frames of the pane's first second
    import widgets.camera_pane as cp

    clock = [0.0]
    monkeypatch.setattr(cp.time, "monotonic", lambda: clock[0])
    pane = CameraPane()
    qtbot.addWidget(pane)
    img = _frame()
    for i in range(27):
        clock[0] = 0.5 + 0.04 * i
        pane.set_frame(img)
    assert pane.fps == pytest.approx(25.0)
    assert pane.fps_label.text().strip() == "25.0 fps"
    # a camera loss restarts the window: the gap is not counted as frame time
    pane.show_message("camera lost")
    for i in range(27):
        clock[0] = 2.0 + 0.04 * i
        pane.set_frame(img)
    assert pane.fps == pytest.approx(25.0)
