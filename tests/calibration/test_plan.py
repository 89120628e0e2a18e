"""The calibration view plans, run offline: the simulator's renderer stands in for the
robot and the camera (each planned flange pose is rendered through the true mount)."""

from __future__ import annotations

import numpy as np
import pytest

from services.calibration.plan import (
    STAY,
    CameraViewsPlan,
    HandEyePlan,
    back_off,
    inside,
    orbit_views,
    ring_views,
)
from services.calibration.run import same_view
from services.geometry import invert, pose_to_matrix
from services.vision.calibration import (
    BoardSpec,
    CalibrationError,
    CornerResult,
    calibrate_camera,
)

LO, HI = (150.0, -400.0, 40.0), (750.0, 400.0, 700.0)
BOARD = BoardSpec(9, 6, 25.0)


@pytest.fixture(scope="module")
def cell():
    from services.sim.render import Renderer
    from services.sim.world import DEFAULT_MOUNT, HOME_POSE, World, default_intrinsics

    world = World.random(7)
    world.show_chessboard(True)
    ren = Renderer(default_intrinsics(), noise_sigma=2.0, rng=1)
    return world, ren, DEFAULT_MOUNT, pose_to_matrix(HOME_POSE), default_intrinsics()


def _run(plan, cell):
    """Visit the plan's poses as ViewPlanRun does, with rendering instead of a robot."""
    world, ren, mount, home, _ = cell
    views, here, visited = [], home, []
    while poses := plan.next_stage(list(views)):
        for target in poses:
            here = here if target is STAY else target
            visited.append(here)
            _res, view = plan.measure(ren.render(world, here @ mount), here)
            if view is not None:
                views.append(view)
    return plan.finish(views), views, visited


def test_hand_eye_plan_recovers_the_mount_and_stays_in_the_workspace(cell):
    _, _, mount, _, intr = cell
    plan = HandEyePlan(BOARD, intr, orbits=4, ring=4, lo=LO, hi=HI,
                       rng=np.random.default_rng(3))
    result, views, visited = _run(plan, cell)
    assert all(inside(t, LO, HI) for t in visited)
    assert len(views) >= 8
    d = invert(mount) @ result.T_flange_cam
    err_mm = float(np.linalg.norm(d[:3, 3]))
    assert err_mm < 1.0
    assert plan.rough is not None  # the ring was aimed with a first estimate
    assert result.translation_spread_mm < 0.5
    print(f"offline hand-eye plan: {len(views)} views, mount error {err_mm:.3f} mm, "
          f"rough {np.linalg.norm((invert(mount) @ plan.rough.T_flange_cam)[:3, 3]):.3f} mm")


def test_camera_views_plan_gives_views_for_zhang_without_intrinsics(cell):
    *_, intr = cell
    plan = CameraViewsPlan(BOARD, orbits=5, lo=LO, hi=HI)
    n, views, visited = _run(plan, cell)
    assert n == len(views) == 12  # start, probe, back-off, 5 orbits, 4 pans: all see it
    assert all(inside(t, LO, HI) for t in visited)
    from services.calibration.coverage import coverage_hint
    assert "none yet near" not in coverage_hint([v.corners for v in views], (640, 480))
    calib = calibrate_camera([v.corners for v in views], BOARD, views[0].image_size,
                             fix_k3=True)
    assert calib.rms_px < 0.5
    assert calib.intrinsics.fx == pytest.approx(intr.fx, rel=0.01)
    # the back-off brought the board to about half the image width
    span = np.ptp(views[2].corners[:, 0])
    assert 0.35 * 640 < span < 0.65 * 640


def test_plans_refuse_to_start_without_the_board_in_view(cell):
    *_, intr = cell
    for plan in (CameraViewsPlan(BOARD, orbits=3, lo=LO, hi=HI),
                 HandEyePlan(BOARD, intr, orbits=3, ring=3, lo=LO, hi=HI)):
        assert plan.next_stage([]) == [STAY]
        with pytest.raises(CalibrationError, match="no 9 x 6 board"):
            plan.next_stage([])


