"""The pick in the console on the live simulated cell, driven by clicks (pytest-qt)."""

from __future__ import annotations

import math
import shutil
import time

from PySide6 import QtCore

from app.composition import Console, resolve_endpoints
from services.geometry import Pose
from tests.pick.conftest import MODEL, fast_settings

LEFT = QtCore.Qt.MouseButton.LeftButton


def _obj(truth):
    return next(o for o in truth["objects"] if o["name"] == MODEL)


def _click_pick(qtbot, console):
    button = console.pick.panel.pick_buttons[MODEL]
    qtbot.waitUntil(button.isEnabled, timeout=5000)
    qtbot.mouseClick(button, LEFT)
    qtbot.waitUntil(lambda: console.pick.sequence.running, timeout=2000)


def test_clicking_a_models_pick_button_puts_the_object_at_the_place_position(qtbot, console,
                                                                            sim_cell):
    px, py, _pz = console.settings.pick.place_position_mm
    _click_pick(qtbot, console)

    def placed() -> bool:
        o = _obj(sim_cell.truth())
        return not o["held"] and math.hypot(o["x"] - px, o["y"] - py) < 5.0
    qtbot.waitUntil(placed, timeout=40000)
    qtbot.waitUntil(lambda: console.pick.last_result is not None, timeout=15000)
    res = console.pick.last_result
    assert res.success, res.error
    panel = console.pick.panel
    assert all(panel.step_state(step.name) == "done" for step in res.steps)
    assert "done" in panel.status_label.text()
    assert any(r[0] == MODEL and r[1] == "triangulation" for r in console.pick.readout.rows())
    t, f = console.pick.plots.force.samples()
    assert len(t) > 0 and f.max() > 1.0
    rows = console.pick.run_log_view.rows()
    assert len(rows) == 1 and "success" in rows[0]
    assert console.pick.run_log.count() == 1
    assert console.jog.buttons["jog_plus_x"].isEnabled()


def test_a_lost_robot_link_during_a_pick_is_shown_within_a_second(qtbot, console, sim_cell):
    _click_pick(qtbot, console)
    seq = console.pick.sequence
    qtbot.waitUntil(lambda: (seq.step == "approach" and sim_cell.truth()["moving"])
                    or not seq.running, timeout=20000)
    assert seq.running and seq.step == "approach", console.pick.panel.status_label.text()
    sim_cell.control("robot_server", up=False)
    t0 = time.monotonic()
    frozen = sim_cell.truth()["flange"]
    status = console.pick.panel.status_label
    qtbot.waitUntil(lambda: "robot link lost" in status.text(), timeout=1000)
    print(f"console showed the link loss {1000 * (time.monotonic() - t0):.0f} ms after it")
    assert console.pick.panel.step_state("approach") == "failed"
    assert any("robot link lost" in m for m in console.log_pane.messages("error"))

    sim_cell.control("robot_server", up=True)
    qtbot.waitUntil(lambda: console.robot.state == "connected", timeout=10000)
    qtbot.wait(800)
    t = sim_cell.truth()
    assert not t["moving"] and Pose(*t["flange"]).distance_to(Pose(*frozen)) < 0.01
    assert console.pick.run_log.recent(1)[0]["result"] == "failed"


def test_the_jog_panels_emergency_stop_aborts_a_running_pick(qtbot, console, sim_cell):
    _click_pick(qtbot, console)
    qtbot.waitUntil(lambda: console.pick.sequence.step == "approach"
                    and sim_cell.truth()["moving"], timeout=20000)
    stop = console.jog.stop_button
    assert stop.isEnabled()
    qtbot.mouseClick(stop, LEFT)
    qtbot.waitUntil(lambda: console.pick.last_result is not None, timeout=1000)
    assert console.pick.last_result.result == "stopped"
    qtbot.waitUntil(lambda: not sim_cell.truth()["moving"], timeout=1000)
    assert not console.pick.sequence.running
    assert "stopped" in console.pick.panel.status_label.text()


def test_without_calibration_files_the_sim_camera_is_calibrated_before_the_first_measure(
        qtbot, sim_cell, pick_data, pick_assets, monkeypatch):
    """The console runs the calibration in the background, then the queued measurement.

    The calibration itself is the real one in the session fixture (``pick_assets``);
    here a stand-in writes its files, to test the wiring without paying for it twice.
    """
    import services.pick.calibration_choice as pc

    calls = []

    def stand_in(settings, *, seed):
        calls.append(seed)
        for name in ("camera.yaml", "hand_eye.yaml"):
            shutil.copy(pick_assets / name, pick_data / name)
        return "stand-in calibration saved"
    monkeypatch.setattr(pc, "_calibrate_sim_and_save", stand_in)
    for name in ("camera.yaml", "hand_eye.yaml"):
        (pick_data / name).unlink()
    settings = fast_settings()
    c = Console(settings, resolve_endpoints(settings, sim_cell), sim=sim_cell)
    qtbot.addWidget(c.window)
    c.window.show()
    c.start()
    try:
        qtbot.waitUntil(lambda: c.robot.state == "connected" and MODEL in c.pick.panel.pick_buttons,
                        timeout=10000)
        assert c.pick.calibration is None
        qtbot.mouseClick(c.pick.panel.measure_buttons[MODEL], LEFT)
        assert "calibrating" in c.pick.panel.status_label.text()
        assert not c.pick.panel.pick_buttons[MODEL].isEnabled()
        qtbot.waitUntil(lambda: c.pick.last_result is not None, timeout=20000)
        res = c.pick.last_result
        assert res.success and res.kind == "measure", res.error
        assert len(calls) == 1
        infos = c.log_pane.messages("info")
        assert any("stand-in calibration saved" in m for m in infos)
        assert any("calibration used" in m and "hand_eye.yaml" in m for m in infos)
        assert c.pick.readout.rows()[0][0] == MODEL
    finally:
        c.shutdown()
