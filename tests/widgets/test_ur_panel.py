"""The UR controller panel: which Dashboard buttons an operator can press in each state."""

from __future__ import annotations

import pytest
from PySide6 import QtCore

from widgets.ur_panel import ACTIONS, URControllerPanel


@pytest.fixture
def panel(qtbot):
    p = URControllerPanel()
    qtbot.addWidget(p)
    return p


def _enabled(p):
    return {a for a, b in p.buttons.items() if b.isEnabled()}


def test_buttons_follow_the_controllers_state(qtbot, panel):
    assert _enabled(panel) == set()  # no Dashboard server yet
    panel.set_dashboard_connected(True)
    panel.set_status("POWER_OFF", "NORMAL", "STOPPED", True)
    assert _enabled(panel) == {"power_on", "brake_release", "close_safety_popup", "close_popup"}
    panel.set_status("RUNNING", "PROTECTIVE_STOP", "STOPPED", True)
    assert "unlock_protective_stop" in _enabled(panel)
    assert panel.labels["safety"].text() == "protective stop"
    assert "b71c1c" in panel.labels["safety"].styleSheet()
    panel.set_status("POWER_OFF", "ROBOT_EMERGENCY_STOP", "STOPPED", True)
    assert not {"power_on", "brake_release"} & _enabled(panel)
    panel.set_status("RUNNING", "NORMAL", "PLAYING", False)
    assert panel.labels["control"].text().startswith("LOCAL")
    panel.set_dashboard_connected(False)
    assert _enabled(panel) == set()


def test_a_click_asks_for_the_action(qtbot, panel):
    panel.set_dashboard_connected(True)
    panel.set_status("IDLE", "NORMAL", "STOPPED", True)
    with qtbot.waitSignal(panel.action_requested) as sig:
        qtbot.mouseClick(panel.buttons["brake_release"], QtCore.Qt.MouseButton.LeftButton)
    assert sig.args == ["brake_release"]
    assert [a for a, _, _ in ACTIONS] == list(panel.buttons)
