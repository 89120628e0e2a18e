"""Pick all in the console on the live simulated cell, driven by a click (pytest-qt):
the yellow clips go, nearest first, into the grid's slots; the white clip stays."""

from __future__ import annotations

import math

from PySide6 import QtCore

from services.pick.place_pattern import PlacePattern
from tests.pick.conftest import MODEL, fast_settings

LEFT = QtCore.Qt.MouseButton.LeftButton


def _objects(sim):
    return {o["name"]: o for o in sim.truth()["objects"]}


def test_pick_all_puts_every_yellow_clip_in_a_slot_of_the_grid(qtbot, start_console, pick_data,
                                                               sim_cell):
    sim_cell.control("scene", seed=1, layout="yellow4")
    for name in ("yellow_clip_3", "yellow_clip_4"):  # two clips keep the test short
        sim_cell.control("remove", name=name)
    start = _objects(sim_cell)
    settings = fast_settings(**{"camera.max_fps": 30.0, "pick.place_pattern": "grid"})
    console = start_console(settings)
    panel = console.pick.panel
    qtbot.waitUntil(lambda: console.robot.state == "connected"
                    and console.gripper.state == "connected"
                    and MODEL in panel.pick_all_buttons, timeout=10000)
    outcomes = []
    button = panel.pick_all_buttons[MODEL]
    qtbot.waitUntil(button.isEnabled, timeout=5000)
    qtbot.mouseClick(button, LEFT)
    qtbot.waitUntil(lambda: console.pick.pick_all_run is not None
                    and console.pick.pick_all_run.running, timeout=2000)
    console.pick.pick_all_run.finished.connect(outcomes.append)
    qtbot.waitUntil(lambda: "slot 1 of 4" in panel.slot_label.text(), timeout=5000)
    qtbot.waitUntil(lambda: bool(outcomes), timeout=90000)
    out = outcomes[0]
    assert out.success, out.message
    assert out.picked == 2 and "no 'yellow_clip' left: 2 picked" in out.message
    assert [r.slot for r in out.results] == [0, 1, None]  # the last look found none
    assert out.results[-1].nothing_found
    pattern = PlacePattern.from_settings(settings.pick)
    end = _objects(sim_cell)
    for slot in (0, 1):
        x, y, _z = pattern.position(slot)
        near = [n for n, o in end.items() if math.hypot(o["x"] - x, o["y"] - y) < 5.0]
        assert len(near) == 1 and near[0].startswith("yellow_clip"), (slot, near)
    w0, w1 = start["white_clip"], end["white_clip"]
    assert math.hypot(w1["x"] - w0["x"], w1["y"] - w0["y"]) < 0.5
    assert "pick all: no 'yellow_clip' left" in panel.status_label.text()
    assert panel.step_label.text().startswith("step ")
    assert console.pick.run_log.next_slot(pattern.key) == 2  # remembered for the next run
    assert button.isEnabled()
