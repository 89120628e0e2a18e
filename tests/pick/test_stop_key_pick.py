"""Esc stops a running pick from the main window and from inside the teach dialog, on
the live simulated cell (pytest-qt: the key goes to the focused widget)."""

from __future__ import annotations

from PySide6 import QtCore

from tests.pick.conftest import MODEL

ESC = QtCore.Qt.Key.Key_Escape
LEFT = QtCore.Qt.MouseButton.LeftButton


def _start_pick(qtbot, console) -> None:
    button = console.pick.panel.pick_buttons[MODEL]
    qtbot.waitUntil(button.isEnabled, timeout=5000)
    qtbot.mouseClick(button, LEFT)
    qtbot.waitUntil(lambda: console.pick.sequence.running, timeout=2000)


def _moving(qtbot, console, sim_cell) -> str:
    """Wait until the cycle moves the robot; the step it is in."""
    qtbot.waitUntil(lambda: console.pick.sequence.running and sim_cell.truth()["moving"],
                    timeout=20000)
    return console.pick.sequence.step


def _stopped(qtbot, console, sim_cell, before, step: str) -> None:
    qtbot.waitUntil(lambda: console.pick.last_result is not before, timeout=1000)
    assert console.pick.last_result.result == "stopped"
    qtbot.waitUntil(lambda: not sim_cell.truth()["moving"], timeout=1000)
    assert not console.pick.sequence.running
    assert console.pick.panel.step_state(step) == "stopped"


def test_esc_stops_a_running_pick_from_the_main_window_and_from_inside_the_teach_dialog(
        qtbot, console, sim_cell):
    _start_pick(qtbot, console)
    step = _moving(qtbot, console, sim_cell)
    qtbot.keyClick(console.pane, ESC)  # the camera pane, where the operator looks
    _stopped(qtbot, console, sim_cell, None, step)

    # a pick running when the (window-modal) teach dialog opens over the window
    first = console.pick.last_result
    _start_pick(qtbot, console)
    dlg = console.vision.open_teach_dialog((260, 180, 120, 100))
    qtbot.waitUntil(dlg.isVisible, timeout=3000)
    step = _moving(qtbot, console, sim_cell)
    qtbot.keyClick(dlg.focusWidget() or dlg, ESC)
    _stopped(qtbot, console, sim_cell, first, step)
