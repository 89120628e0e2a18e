"""The calibration wizard in the console on the real simulated cell.

The wizard and the calibration never see the simulator's truth; only these tests read
``sim_cell.truth()`` to judge the result (intrinsics, mount) and the robot's motion.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from PySide6 import QtCore

from services.geometry import Pose, invert, pose_to_matrix
from services.settings import Settings, with_value
from services.vision.calibration import load_camera_calibration, load_hand_eye

LEFT = QtCore.Qt.MouseButton.LeftButton

# Camera-page views for the hand-held test: the flange turned about a point on the
# table below home and rolled, so the (fixed) board is seen tilted different ways.
_PIVOT = np.array([450.0, 0.0, 0.0])
_VIEWS = [(0, 0, 0), (14, 0, 20), (0, 14, -20), (-14, 0, 10), (0, -14, -10), (10, 10, 30)]


def _view_pose(ax: float, ay: float, rz: float) -> Pose:
    from services.geometry import matrix_to_pose, rot_x, rot_y, rot_z

    lift = pose_to_matrix(Pose(450, 0, 560, 180, 0, 0))
    r = np.eye(4)
    r[:3, :3] = rot_x(ax) @ rot_y(ay)
    shift, back = np.eye(4), np.eye(4)
    shift[:3, 3], back[:3, 3] = _PIVOT, -_PIVOT
    roll = np.eye(4)
    roll[:3, :3] = rot_z(rz)
    return matrix_to_pose(shift @ r @ back @ lift @ roll)


@pytest.fixture
def console(qtbot, start_console):
    c = start_console(with_value(with_value(Settings(), "robot.speed_mm_s", 250.0),
                                 "camera.max_fps", 30.0))
    qtbot.waitUntil(lambda: c.robot.state == "connected" and c.latest() is not None,
                    timeout=10000)
    cal = c.calibration
    cal.hand_eye_orbits, cal.hand_eye_ring, cal.camera_plan_orbits = 4, 4, 4  # < 60 s
    return c


def _open(qtbot, console, sim_cell):
    console.calibration.action.trigger()  # the Tools → Calibration… menu action
    wiz = console.calibration.wizard
    assert wiz is not None and wiz.isVisible()
    assert sim_cell.truth()["mode"] == "calibration"
    assert "chessboard" in wiz.camera_page.setup_note.text()
    return wiz


def _move(qtbot, console, pose: Pose) -> float:
    cmd = console.robot.move_linear(pose, console.settings.robot.speed_mm_s)
    with qtbot.waitSignal(cmd.done, timeout=15000):
        pass
    return time.monotonic()


def _mount_error_mm(truth, T_flange_cam) -> float:
    d = invert(np.array(truth["mount"])) @ np.asarray(T_flange_cam)
    return float(np.linalg.norm(d[:3, 3]))


def test_camera_page_by_hand_then_hand_eye_plan(qtbot, console, sim_cell):
    cal = console.calibration
    wiz = _open(qtbot, console, sim_cell)
    page = wiz.camera_page
    truth = sim_cell.truth()

    # [camera page] the operator poses the robot, waits for the corners, captures
    for k, view in enumerate(_VIEWS):
        t_done = _move(qtbot, console, _view_pose(*view))
        qtbot.waitUntil(lambda t=t_done: cal.last_preview is not None
                        and cal.last_preview[0].timestamp > t + 0.2
                        and cal.last_preview[1].found and cal.preview_steady, timeout=5000)
        assert page.capture_button.isEnabled()
        qtbot.mouseClick(page.capture_button, LEFT)
        assert page.views == k + 1, page.message.text()
    assert page.progress.text() == f"{len(_VIEWS)} / 12 views (minimum 6)"
    qtbot.mouseClick(page.capture_button, LEFT)  # the same view again is refused
    assert page.views == len(_VIEWS) and "nearly view" in page.message.text()

    qtbot.mouseClick(page.calibrate_button, LEFT)
    qtbot.waitUntil(lambda: cal.camera_result is not None, timeout=20000)
    calib = cal.camera_result
    fx_err = 100 * (calib.intrinsics.fx / truth["intrinsics"]["fx"] - 1)
    print(f"camera page, {len(_VIEWS)} views by hand: RMS {calib.rms_px:.3f} px, "
          f"fx error {fx_err:+.3f} %")
    assert calib.rms_px < 1.0
    assert abs(fx_err) < 1.0
    assert page.result["rms"].text().startswith(f"{calib.rms_px:.3f} px")

    qtbot.mouseClick(page.save_button, LEFT)
    loaded = load_camera_calibration(cal.camera_path)
    assert loaded.intrinsics.fx == pytest.approx(calib.intrinsics.fx, rel=1e-9)
    assert str(cal.camera_path) in page.saved_path.text()

    # [hand-eye page] fed by page 1's result; the plan starts from home
    wiz.next()
    he_page = wiz.hand_eye_page
    assert "from page 1" in he_page.intrinsics_note.text()
    qtbot.mouseClick(he_page.run_button, LEFT)
    assert cal.run is not None
    run = cal.run
    qtbot.waitUntil(lambda: cal.run is None, timeout=60000)
    assert cal.hand_eye_result is not None, he_page.message.text()
    he = cal.hand_eye_result
    err = _mount_error_mm(truth, he.T_flange_cam)
    print(f"hand-eye plan: {run.visited} poses, {len(run.views)} views in "
          f"{run.duration_s:.1f} s; mount translation error {err:.2f} mm; board spread "
          f"{he.translation_spread_mm:.2f} mm / {he.rotation_spread_deg:.3f} deg RMS")
    assert err < 3.0
    assert he_page.result["spread_t"].text().endswith(f"max {he.translation_max_mm:.2f} mm")
    assert he_page.progress.value() == he_page.progress.maximum()

    # [save] the pick uses the new files at once
    assert console.pick.calibration is None  # no files at the start of this test
    qtbot.mouseClick(he_page.save_button, LEFT)
    saved = load_hand_eye(cal.hand_eye_path)
    assert np.allclose(saved.T_flange_cam, he.T_flange_cam)
    assert console.pick.calibration is not None
    assert np.allclose(console.pick.sequence.calibration.T_flange_cam, he.T_flange_cam)

    wiz.close()
    assert cal.wizard is None
    assert sim_cell.truth()["mode"] == "objects"


def test_robot_views_then_cancel_mid_plan_stops_the_robot(qtbot, console, sim_cell):
    cal = console.calibration
    wiz = _open(qtbot, console, sim_cell)
    page = wiz.camera_page
    qtbot.waitUntil(lambda: cal.last_preview is not None and cal.last_preview[1].found,
                    timeout=5000)
    qtbot.mouseClick(page.robot_button, LEFT)
    assert page.robot_button.text() == "Stop robot"
    qtbot.waitUntil(lambda: cal.run is None, timeout=40000)
    assert page.views >= 6, page.message.text()
    print(f"robot views: {cal.last_run.visited} poses, {page.views} views in "
          f"{cal.last_run.duration_s:.1f} s")
    qtbot.mouseClick(page.calibrate_button, LEFT)
    qtbot.waitUntil(lambda: cal.camera_result is not None, timeout=20000)
    fx_true = sim_cell.truth()["intrinsics"]["fx"]
    assert cal.camera_result.intrinsics.fx == pytest.approx(fx_true, rel=0.01)

    wiz.next()
    he_page = wiz.hand_eye_page
    assert "not saved yet" in he_page.intrinsics_note.text()
    qtbot.mouseClick(he_page.run_button, LEFT)
    run = cal.run
    # cancel while the robot is moving to a view of the plan
    qtbot.waitUntil(lambda: run.visited >= 3 and sim_cell.truth()["moving"], timeout=20000)
    qtbot.mouseClick(he_page.cancel_button, LEFT)
    t_cancel = time.monotonic()
    qtbot.waitUntil(lambda: not sim_cell.truth()["moving"], timeout=1000)
    stopped_after = time.monotonic() - t_cancel
    print(f"cancelled at view {run.visited}; robot still {stopped_after * 1000:.0f} ms later")
    assert cal.run is None and not run.running
    assert "cancelled" in he_page.message.text()
    assert cal.hand_eye_result is None and not he_page.save_button.isEnabled()
    assert he_page.run_button.isEnabled()
    assert console.jog.buttons["jog_plus_x"].isEnabled()
    flange = sim_cell.truth()["flange"]
    qtbot.wait(300)
    assert sim_cell.truth()["flange"] == flange  # nothing more was sent

    # closing the wizard mid-plan stops the robot too, and puts the objects back
    qtbot.mouseClick(he_page.run_button, LEFT)
    run = cal.run
    qtbot.waitUntil(lambda: run.visited >= 2 and sim_cell.truth()["moving"], timeout=20000)
    wiz.close()
    qtbot.waitUntil(lambda: not sim_cell.truth()["moving"], timeout=1000)
    assert not run.running and cal.wizard is None
    assert sim_cell.truth()["mode"] == "objects"
    assert any("the wizard was closed" in m for m in console.log_pane.messages())
