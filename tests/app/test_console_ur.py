"""The console on the simulated UR controller (robot kind "ur"), driven by clicks.

The same console as on the line protocol: the jog panel, the calibration wizard and the
pick run unchanged; the UR controller panel shows what the controller reports and sends
the Dashboard commands.
"""

from __future__ import annotations

import math

import pytest
from PySide6 import QtCore

from services.geometry import Pose
from services.settings import Settings, with_value
from tests.pick.conftest import MODEL, fast_settings, pick_assets, pick_data  # noqa: F401

LEFT = QtCore.Qt.MouseButton.LeftButton


@pytest.fixture
def sim_cell(tmp_path):
    """The cell with a simulated UR controller (overrides the suite's line-protocol cell)."""
    from services.sim.process import SimProcess

    proc = SimProcess.start(seed=7, robot="ur", log_path=tmp_path / "sim.log",
                             timeout_s=60.0)  # a loaded machine starts it slowly
    try:
        yield proc
    finally:
        proc.stop()


def _ur(settings: Settings) -> Settings:
    return with_value(settings, "robot.kind", "ur")


def _ready(qtbot, c):
    qtbot.waitUntil(lambda: c.robot.state == "connected"
                    and c.robot.dashboard.state == "connected"
                    and c.ur.panel.labels["robot"].text() == "RUNNING", timeout=10000)


def test_jog_and_the_dashboard_buttons(qtbot, start_console, sim_cell):
    c = start_console(_ur(Settings()))
    _ready(qtbot, c)
    panel = c.ur.panel
    assert panel.labels["safety"].text() == "normal"
    rates = []
    for _ in range(4):
        qtbot.wait(1000)
        rates.append(c.robot.state_rate_hz)
    print(f"RTDE state rate in the console, 4 seconds: {rates} Hz")  # a figure, see
    assert panel.labels["rate"].text().endswith(" Hz")  # benchmarks/ur_state_rate.py
    qtbot.waitUntil(lambda: c.last_pose is not None, timeout=3000)
    x0 = sim_cell.truth()["flange"][0]
    qtbot.mouseClick(c.jog.buttons["jog_plus_x"], LEFT)
    qtbot.waitUntil(lambda: abs(sim_cell.truth()["flange"][0] - (x0 + 10.0)) < 0.01
                    and not sim_cell.truth()["moving"], timeout=5000)

    # powered off: the panel says so, a jog is refused in the log, the buttons power it on
    sim_cell.control("ur_state", power="off")
    qtbot.waitUntil(lambda: panel.labels["robot"].text() == "POWER_OFF", timeout=3000)
    assert panel.buttons["power_on"].isEnabled()
    assert not panel.buttons["unlock_protective_stop"].isEnabled()
    qtbot.mouseClick(c.jog.buttons["jog_plus_y"], LEFT)
    qtbot.waitUntil(lambda: any("robot not in normal mode" in m
                                for m in c.log_pane.messages("error")), timeout=3000)
    qtbot.mouseClick(panel.buttons["brake_release"], LEFT)
    qtbot.waitUntil(lambda: panel.labels["robot"].text() == "RUNNING", timeout=5000)
    assert any("Brake releasing" in m for m in c.log_pane.messages("info"))
    y0 = sim_cell.truth()["flange"][1]
    qtbot.mouseClick(c.jog.buttons["jog_plus_y"], LEFT)
    qtbot.waitUntil(lambda: abs(sim_cell.truth()["flange"][1] - (y0 + 10.0)) < 0.01,
                    timeout=5000)


def test_a_protective_stop_mid_pick_is_shown_unlocked_from_the_panel_and_the_next_pick_works(
        qtbot, start_console, sim_cell, pick_data):  # noqa: F811
    sim_cell.control("ur_state", protective_lock_s=2.5)
    c = start_console(_ur(fast_settings(**{"camera.max_fps": 30.0})))
    _ready(qtbot, c)
    qtbot.waitUntil(lambda: MODEL in c.pick.panel.pick_buttons, timeout=10000)
    button = c.pick.panel.pick_buttons[MODEL]
    seq, panel = c.pick.sequence, c.ur.panel

    injected = []

    def on_step(name: str) -> None:  # a protective stop 0.1 s into the approach motion
        if name == "approach" and not injected:
            injected.append(name)
            QtCore.QTimer.singleShot(100, lambda: sim_cell.control("ur_fault",
                                                                  fault="protective_stop"))
    seq.step_started.connect(on_step)
    qtbot.waitUntil(button.isEnabled, timeout=5000)
    qtbot.mouseClick(button, LEFT)
    qtbot.waitUntil(lambda: bool(injected) or not seq.running, timeout=30000)
    assert injected, c.pick.panel.status_label.text()
    qtbot.waitUntil(lambda: "protective stop" in c.pick.panel.status_label.text(), timeout=2000)
    qtbot.waitUntil(lambda: panel.labels["safety"].text() == "protective stop", timeout=2000)
    assert panel.buttons["unlock_protective_stop"].isEnabled()
    qtbot.mouseClick(panel.buttons["unlock_protective_stop"], LEFT)  # too early: refused
    qtbot.waitUntil(lambda: any("\u201cCannot unlock protective stop until" in m
                                for m in c.log_pane.messages("error")), timeout=2000)
    qtbot.wait(2600)
    qtbot.mouseClick(panel.buttons["unlock_protective_stop"], LEFT)
    qtbot.waitUntil(lambda: panel.labels["safety"].text() == "normal", timeout=3000)

    sim_cell.control("home")  # the operator jogs the arm clear; here: set-up
    px, py, _ = c.settings.pick.place_position_mm
    qtbot.waitUntil(button.isEnabled, timeout=5000)
    qtbot.mouseClick(button, LEFT)

    def placed() -> bool:
        o = next(o for o in sim_cell.truth()["objects"] if o["name"] == MODEL)
        return not o["held"] and math.hypot(o["x"] - px, o["y"] - py) < 5.0
    qtbot.waitUntil(placed, timeout=40000)
    qtbot.waitUntil(lambda: not seq.running and c.pick.last_result is not None, timeout=15000)
    assert c.pick.last_result.success, c.pick.last_result.error


def test_the_calibration_wizard_poses_the_ur_arm_for_the_camera_views(qtbot, start_console,
                                                                     sim_cell):
    c = start_console(_ur(with_value(with_value(Settings(), "robot.speed_mm_s", 250.0),
                                     "camera.max_fps", 30.0)))
    _ready(qtbot, c)
    cal = c.calibration
    cal.hand_eye_orbits, cal.hand_eye_ring, cal.camera_plan_orbits = 4, 4, 4
    cal.action.trigger()
    page = cal.wizard.camera_page
    qtbot.waitUntil(lambda: cal.last_preview is not None and cal.last_preview[1].found,
                    timeout=8000)
    qtbot.mouseClick(page.robot_button, LEFT)
    qtbot.waitUntil(lambda: cal.run is None, timeout=60000)
    assert page.views >= 6, page.message.text()
    qtbot.mouseClick(page.calibrate_button, LEFT)
    qtbot.waitUntil(lambda: cal.camera_result is not None, timeout=20000)
    fx = sim_cell.truth()["intrinsics"]["fx"]
    print(f"wizard on the UR arm: {cal.last_run.visited} poses, {page.views} views, fx error "
          f"{100 * (cal.camera_result.intrinsics.fx / fx - 1):+.3f} %")
    assert cal.camera_result.intrinsics.fx == pytest.approx(fx, rel=0.01)
    assert Pose(*sim_cell.truth()["flange"]).z > 0
    cal.wizard.close()
