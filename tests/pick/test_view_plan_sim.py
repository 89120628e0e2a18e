"""The planned views on the real simulated cell: a clip at the image border is picked,
and a pick whose views cannot keep it in the image is refused before the robot moves."""

from __future__ import annotations

import math

from app.headless_pick import wait_until
from services.geometry import Pose
from services.sim.world import BORDER_SIDES
from tests.pick.conftest import MODEL, fast_settings, make_cell

LEFT_SEED = BORDER_SIDES.index("left") + 8  # the border layout's side is seed % 8


def _obj(truth, name=MODEL):
    return next(o for o in truth["objects"] if o["name"] == name)


def test_a_clip_at_the_left_border_is_picked_with_a_baseline_that_keeps_it_in_view(
        cell, sim_cell, model):
    sim_cell.control("scene", seed=LEFT_SEED, layout="border")
    res = cell.run_cycle(model)
    assert res.success, res.error
    vp = res.view_plan
    # +D along camera x would move the image left, out of the frame
    assert vp is not None and vp.mode == "planned" and not vp.along_camera_x
    plan_step = next(s for s in res.steps if s.name == "plan views")
    assert "expected depth sigma" in plan_step.detail
    after = _obj(sim_cell.truth())
    assert not after["held"]


def test_no_view_plan_within_the_workspace_is_refused_and_nothing_is_sent(qapp, sim_cell,
                                                                          calibration, model):
    # the flange may not leave a 10 mm box around home: no re-centring, no baseline
    settings = fast_settings(**{"robot.workspace_min_mm": (445.0, -5.0, 40.0),
                                "robot.workspace_max_mm": (455.0, 5.0, 700.0)})
    sim_cell.control("scene", seed=LEFT_SEED, layout="border")
    before = sim_cell.truth()["flange"]
    cell = make_cell(settings, sim_cell, calibration, model)
    try:
        res = cell.run_cycle(model, place_mm=(450.0, 0.0, 0.0))  # the place fits the box
        assert res.result == "failed" and res.failed_step == "plan views", res.error
        assert "no pair of views keeps the object inside the image" in res.error
        assert "the robot was not moved" in res.error
        assert not [ln for ln in cell.robot.sent_lines if b" MOVEL " in ln]
        wait_until(cell.app, lambda: False, 0.3)
        after = sim_cell.truth()
        assert not after["moving"] and Pose(*after["flange"]).distance_to(Pose(*before)) < 1e-6
    finally:
        cell.close()


def test_an_outline_within_the_margin_is_re_centred_first_and_measured(qapp, sim_cell,
                                                                       calibration, model):
    # the border layout leaves 15-60 px: with a 70 px margin view 1 must re-centre
    settings = fast_settings(**{"pick.view_margin_px": 70.0})
    sim_cell.control("scene", seed=LEFT_SEED, layout="border")
    obj = _obj(sim_cell.truth())
    start = sim_cell.truth()["flange"]
    cell = make_cell(settings, sim_cell, calibration, model)
    try:
        res = cell.run_cycle(model, kind="measure")
        assert res.success, res.error
        vp = res.view_plan
        step = next(s for s in res.steps if s.name == "re-centre")
        assert step.detail.startswith("camera moved by (") and "view 1 again" in step.detail
        assert vp.recentre is None  # re-planned from the re-centred view 1
        # view 1 is the re-centred one: the clip is near the image centre there
        c = res.measurement.view1.centre_px
        assert abs(c[0] - 320) < 80 and abs(c[1] - 240) < 80
        top = (obj["x"], obj["y"], obj["z"] + obj["height_mm"])
        assert math.dist(res.measurement.base_mm, top) < 3.0
        wait_until(cell.app, lambda: False, 0.3)
        assert Pose(*sim_cell.truth()["flange"]).distance_to(Pose(*start)) < 0.01  # returned
    finally:
        cell.close()
