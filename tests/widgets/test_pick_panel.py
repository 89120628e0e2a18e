"""Pick panel, XYZ readout, run log view and plots, driven as a user would."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6 import QtCore

from services.geometry import Pose
from services.pick.results import Measurement, PickResult, ViewRecord
from services.run_log import RunLog
from services.vision.stereo import StereoPosition
from widgets.pick_panel import PickPanel
from widgets.plots import PickPlots
from widgets.run_log_view import RunLogView
from widgets.xyz_readout import XyzReadout

LEFT = QtCore.Qt.MouseButton.LeftButton
STEPS = ("identify 1", "move D", "identify 2", "locate", "home")


@pytest.fixture
def panel(qtbot):
    p = PickPanel(steps=STEPS)
    qtbot.addWidget(p)
    p.show()
    return p


def test_a_pick_and_a_measure_button_per_model_emit_its_name(qtbot, panel):
    assert panel.empty_label.isVisibleTo(panel)
    panel.set_models(["yellow_clip", "white_clip"])
    assert not panel.empty_label.isVisibleTo(panel)
    assert set(panel.pick_buttons) == {"yellow_clip", "white_clip"}
    with qtbot.waitSignal(panel.pick_requested) as sig:
        qtbot.mouseClick(panel.pick_buttons["white_clip"], LEFT)
    assert sig.args == ["white_clip"]
    with qtbot.waitSignal(panel.measure_requested) as sig:
        qtbot.mouseClick(panel.measure_buttons["yellow_clip"], LEFT)
    assert sig.args == ["yellow_clip"]
    panel.set_models(["white_clip"])
    assert list(panel.pick_buttons) == ["white_clip"]


def test_buttons_are_disabled_while_running_and_stop_stays_available(qtbot, panel):
    panel.set_models(["yellow_clip"])
    panel.cycle_started("pick", "yellow_clip", STEPS)
    assert not panel.pick_buttons["yellow_clip"].isEnabled()
    assert panel.stop_button.isEnabled()
    with qtbot.waitSignal(panel.stop_requested):
        qtbot.mouseClick(panel.stop_button, LEFT)
    panel.set_running(False)
    assert panel.pick_buttons["yellow_clip"].isEnabled()
    panel.set_available("no camera calibration: calibrate first")
    assert not panel.pick_buttons["yellow_clip"].isEnabled()
    assert "calibrat" in panel.pick_buttons["yellow_clip"].toolTip()


def test_the_current_step_is_highlighted_and_outcomes_are_marked(panel):
    panel.step_started("identify 1")
    assert panel.current_step == "identify 1"
    panel.step_finished("identify 1", "done", "centre (1, 2) px")
    panel.step_started("move D")
    assert panel.current_step == "move D"
    assert panel.step_state("identify 1") == "done"
    panel.step_finished("move D", "failed", "move D: robot link lost")
    assert panel.step_state("move D") == "failed"
    assert panel.current_step == ""
    item = panel.step_list.item(1)
    assert item.text().startswith("✗") and "robot link lost" in item.toolTip()
    panel.set_cycle_time(3.456)
    assert panel.cycle_label.text() == "cycle 3.5 s"
    panel.show_result("error", "failed: move D: robot link lost")
    assert "robot link lost" in panel.status_label.text()


def _stereo(method, cam, base):
    return StereoPosition(method, cam, base, (0.2, 0.2, 1.5), (0.3, 0.2, 1.4), 81.2, 0.05,
                          40.0, 0.5)


def _measurement():
    v = ViewRecord(Pose(450, 0, 400, 180, 0, 0), 12, 0.15, (300.0, 200.0), 12.0, 40, 150.0, 1,
                   "ok")
    return Measurement("yellow_clip", v, v, _stereo("triangulation", (10.0, -20.0, 386.0),
                                                   (452.3, 11.2, 12.1)),
                       _stereo("binocular", (10.2, -20.1, 387.0), (452.5, 11.0, 11.2)),
                       short_axis_deg=30.0, calibration="files")


def test_the_readout_shows_camera_and_base_positions_disparity_and_sigma(qtbot):
    r = XyzReadout()
    qtbot.addWidget(r)
    r.show_measurement(_measurement())
    rows = r.rows()
    assert len(rows) == 2
    tri = rows[0]
    assert tri[:2] == ["yellow_clip", "triangulation"]
    assert tri[2:4] == ["10.0, -20.0, 386.0", "452.3, 11.2, 12.1"]
    assert tri[4] == "0.3, 0.2, 1.4" and tri[5] == "81.2" and tri[6] == "0.05"
    assert rows[1][1] == "paper (2)-(4)"
    r.show_measurement(_measurement())  # the same object again: updated, not appended
    assert len(r.rows()) == 2


def test_the_run_log_view_lists_cycles_newest_first(qtbot, tmp_path):
    log = RunLog(tmp_path / "runs.sqlite")
    for result, err in (("success", ""), ("failed", "grip: nothing held")):
        log.append(PickResult("pick", "yellow_clip", result, "2026-01-01T00:00:00.000+00:00",
                              8.5, None if result == "success" else "grip", err,
                              measurement=_measurement()).to_row())
    v = RunLogView(log)
    qtbot.addWidget(v)
    v.refresh()
    rows = v.rows()
    assert len(rows) == 2
    assert rows[0][4] == "failed" and rows[0][5] == "grip" and "nothing held" in rows[0][-1]
    assert rows[1][4] == "success" and rows[1][7] == "452.3"
    assert "2 cycles shown, 1 successful" in v.summary.text()


def test_the_run_log_view_reports_an_unreadable_file_without_raising(qtbot, tmp_path):
    bad = tmp_path / "runs.sqlite"
    bad.write_bytes(b"this is not sqlite" * 100)
    v = RunLogView(RunLog(bad))
    qtbot.addWidget(v)
    v.refresh()
    assert "unreadable" in v.summary.text()


def test_plots_take_force_samples_and_scores(qtbot):
    p = PickPlots(min_held_force_n=1.0)
    qtbot.addWidget(p)
    for i in range(5):
        p.force.add_sample(0.1 * i, 2.0 * i)
    t, f = p.force.samples()
    assert np.allclose(t, [0, 0.1, 0.2, 0.3, 0.4]) and f[-1] == 8.0
    p.force.start_grip()
    assert len(p.force.samples()[0]) == 0
    p.scores.add_scores(1.0, 35, 149.0)
    p.scores.add_scores(1.1, 30, None)
    _t, inl, col = p.scores.samples()
    assert list(inl) == [35, 30] and col[0] == 149.0 and np.isnan(col[1])