def test_hand_eye_plan_refuses_views_of_another_size_than_the_intrinsics(cell):
    from dataclasses import replace

    world, ren, mount, home, intr = cell
    plan = HandEyePlan(BOARD, replace(intr, width=1280, height=960), orbits=3, ring=3,
                       lo=LO, hi=HI)
    with pytest.raises(CalibrationError, match="delivers 640 x 480 px but the intrinsics "
                                               "are for 1280 x 960"):
        plan.measure(ren.render(world, home @ mount), home)


def test_hand_eye_plan_needs_an_orientable_board(cell):
    with pytest.raises(ValueError, match="cols \\+ rows odd"):
        HandEyePlan(BoardSpec(8, 6, 25.0), cell[4], orbits=3, ring=3, lo=LO, hi=HI)


def test_back_off_and_orbits_keep_inside_the_workspace():
    start = pose_to_matrix((450, 0, 600, 180, 0, 0))
    t = back_off(start, 300.0, lo=LO, hi=HI)  # 300 mm up would reach z = 900
    assert inside(t, LO, HI) and 600 < t[2, 3] <= 700
    assert np.allclose(t[:3, :3], start[:3, :3])
    narrow_lo = (400.0, -400.0, 40.0)
    orbits = orbit_views(start, 560.0, 8, tilt_deg=14.0, roll_deg=20.0, lo=narrow_lo, hi=HI)
    assert 0 < len(orbits) < 8  # the orbits that swing below x = 400 are dropped
    assert all(inside(o, narrow_lo, HI) for o in orbits)
    # every orbit still looks at the pivot (560 mm down the flange z axis)
    pivot = start @ np.r_[0, 0, 560.0, 1]
    for o in orbit_views(start, 560.0, 8, tilt_deg=14.0, roll_deg=20.0, lo=LO, hi=HI):
        assert np.allclose(o @ np.r_[0, 0, 560.0, 1], pivot, atol=1e-6)


def test_ring_aims_the_camera_at_the_board_centre(cell):
    _, _, mount, _, _ = cell
    world = cell[0]
    tb = world.chessboard.T_base_board()
    centre = tb @ np.r_[100.0, 62.5, 0.0, 1.0]
    poses = ring_views(tb, BOARD, 6, T_flange_cam=mount, x_hint=(0.0, -1.0, 0.0),
                       distance_mm=520.0, lo=LO, hi=HI, rng=np.random.default_rng(0))
    assert len(poses) == 6
    for t in poses:
        c = invert(t @ mount) @ centre  # the centre in the camera frame
        assert np.hypot(c[0], c[1]) < 1e-6 * c[2] + 1e-6
        assert 0.85 * 520 < c[2] < 1.15 * 520


def test_same_view_tells_a_still_board_from_a_moving_one():
    c = np.random.default_rng(0).uniform(0, 400, (54, 2)).astype(np.float32)
    a = CornerResult(True, c, (640, 480), True)
    none = CornerResult(False, None, (640, 480))
    assert same_view(a, CornerResult(True, c + 0.2, (640, 480), True), tol_px=0.5)
    assert not same_view(a, CornerResult(True, c + 1.0, (640, 480), True), tol_px=0.5)
    assert same_view(none, none, tol_px=0.5)
    assert not same_view(a, none, tol_px=0.5) and not same_view(none, a, tol_px=0.5)


def test_coverage_hint_names_the_image_corners_not_reached():
    from services.calibration.coverage import coverage_hint

    assert coverage_hint([], None).startswith("No views yet")
    centre = np.array([[300.0, 220.0], [310.0, 230.0]])
    text = coverage_hint([centre], (640, 480))
    assert text.startswith("Corners cover 3 % of the image")  # 1 of 36 cells
    assert "top left, top right, bottom left, bottom right corners" in text
    corners = np.array([[5.0, 5.0], [630.0, 5.0], [5.0, 470.0], [630.0, 470.0]])
    text = coverage_hint([centre, corners], (640, 480))
    assert text.startswith("Corners cover 14 % of the image.")
