"""The console's jog panel on the simulated Robotiq 2F-85 (gripper.kind 'robotiq-2f')."""

from __future__ import annotations

import pytest
from PySide6 import QtCore

from services.settings import Settings, with_value


@pytest.fixture
def sim_cell(tmp_path):
    """This module's cell: the simulated Robotiq instead of the sentence gripper."""
    from services.sim.process import SimProcess

    proc = SimProcess.start(seed=7, gripper="robotiq", log_path=tmp_path / "sim.log")
    try:
        yield proc
    finally:
        proc.stop()


def test_the_jog_panel_closes_and_opens_the_simulated_robotiq(qtbot, start_console, sim_cell):
    console = start_console(with_value(Settings(), "gripper.kind", "robotiq-2f"))
    qtbot.waitUntil(lambda: console.gripper.state == "connected", timeout=10000)
    jog = console.jog
    assert jog.force.value() == 20.0 and jog.force.maximum() == 235.0  # the 2F-85's range
    qtbot.mouseClick(jog.close_button, QtCore.Qt.MouseButton.LeftButton)
    # at home the fingers close on nothing: gOBJ 3, fully closed
    qtbot.waitUntil(lambda: sim_cell.truth()["gripper"]["state"] == "EMPTY", timeout=6000)
    assert sim_cell.truth()["gripper"]["registers"]["gPO"] == 255
    qtbot.waitUntil(lambda: "empty" in jog.gripper_label.text()
                    and "0.0 mm" in jog.gripper_label.text(), timeout=3000)
    qtbot.mouseClick(jog.open_button, QtCore.Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: sim_cell.truth()["gripper"]["state"] == "OPEN", timeout=6000)
    qtbot.waitUntil(lambda: "open" in jog.gripper_label.text()
                    and "85.0 mm" in jog.gripper_label.text(), timeout=3000)
