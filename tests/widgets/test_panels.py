import pytest
from PySide6 import QtCore

from services.geometry import Pose
from services.gripper.protocol import Status
from services.settings import Settings, SettingsError
from widgets.jog_panel import JogPanel
from widgets.log_pane import LogPane
from widgets.settings_dialog import SettingsDialog
from widgets.status import ConnectionIndicator


def test_jog_buttons_emit_signed_steps(qtbot):
    panel = JogPanel(step_mm=5.0)
    qtbot.addWidget(panel)
    panel.set_robot_enabled(True)
    got = []
    panel.jog_requested.connect(lambda a, d: got.append((a, d)))
    qtbot.mouseClick(panel.buttons["jog_plus_x"], QtCore.Qt.MouseButton.LeftButton)
    panel.step.setValue(2.5)
    qtbot.mouseClick(panel.buttons["jog_minus_z"], QtCore.Qt.MouseButton.LeftButton)
    assert got == [("x", 5.0), ("z", -2.5)]


def test_jog_disabled_until_robot_connected(qtbot):
    panel = JogPanel()
    qtbot.addWidget(panel)
    got = []
    panel.jog_requested.connect(lambda a, d: got.append(a))
    qtbot.mouseClick(panel.buttons["jog_plus_y"], QtCore.Qt.MouseButton.LeftButton)
    assert got == []


def test_close_carries_force_and_status_is_shown(qtbot):
    panel = JogPanel(force_n=12.0)
    qtbot.addWidget(panel)
    panel.set_gripper_enabled(True)
    with qtbot.waitSignal(panel.close_requested) as sig:
        qtbot.mouseClick(panel.close_button, QtCore.Qt.MouseButton.LeftButton)
    assert sig.args == [12.0]
    panel.set_gripper_status(Status(1, 32.0, 11.8, True, 0, "HOLDING"))
    assert "holding" in panel.gripper_label.text() and "11.8 N" in panel.gripper_label.text()
    panel.set_pose(Pose(450, 0, 400, 180, 0, 0))
    assert "450.0" in panel.pose_label.text()


def test_indicator_rejects_unknown_state(qtbot):
    ind = ConnectionIndicator("robot")
    qtbot.addWidget(ind)
    ind.set_state("connected", "127.0.0.1:5000")
    assert ind.state == "connected" and "127.0.0.1:5000" in ind.toolTip()
    with pytest.raises(ValueError, match="unknown connection state 'sideways'"):
        ind.set_state("sideways")


def test_log_pane_filters_by_level(qtbot):
    pane = LogPane()
    qtbot.addWidget(pane)
    pane.append("debug", "hidden by default")
    pane.append("error", "robot link lost <now>")
    text = pane.text.toPlainText()
    assert "robot link lost <now>" in text and "hidden by default" not in text
    assert pane.messages("debug") == ["hidden by default"]


def test_settings_dialog_is_generated_and_validates(qtbot):
    dlg = SettingsDialog(Settings())
    qtbot.addWidget(dlg)
    assert "robot.max_speed_mm_s" in dlg.editors and "vision.detector" in dlg.editors
    dlg.editors["robot.port"].setValue(5050)
    dlg.editors["pick.place_position_mm"].setText("400, 200, 0")
    dlg.editors["opcua.console_server"].click()
    s = dlg.collect()
    assert s.robot.port == 5050 and s.pick.place_position_mm == (400.0, 200.0, 0.0)
    assert s.opcua.console_server is True                    # a check box for a bool
    dlg.editors["pick.place_position_mm"].setText("400, north")
    with pytest.raises(SettingsError, match="pick.place_position_mm"):
        dlg.collect()
    dlg._try_accept()
    assert "pick.place_position_mm" in dlg.error_label.text()
    assert dlg.result_settings() is None
    dlg.restore_defaults()
    assert dlg.collect() == Settings()
