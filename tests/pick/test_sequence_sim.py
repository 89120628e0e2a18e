"""The pick sequence on the real simulated cell: a full pick and place, a measurement."""

from __future__ import annotations

import math
import re

import pytest

from services.geometry import Pose
from services.pick.sequence import DEFAULT_SETTLE_S, MEASURE_STEPS, PICK_STEPS
from services.settings import Settings
from tests.pick.conftest import MODEL


def _obj(truth, name=MODEL):
    return next(o for o in truth["objects"] if o["name"] == name)


def test_pick_puts_the_clip_down_at_the_place_position(cell, sim_cell, model):
    before = _obj(sim_cell.truth())
    res = cell.run_cycle(model)
    assert res.success, res.error
    assert [s.name for s in res.steps] == list(PICK_STEPS)
    assert all(s.outcome == "done" for s in res.steps)

    truth = sim_cell.truth()
    after = _obj(truth)
    px, py, pz = Settings().pick.place_position_mm
    assert not after["held"]
    assert math.hypot(after["x"] - px, after["y"] - py) < 5.0
    assert after["z"] == pytest.approx(pz, abs=0.01)
    assert truth["gripper"]["state"] == "OPEN"
    assert Pose(*truth["flange"]).distance_to(Pose(*Settings().robot.home_pose)) < 0.01

    # the measured top centre against the truth (the clip is 12 mm high)
    b = res.measurement.triangulation.base_mm
    assert math.dist(b, (before["x"], before["y"], before["z"] + before["height_mm"])) < 3.0
    # the fingers closed across the short side: contact at the clip's 32 mm width
    grip = next(s for s in res.steps if s.name == "grip")
    opening = float(re.search(r"opening ([\d.]+) mm", grip.detail).group(1))
    assert opening == pytest.approx(before["width_mm"], abs=2.0)  # 64 mm across the long side
    assert res.held_opening_mm == pytest.approx(opening, abs=0.05)
    assert res.to_dict()["held_opening_mm"] == pytest.approx(opening, abs=0.05)
    assert res.held and res.held_force_n >= Settings().gripper.min_held_force_n
    assert res.force_samples and max(f for _t, f in res.force_samples) == pytest.approx(
        model.grip_force_n, abs=0.01)
    # both views were taken after the robot had settled
    for view in (res.measurement.view1, res.measurement.view2):
        assert view.frame_age_s > DEFAULT_SETTLE_S


def test_measure_gives_both_methods_and_returns_to_view_1(cell, sim_cell, model):
    before = sim_cell.truth()
    obj = _obj(before)
    res = cell.run_cycle(model, kind="measure")
    assert res.success, res.error
    assert [s.name for s in res.steps] == list(MEASURE_STEPS)
    m = res.measurement
    top = (obj["x"], obj["y"], obj["z"] + obj["height_mm"])
    assert math.dist(m.triangulation.base_mm, top) < 3.0
    assert m.binocular is not None
    assert math.dist(m.binocular.base_mm, top) < 6.0
    assert m.triangulation.disparity_px > 10
    assert all(s > 0 for s in m.triangulation.sigma_base_mm)
    assert "hand_eye.yaml" in m.calibration and "camera.yaml" in m.calibration
    after = sim_cell.truth()
    assert Pose(*after["flange"]).distance_to(Pose(*before["flange"])) < 0.01
    assert after["gripper"]["state"] == before["gripper"]["state"]
    assert res.plan is None and res.grip_force_n is None


def test_a_second_start_while_running_is_refused(cell, model):
    seq = cell.sequence
    assert seq.measure(model)
    assert not seq.pick(model)
    seq.stop("test over")
    assert not seq.running


def test_a_loose_box_around_a_turned_clip_still_grips_across_its_short_side(
        cell, sim_cell, calibration):
    # the operator boxed the clip loosely while it lay turned 35 deg in the image: the
    # box's shorter side is not the clip's, the clip's silhouette is
    from app.headless_pick import teach_from_sim

    loose, _msg = teach_from_sim(cell, calibration, MODEL, turn_deg=35.0, margin=0.25)
    assert loose.short_axis_deg is not None
    cell.vision[1].set_models([loose])
    before = _obj(sim_cell.truth())
    res = cell.run_cycle(loose)
    assert res.success, res.error
    grip = next(s for s in res.steps if s.name == "grip")
    opening = float(re.search(r"opening ([\d.]+) mm", grip.detail).group(1))
    assert opening == pytest.approx(before["width_mm"], abs=2.0)


def test_the_short_side_from_the_live_stream_is_within_a_degree(cell, calibration):
    # the silhouette's rectangle turned with the JPEG stream's ragged corners (1 deg rms,
    # up to 3 deg, and 1 frame in 8 gave no axis at all): the grasp then closed at 35 mm
    # on the 32 mm clip. Frames from the real stream, loose boxes, truth from the sim.
    from app.headless_pick import loose_box, place_for_teaching
    from services.vision.histogram import colour_model
    from services.vision.shape import object_axis

    errs, centre_errs = [], []
    for i in range(12):
        turn = (20.0 + 2.5 * i) * (1 if i % 2 else -1)
        frame, px = place_for_teaching(cell, calibration, MODEL, turn_deg=turn)
        x, y, w, h = roi = loose_box(px, 0.25)
        img = frame.image
        ax = object_axis(img[y:y + h, x:x + w], colour_model(img, roi).ring_histogram)
        assert ax is not None, (i, turn)
        side = (px[1] - px[0]) + (px[2] - px[3])
        true = math.degrees(math.atan2(side[1], side[0])) % 180.0
        errs.append(abs((ax.short_axis_deg - true + 90.0) % 180.0 - 90.0))
        centre = px.mean(axis=0) - (x, y)  # the top face's centre in the crop
        centre_errs.append(math.dist(ax.centre_px, centre))
    print(f"\nshort side on 12 stream frames: max error {max(errs):.2f} deg, "
          f"mean {sum(errs) / len(errs):.2f}; centre max error {max(centre_errs):.2f} px")
    assert max(errs) < 1.0
    assert max(centre_errs) < 1.0  # the silhouette's rectangle was 2 px off, up to 3.8
