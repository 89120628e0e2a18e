"""Esc stops a running pick from the main window and from inside the teach dialog, on
the live simulated cell (pytest-qt: the key goes to the focused widget)."""

from __future__ import annotations

from PySide6 import QtCore

from tests.pick.conftest import MODEL

ESC = QtCore.Qt.Key.Key_Escape
LEFT = QtCore.Qt.MouseButton.LeftButton


def _pick_until_moving(qtbot, console, sim_cell) -> None:
    button = console.pick.panel.pick_buttons[MODEL]
    qtbot.waitUntil(button.isEnabled, timeout=5000)
    qtbot.mouseClick(button, LEFT)
    qtbot.waitUntil(lambda: console.pick.sequence.step == "approach"
                    and sim_cell.truth()["moving"], timeout=20000)


def _stopped(qtbot, console, sim_cell, before) -> None:
    qtbot.waitUntil(lambda: console.pick.last_result is not before, timeout=1000)
    assert console.pick.last_result.result == "stopped"
    qtbot.waitUntil(lambda: not sim_cell.truth()["moving"], timeout=1000)
    assert not console.pick.sequence.running
    assert console.pick.panel.step_state("approach") == "stopped"


def test_esc_stops_a_running_pick_from_the_main_window_and_from_inside_the_teach_dialog(
        qtbot, console, sim_cell):
    _pick_until_moving(qtbot, console, sim_cell)
    qtbot.keyClick(console.pane, ESC)  # the camera pane, where the operator looks
    _stopped(qtbot, console, sim_cell, None)

    first = console.pick.last_result
    _pick_until_moving(qtbot, console, sim_cell)
    dlg = console.vision.open_teach_dialog((260, 180, 120, 100))
    qtbot.waitUntil(dlg.isVisible, timeout=3000)
    assert console.pick.sequence.running
    qtbot.keyClick(dlg.focusWidget() or dlg, ESC)
    _stopped(qtbot, console, sim_cell, first)
