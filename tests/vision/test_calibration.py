"""Camera and hand-eye calibration on the simulator's chessboard renders."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from services.geometry import invert, rot_z
from services.sim.render import Renderer, project_point
from services.sim.world import DEFAULT_MOUNT, World, default_intrinsics
from services.vision.calibration import (
    BoardSpec,
    CalibrationError,
    CalibrationSession,
    HandEyeSession,
    board_pose,
    calibrate_hand_eye,
    detect_corners,
    load_camera_calibration,
    load_hand_eye,
    save_camera_calibration,
    save_hand_eye,
)

TRUTH = default_intrinsics()


def _look_at(eye, target, roll_deg):
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, (0.0, 0.0, 1.0))
    x /= np.linalg.norm(x)
    t = np.eye(4)
    t[:3, :3] = np.c_[x, np.cross(z, x), z] @ rot_z(roll_deg)
    t[:3, 3] = eye
    return t


@pytest.fixture(scope="module")
def cell():
    world = World.random(5)
    world.show_chessboard(True)
    cb = world.chessboard
    board = BoardSpec(cb.inner_cols, cb.inner_rows, cb.square_mm)
    return world, Renderer(TRUTH, rng=np.random.default_rng(5)), board


@pytest.fixture(scope="module")
def views(cell):
    """Board views from 16 camera poses (aimed with the true mount: the test's setup,
    not an input to the calibration), with the flange poses that produced them."""
    world, renderer, _ = cell
    cb = world.chessboard
    rng = np.random.default_rng(11)
    out = []
    for _ in range(16):
        d, tilt, az = rng.uniform(480, 620), math.radians(rng.uniform(0, 35)), rng.uniform(0, 6.3)
        eye = np.array([cb.x, cb.y, 0.0]) + d * np.array(
            [math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az), math.cos(tilt)])
        t_cam = _look_at(eye, (cb.x + rng.uniform(-20, 20), cb.y + rng.uniform(-20, 20), 0),
                         rng.uniform(-40, 40))
        t_flange = t_cam @ invert(DEFAULT_MOUNT)
        out.append((renderer.render(world, t_cam), t_flange))
    return out


def _truth_corners(world, t_base_cam):
    return np.array([project_point(TRUTH, t_base_cam, p) for p in world.chessboard.corners_base()])


# ------------------------------------------------------------------------ corners

def test_board_spec_validation():
    assert BoardSpec(9, 6, 25.0).object_points().shape == (54, 3)
    assert BoardSpec(9, 6).orientable and not BoardSpec(7, 7).orientable
    with pytest.raises(ValueError, match="cols"):
        BoardSpec(2, 6)
    with pytest.raises(ValueError, match="square_mm"):
        BoardSpec(9, 6, float("nan"))


@pytest.mark.parametrize("roll", [0.0, 90.0, 180.0, -90.0, 150.0])
def test_corners_are_subpixel_and_in_board_order_whatever_the_roll(cell, roll):
    world, renderer, board = cell
    cb = world.chessboard
    t_cam = _look_at(np.array([cb.x + 40, cb.y - 30, 560.0]), (cb.x, cb.y, 0.0), roll)
    res = detect_corners(renderer.render(world, t_cam), board)
    assert res.found and res.oriented and res.corners.shape == (54, 2)
    err = np.linalg.norm(res.corners - _truth_corners(world, t_cam), axis=1)
    assert err.max() < 0.2, f"corner error up to {err.max():.3f} px"


def test_no_board_and_bad_images(cell):
    world, renderer, board = cell
    res = detect_corners(np.full((480, 640, 3), 128, np.uint8), board)
    assert not res.found and res.corners is None and "no 9 x 6" in res.message
    with pytest.raises(ValueError, match="uint8"):
        detect_corners(np.zeros((480, 640), np.float32), board)
    with pytest.raises(ValueError, match="numpy array"):
        detect_corners("frame.png", board)


# ------------------------------------------------------------------------- camera

def test_camera_calibration_recovers_the_focal_length(views, cell, tmp_path):
    _, _, board = cell
    session = CalibrationSession(board, fix_k3=True)
    found = [session.add_view(img).found for img, _ in views]
    assert session.count == sum(found) >= 12
    calib = session.calibrate()
    i = calib.intrinsics
    assert abs(i.fx / TRUTH.fx - 1) < 0.005
    assert abs(i.fy / TRUTH.fy - 1) < 0.005
    assert math.hypot(i.cx - TRUTH.cx, i.cy - TRUTH.cy) < 3.0
    assert calib.rms_px < 0.5 and len(calib.per_view_rms_px) == session.count

    path = save_camera_calibration(tmp_path / "cam" / "camera.yaml", calib)
    back = load_camera_calibration(path)
    assert back.intrinsics.matrix == pytest.approx(i.matrix)
    assert back.intrinsics.dist_coeffs == pytest.approx(i.dist_coeffs)
    assert back.rms_px == pytest.approx(calib.rms_px) and back.n_views == calib.n_views
    # what an OpenCV or ROS user reads
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    assert fs.getNode("camera_matrix").mat().shape == (3, 3)
    assert fs.getNode("distortion_coefficients").mat().size == 5
    assert int(fs.getNode("image_width").real()) == 640
    assert int(fs.getNode("image_height").real()) == 480
    assert fs.getNode("rms").real() == pytest.approx(calib.rms_px)
    fs.release()


def test_camera_session_errors(cell):
    _, _, board = cell
    s = CalibrationSession(board)
    with pytest.raises(CalibrationError, match="no view"):
        s.calibrate()
    assert not s.add_view(np.full((480, 640, 3), 90, np.uint8)).found
    assert s.count == 0


def test_camera_session_refuses_a_different_image_size(cell, views):
    _, _, board = cell
    s = CalibrationSession(board)
    s.add_view(views[0][0])
    with pytest.raises(ValueError, match="640 x 480"):
        s.add_view(np.zeros((240, 320, 3), np.uint8))


def test_loading_bad_files(tmp_path):
    with pytest.raises(CalibrationError, match="no camera calibration"):
        load_camera_calibration(tmp_path / "absent.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n")
    with pytest.raises(CalibrationError, match="camera_matrix"):
        load_camera_calibration(bad)
    bad.write_text("this: is: not: yaml: [\n")
    with pytest.raises(CalibrationError):
        load_camera_calibration(bad)
    with pytest.raises(CalibrationError, match="no hand-eye calibration"):
        load_hand_eye(tmp_path / "absent.yaml")
    he = tmp_path / "he.yaml"
    fs = cv2.FileStorage(str(he), cv2.FILE_STORAGE_WRITE)
    fs.write("T_flange_cam", 2 * np.eye(4))
    fs.release()
    with pytest.raises(CalibrationError, match="T_flange_cam is not a rigid"):
        load_hand_eye(he)


# ----------------------------------------------------------------------- hand-eye

def _rotation_error_deg(a, b):
    r = a[:3, :3].T @ b[:3, :3]
    return math.degrees(math.acos(np.clip((np.trace(r) - 1) / 2, -1, 1)))


@pytest.mark.parametrize("refine", [False, True])
def test_hand_eye_recovers_the_mount(views, cell, tmp_path, refine):
    _, _, board = cell
    session = HandEyeSession(board, TRUTH)
    for img, flange in views:
        session.add_view(img, flange)
    calib = session.calibrate(refine=refine)
    err = np.linalg.norm(calib.T_flange_cam[:3, 3] - DEFAULT_MOUNT[:3, 3])
    assert err < 2.0, f"mount translation off by {err:.2f} mm"
    assert _rotation_error_deg(calib.T_flange_cam, DEFAULT_MOUNT) < 0.3
    # the operator's check: the board stays put in the base frame
    assert calib.translation_spread_mm < 1.0 and calib.rotation_spread_deg < 0.2
    assert (not refine) or calib.reprojection_rms_px < 0.5

    back = load_hand_eye(save_hand_eye(tmp_path / "hand_eye.yaml", calib))
    assert back.T_flange_cam == pytest.approx(calib.T_flange_cam)
    assert back.translation_spread_mm == pytest.approx(calib.translation_spread_mm)
    assert back.method == calib.method and back.n_views == calib.n_views


def test_a_wrong_flange_pose_shows_in_the_residual(views, cell):
    _, _, board = cell
    poses = [board_pose(detect_corners(img, board).corners, board, TRUTH)[0]
             for img, _ in views[:10]]
    flanges = [f.copy() for _, f in views[:10]]
    good = calibrate_hand_eye(flanges, poses)
    flanges[3][:3, 3] += (6.0, -4.0, 0.0)     # the robot reported a pose 7 mm off
    bad = calibrate_hand_eye(flanges, poses)
    assert bad.translation_max_mm > 5 * good.translation_max_mm
    assert bad.translation_max_mm > 2.0


def test_hand_eye_refuses_degenerate_motion(views, cell):
    _, _, board = cell
    img, flange = views[0]
    pose = board_pose(detect_corners(img, board).corners, board, TRUTH)[0]
    with pytest.raises(CalibrationError, match="at least 3"):
        calibrate_hand_eye([flange, flange], [pose, pose])
    with pytest.raises(CalibrationError, match="3 flange poses but 2"):
        calibrate_hand_eye([flange] * 3, [pose] * 2)
    shifted = [flange @ np.diag([1.0, 1.0, 1.0, 1.0]) for _ in range(4)]
    for k, t in enumerate(shifted):
        t[:3, 3] += (10.0 * k, 0.0, 0.0)
    with pytest.raises(CalibrationError, match="rotation"):
        calibrate_hand_eye(shifted, [pose] * 4)
    turns = []
    for k in range(4):                          # turns about the flange z axis only
        t = flange.copy()
        t[:3, :3] = flange[:3, :3] @ rot_z(20.0 * k)[:3, :3]
        turns.append(t)
    with pytest.raises(CalibrationError, match="one axis"):
        calibrate_hand_eye(turns, [pose] * 4)
    with pytest.raises(ValueError, match="cols \\+ rows odd"):
        HandEyeSession(BoardSpec(7, 7), TRUTH)
    with pytest.raises(ValueError, match="method"):
        calibrate_hand_eye([flange] * 3, [pose] * 3, method="magic")
