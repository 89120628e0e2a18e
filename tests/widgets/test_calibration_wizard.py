"""The calibration wizard's pages, driven as a user would, on rendered board views."""

from __future__ import annotations

import numpy as np
import pytest
from PySide6 import QtCore

from services.geometry import CameraIntrinsics, Pose, pose_to_matrix
from services.vision.calibration import (
    BoardSpec,
    CameraCalibration,
    CornerResult,
    HandEyeCalibration,
    detect_corners,
)
from widgets.calibration_wizard import CalibrationWizard

LEFT = QtCore.Qt.MouseButton.LeftButton
BOARD = BoardSpec(9, 6, 25.0)


@pytest.fixture(scope="module")
def board_view():
    """A rendered view of the simulator's board from home, and one of bare table."""
    from services.sim.render import Renderer
    from services.sim.world import World, default_intrinsics, home_camera_pose

    world = World.random(3)
    world.show_chessboard(True)
    ren = Renderer(default_intrinsics(), noise_sigma=1.0, rng=0)
    shown = ren.render(world, home_camera_pose())
    world.show_chessboard(False)
    return shown, ren.render(world, home_camera_pose())


@pytest.fixture
def wizard(qtbot):
    w = CalibrationWizard(9, 6, goal_views=12, min_views=6)
    qtbot.addWidget(w)
    w.show()
    return w


def test_capture_only_when_corners_are_found(qtbot, wizard, board_view):
    page = wizard.camera_page
    image, empty = board_view
    res = detect_corners(image, BOARD)
    assert res.found
    page.show_preview(empty, detect_corners(empty, BOARD))
    assert not page.capture_button.isEnabled()
    assert "no 9 x 6 chessboard" in page.detect_status.text()
    assert page.preview.corners_shown == 0

    page.show_preview(image, res, steady=False)  # moved since the previous preview
    assert not page.capture_button.isEnabled()
    assert "hold still" in page.detect_status.text()
    page.show_preview(image, res)
    assert page.capture_button.isEnabled()
    assert page.preview.corners_shown == 54
    with qtbot.waitSignal(page.capture_requested, timeout=1000):
        qtbot.mouseClick(page.capture_button, LEFT)


def test_progress_count_and_calibrate_needs_the_minimum(qtbot, wizard, board_view):
    page = wizard.camera_page
    res = detect_corners(board_view[0], BOARD)
    quad = res.corners[[0, 8, 53, 45]]
    page.set_views(5, [quad] * 5, "Corners cover 8 % of the image")
    assert page.progress.text() == "5 / 12 views (minimum 6)"
    assert not page.calibrate_button.isEnabled()
    assert "at least 6" in page.calibrate_button.toolTip()
    page.set_views(6, [quad] * 6, "Corners cover 8 % of the image")
    assert page.calibrate_button.isEnabled()
    assert page.coverage.text().startswith("Corners cover 8 %")
    page.set_busy(True, "calibrating from 6 views…")
    assert not page.calibrate_button.isEnabled() and not page.capture_button.isEnabled()
    assert page.busy_bar.isVisibleTo(page)
    page.set_busy(False)
    with qtbot.waitSignal(page.calibrate_requested, timeout=1000):
        qtbot.mouseClick(page.calibrate_button, LEFT)


def test_camera_result_is_shown_and_save_enabled(qtbot, wizard):
    page = wizard.camera_page
    assert not page.save_button.isEnabled()
    intr = CameraIntrinsics(811.2, 809.9, 322.0, 237.5, width=640, height=480,
                            dist=(-0.081, 0.02, 0.0001, -0.0002, 0.0))
    page.show_result(CameraCalibration(intr, 0.0437, 8, (0.04, 0.06, 0.03)))
    assert page.result["rms"].text() == "0.044 px over 8 views"
    assert page.result["fx"].text() == "811.20 px"
    assert page.result["cy"].text() == "237.50 px"
    assert page.result["dist"].text().startswith("-0.0810 +0.0200")
    assert page.result["worst_view"].text() == "view 2: 0.060 px"
    assert page.save_button.isEnabled()
    with qtbot.waitSignal(page.save_requested, timeout=1000):
        qtbot.mouseClick(page.save_button, LEFT)
    page.show_saved("/data/camera.yaml")
    assert page.saved_path.text() == "saved /data/camera.yaml"


def test_robot_button_turns_into_stop_while_the_robot_poses(qtbot, wizard):
    page = wizard.camera_page
    with qtbot.waitSignal(page.robot_views_requested, timeout=1000):
        qtbot.mouseClick(page.robot_button, LEFT)
    page.set_robot_running(True)
    assert page.robot_button.text() == "Stop robot"
    assert not page.capture_button.isEnabled()
    with qtbot.waitSignal(page.robot_stop_requested, timeout=1000):
        qtbot.mouseClick(page.robot_button, LEFT)
    page.set_robot_running(False)
    assert page.robot_button.text() == "Robot views"


def _hand_eye(spread_mm: float) -> HandEyeCalibration:
    t = pose_to_matrix(Pose(0.2, -55.1, 30.3, 1.4, -1.1, 90.2))
    return HandEyeCalibration(t, 10, spread_mm / 2, spread_mm, 0.02, 0.05, 0.051,
                              "park+reprojection", np.eye(4))


def test_hand_eye_page_run_cancel_and_residual(qtbot, wizard):
    wizard.next()
    page = wizard.hand_eye_page
    assert wizard.currentPage() is page
    page.set_intrinsics_source("No intrinsics yet: calibrate the camera on page 1.",
                               usable=False)
    assert not page.run_button.isEnabled()
    page.set_intrinsics_source("Intrinsics from page 1 (fx 811.2 px).", usable=True)
    assert page.run_button.isEnabled() and not page.cancel_button.isEnabled()
    with qtbot.waitSignal(page.run_requested, timeout=1000) as sig:
        qtbot.mouseClick(page.run_button, LEFT)
    assert sig.args == [True]  # "go home first" is ticked by default
    page.set_running(True)
    page.set_progress(3, 10, "view 3: moving")
    assert page.progress.text() == "3 / 10 views"
    assert page.cancel_button.isEnabled() and not page.run_button.isEnabled()
    with qtbot.waitSignal(page.cancel_requested, timeout=1000):
        qtbot.mouseClick(page.cancel_button, LEFT)
    page.set_running(False)

    page.show_result(_hand_eye(0.08))
    r = page.result
    assert r["mount_t"].text() == "0.20  -55.10  30.30 mm"
    assert r["mount_r"].text() == "1.40  -1.10  90.20 deg"
    assert r["spread_t"].text() == "0.04 mm RMS, max 0.08 mm"
    assert r["verdict"].text().startswith("consistent: the board seems to move by at most 0.08 mm")
    assert page.save_button.isEnabled()
    page.show_result(_hand_eye(6.0))
    assert r["verdict"].text().startswith("check: the board seems to move by at most 6.00 mm")
    page.show_result(None)
    assert r["mount_t"].text() == "–" and not page.save_button.isEnabled()


def test_closing_emits_closed_once(qtbot, wizard):
    with qtbot.waitSignal(wizard.closed, timeout=1000):
        wizard.close()


def test_preview_ignores_a_result_with_the_wrong_corner_count(wizard, board_view):
    bad = CornerResult(True, np.zeros((10, 2), np.float32), (640, 480), True, "10 corners")
    wizard.camera_page.preview.show_view(board_view[0], bad.corners)
    assert wizard.camera_page.preview.corners_shown == 0
