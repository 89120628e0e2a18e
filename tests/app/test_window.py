"""The console's window: its icon, Help → About, and its layout remembered between runs
(a console built without devices and not started: nothing here needs the cell)."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy
from PySide6 import QtCore

from app.composition import Console, Endpoints
from services.about import device_lines
from services.settings import Settings, with_value


def _console(qtbot) -> Console:
    c = Console(Settings(), Endpoints("/no/such/video.mp4", None, None))
    qtbot.addWidget(c.window)
    c.window.show()
    return c


def test_about_names_the_versions_and_the_configured_devices(qtbot):
    c = _console(qtbot)
    try:
        assert not c.window.windowIcon().isNull()
        assert c.window.help_menu.actions()[0] is c.window.about_action
        c.window.about_action.trigger()
        dlg = c.about_dialog
        qtbot.waitUntil(dlg.isVisible, timeout=2000)
        text = dlg.text.text()
        for name, version in (("Qt", QtCore.qVersion()), ("OpenCV", cv2.__version__),
                              ("numpy", numpy.__version__)):
            assert dlg.versions[name] == version and version in text
        assert dlg.versions["Gripsight"] in text
        assert dlg.devices == ["camera: /no/such/video.mp4", "robot: line, not configured",
                               "gripper: sentence, not configured"]
    finally:
        c.shutdown()


def test_device_lines_say_which_devices_the_simulated_cell_stands_in_for():
    s = with_value(with_value(Settings(), "robot.port", 30002), "robot.host", "10.0.0.5")
    assert device_lines(s, camera="http://127.0.0.1:4000/stream.mjpg",
                        robot=("10.0.0.5", 30002), gripper="/dev/pts/3", simulated=True) == [
        "camera: http://127.0.0.1:4000/stream.mjpg (simulated cell)",
        "robot: line, 10.0.0.5:30002", "gripper: sentence, /dev/pts/3 (simulated cell)"]


def test_the_window_geometry_and_splitters_come_back_in_the_next_run(qtbot):
    c = _console(qtbot)
    c.window.resize(760, 560)  # inside the offscreen screen (800 x 600)
    qtbot.wait(50)
    c.window.splitters["top"].setSizes([300, 460])
    c.window.splitters["main"].setSizes([380, 150])
    qtbot.wait(50)
    sizes = {n: sp.sizes() for n, sp in c.window.splitters.items()}
    c.shutdown()
    store = Path(os.environ["GRIPSIGHT_CONFIG_DIR"]) / "window.ini"
    assert store.is_file()  # in the (test's) config directory, never the real user's

    again = _console(qtbot)
    try:
        qtbot.wait(50)
        assert (again.window.width(), again.window.height()) == (760, 560)
        assert {n: sp.sizes() for n, sp in again.window.splitters.items()} == sizes
    finally:
        again.shutdown()
