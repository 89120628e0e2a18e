"""Esc stops a running jog from anywhere in the console, and from inside the teach
dialog, on the live simulated cell (pytest-qt: the key goes to the focused widget)."""

from __future__ import annotations

import pytest
from PySide6 import QtCore, QtWidgets

from services.settings import Settings, with_value

ESC = QtCore.Qt.Key.Key_Escape
LEFT = QtCore.Qt.MouseButton.LeftButton
JOG_MM = 150.0


@pytest.fixture
def console(qtbot, start_console, sim_cell):
    c = start_console(with_value(Settings(), "robot.speed_mm_s", 40.0))  # 150 mm take 3.75 s
    qtbot.waitUntil(lambda: c.robot.state == "connected" and c.last_pose is not None,
                    timeout=8000)
    qtbot.waitUntil(lambda: not sim_cell.truth()["moving"], timeout=15000)
    return c


def _moving_along_y(qtbot, sim_cell, y0: float) -> None:
    qtbot.waitUntil(lambda: sim_cell.truth()["moving"]
                    and sim_cell.truth()["flange"][1] > y0 + 5.0, timeout=3000)


def _stopped_short(qtbot, console, sim_cell, y0: float) -> float:
    qtbot.waitUntil(lambda: not sim_cell.truth()["moving"], timeout=1000)
    y = sim_cell.truth()["flange"][1] - y0
    assert 5.0 < y < JOG_MM - 50.0, f"the jog went {y:.1f} of {JOG_MM} mm"
    assert any("STOP pressed" in m for m in console.log_pane.messages("warning"))
    return y


def test_esc_stops_a_running_jog_from_the_main_window_and_from_inside_the_teach_dialog(
        qtbot, console, sim_cell):
    assert console.jog.stop_button.text() == "STOP  (Esc)"
    assert console.pick.panel.stop_button.text() == "Stop  (Esc)"
    assert not console.jog.stop_button.icon().isNull()

    # the main window: the key goes to a spin box with the focus, far from any Stop button
    y0 = sim_cell.truth()["flange"][1]
    console.jog.step.setValue(JOG_MM)
    qtbot.mouseClick(console.jog.buttons["jog_plus_y"], LEFT)
    _moving_along_y(qtbot, sim_cell, y0)
    console.jog.step.setFocus()
    qtbot.keyClick(console.jog.step, ESC)
    went = _stopped_short(qtbot, console, sim_cell, y0)
    qtbot.wait(300)
    assert sim_cell.truth()["flange"][1] - y0 == pytest.approx(went, abs=0.01)

    # the teach dialog (window-modal) open over the window
    qtbot.waitUntil(lambda: console.pane.last_frame is not None, timeout=5000)
    dlg = console.vision.open_teach_dialog((260, 180, 120, 100))
    assert dlg is not None
    qtbot.waitUntil(dlg.isVisible, timeout=3000)
    console.log_pane.entries.clear()
    y0 = sim_cell.truth()["flange"][1]
    console.jog_by("y", JOG_MM)  # (the jog was running when the dialog opened)
    _moving_along_y(qtbot, sim_cell, y0)
    target = dlg.focusWidget() or dlg
    assert isinstance(target, QtWidgets.QWidget) and target.window() is dlg
    qtbot.keyClick(target, ESC)
    _stopped_short(qtbot, console, sim_cell, y0)
    qtbot.waitUntil(lambda: console.vision.teach_dialog is None, timeout=2000)  # it closed too
