"""The pick panel's Pick all buttons, the current step, the slot and Reset slots."""

from __future__ import annotations

from PySide6 import QtCore

from widgets.pick_panel import PickPanel

LEFT = QtCore.Qt.MouseButton.LeftButton


def test_pick_all_per_model_the_step_the_slot_and_reset(qtbot):
    panel = PickPanel(steps=("identify 1", "plan views", "home"))
    qtbot.addWidget(panel)
    panel.show()
    panel.set_models(["yellow_clip", "white_clip"])
    assert set(panel.pick_all_buttons) == {"yellow_clip", "white_clip"}
    with qtbot.waitSignal(panel.pick_all_requested) as sig:
        qtbot.mouseClick(panel.pick_all_buttons["yellow_clip"], LEFT)
    assert sig.args == ["yellow_clip"]
    panel.cycle_started("pick", "yellow_clip", ("identify 1", "plan views", "home"))
    assert not panel.pick_all_buttons["white_clip"].isEnabled()
    assert not panel.reset_slots_button.isEnabled()  # not while a pick runs
    panel.step_started("plan views")
    panel.set_slot("slot 2 of 4 (row 1, column 2) (object 2)")
    assert panel.step_label.text() == "step plan views"
    assert panel.slot_label.text().startswith("slot 2 of 4")
    panel.set_running(False)
    with qtbot.waitSignal(panel.reset_slots_requested):
        qtbot.mouseClick(panel.reset_slots_button, LEFT)
