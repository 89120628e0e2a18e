"""The binocular model (eqs. 2-4), its printed form, and the general triangulation."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from services.geometry import (
    CameraIntrinsics,
    invert,
    pose_to_matrix,
    rot_y,
    rot_z,
    transform_points,
    translation,
)
from services.vision.stereo import (
    DegenerateGeometry,
    DegenerateReason,
    baseline_move,
    binocular_position,
    camera_pose,
    locate_binocular,
    paper_binocular_position,
    triangulate,
)

F = 800.0
D = 40.0


def _ideal(p_cam, *, f=F):
    """Ideal image coordinates (from the principal point) of a camera-frame point."""
    x, y, z = p_cam
    return (f * x / z, f * y / z)


def _views(p, d=D):
    """Centres of p (camera 1's frame) in view 1 and in view 2 (camera at (d, 0, 0))."""
    return _ideal(p), _ideal((p[0] - d, p[1], p[2]))


# ------------------------------------------------------------ hand-computed cases

def test_hand_computed_between_the_cameras():
    # P = (30, 15, 400): x_i1 = 800*30/400 = 60, x_i2 = 800*(30-40)/400 = -20, y = 30.
    # d = 80 px; Z = 800*40/80 = 400; X = 60/800*400 = 30; Y = 30/800*400 = 15.
    assert binocular_position((60, 30), (-20, 30), focal_px=800, baseline_mm=40) == \
        pytest.approx((30.0, 15.0, 400.0))


def test_hand_computed_beside_both_cameras():
    # P = (-50, -20, 250): x_i1 = -160, x_i2 = 800*(-90)/250 = -288, y = -64.
    # d = 128 px; Z = 32000/128 = 250; X = -160/800*250 = -50; Y = -64/800*250 = -20.
    assert binocular_position((-160, -64), (-288, -64), focal_px=800, baseline_mm=40) == \
        pytest.approx((-50.0, -20.0, 250.0))


def test_separate_fx_fy_and_negative_baseline():
    p = np.array([12.0, -33.0, 520.0])
    fx, fy = 810.0, 790.0
    for d in (D, -D):
        v1 = (fx * p[0] / p[2], fy * p[1] / p[2])
        v2 = (fx * (p[0] - d) / p[2], fy * p[1] / p[2])
        got = binocular_position(v1, v2, focal_px=(fx, fy), baseline_mm=d)
        assert got == pytest.approx(tuple(p), abs=1e-9)


@pytest.mark.parametrize("x", [-300.0, -10.0, 0.0, 5.0, 20.0, 39.0, 45.0, 400.0])
def test_signed_form_recovers_any_x(x):
    p = (x, 22.0, 450.0)
    assert binocular_position(*_views(p), focal_px=F, baseline_mm=D) == \
        pytest.approx(p, abs=1e-9)


# ---------------------------------------------------- where the printed form agrees

@pytest.mark.parametrize("x", [0.0, 5.0, 20.0, 33.0, 40.0])
def test_printed_form_agrees_between_the_cameras_with_mirrored_x2(x):
    p = (x, -17.0, 380.0)
    xp, yp, zp = paper_binocular_position(*_views(p), focal_px=F, baseline_mm=D)
    # eq. (2) gives Z; eq. (3) gives X from the middle of the baseline; eq. (4) gives Y.
    assert (xp, yp, zp) == pytest.approx((x - D / 2, p[1], p[2]), abs=1e-9)


@pytest.mark.parametrize("x", [-120.0, -5.0, 45.0, 150.0])
def test_printed_form_underestimates_depth_outside_the_cameras(x):
    p = (x, 10.0, 380.0)
    _, _, zp = paper_binocular_position(*_views(p), focal_px=F, baseline_mm=D)
    # |x_i1| + |x_i2| > x_i1 - x_i2 once both have the same sign.
    assert zp < p[2] - 1.0
    # the exact value: |x_i1| + |x_i2| = f (|X| + |X - D|) / Z
    assert zp == pytest.approx(D * p[2] / (abs(x) + abs(x - D)))
    assert binocular_position(*_views(p), focal_px=F, baseline_mm=D) == \
        pytest.approx(p, abs=1e-9)


def test_printed_eq3_with_x2_as_measured_is_half_the_baseline():
    for x in (0.0, 10.0, 30.0):
        xp, _, _ = paper_binocular_position(*_views((x, 0.0, 300.0)), focal_px=F,
                                            baseline_mm=D, x2_axis="camera")
        assert xp == pytest.approx(D / 2)


# -------------------------------------------------------------------- degenerate

@pytest.mark.parametrize("p1, p2, d, reason", [
    ((60, 30), None, D, DegenerateReason.MISSING_VIEW),
    (None, (60, 30), D, DegenerateReason.MISSING_VIEW),
    ((np.nan, 30), (-20, 30), D, DegenerateReason.NON_FINITE),
    ((60, 30), (-20, np.inf), D, DegenerateReason.NON_FINITE),
    ((60, 30), (-20, 30), np.nan, DegenerateReason.NON_FINITE),
    ((60, 30), (-20, 30), 0.0, DegenerateReason.ZERO_BASELINE),
    ((60, 30), (60, 30), D, DegenerateReason.ZERO_DISPARITY),
    ((60, 30), (59.6, 30), D, DegenerateReason.ZERO_DISPARITY),
    ((-20, 30), (60, 30), D, DegenerateReason.BEHIND_CAMERA),
])
def test_binocular_degenerate(p1, p2, d, reason):
    with pytest.raises(DegenerateGeometry) as info:
        binocular_position(p1, p2, focal_px=F, baseline_mm=d)
    assert info.value.reason is reason
    assert isinstance(info.value, ValueError)


def test_non_finite_focal_and_malformed_input():
    with pytest.raises(DegenerateGeometry) as info:
        binocular_position((1, 2), (0, 2), focal_px=np.nan, baseline_mm=D)
    assert info.value.reason is DegenerateReason.NON_FINITE
    with pytest.raises(ValueError, match="focal_px must be positive"):
        binocular_position((1, 2), (0, 2), focal_px=-3, baseline_mm=D)
    with pytest.raises(ValueError, match="p1 must be two numbers"):
        binocular_position((1, 2, 3), (0, 2), focal_px=F, baseline_mm=D)
    with pytest.raises(ValueError, match="p2 must be two numbers"):
        binocular_position((1, 2), "left", focal_px=F, baseline_mm=D)


# ------------------------------------------------------------- the general method

K = CameraIntrinsics(620.0, 615.0, 322.0, 236.0, 640, 480, (-0.12, 0.05, 0.001, -0.0008, 0.0))
T_FLANGE_CAM = pose_to_matrix((35.0, -8.0, 60.0, 0.4, -0.6, 90.5))


def _project(p_base, t_base_cam, intr=K):
    p_cam = transform_points(invert(t_base_cam), p_base)
    img, _ = cv2.projectPoints(p_cam.reshape(1, 1, 3), np.zeros(3), np.zeros(3),
                               intr.matrix, intr.dist_coeffs)
    return img.reshape(2)


def _scene(err_mm=0.0, err_deg=0.0):
    """Flange 1 looking down; flange 2 = the D move, plus a reached-pose error."""
    t_bf1 = pose_to_matrix((450.0, 20.0, 430.0, 180.0, 0.0, 0.0))
    t_bf2_cmd = baseline_move(t_bf1, T_FLANGE_CAM, baseline_mm=D)
    # what the robot reached: move err_mm further along camera x and turn err_deg
    t_bc1 = camera_pose(t_bf1, T_FLANGE_CAM)
    extra = translation(err_mm, 0, 0) @ np.block(
        [[rot_y(err_deg) @ rot_z(0.5 * err_deg), np.zeros((3, 1))], [np.zeros((1, 3)), 1.0]])
    t_bc2_reached = camera_pose(t_bf2_cmd, T_FLANGE_CAM) @ extra
    t_bf2_reached = t_bc2_reached @ invert(T_FLANGE_CAM)
    return t_bf1, t_bf2_cmd, t_bf2_reached, t_bc1


def test_baseline_move_is_a_pure_camera_x_translation():
    t_bf1, t_bf2, _, _ = _scene()
    rel = invert(camera_pose(t_bf1, T_FLANGE_CAM)) @ camera_pose(t_bf2, T_FLANGE_CAM)
    assert np.allclose(rel, translation(D, 0, 0), atol=1e-9)


@pytest.mark.parametrize("target", [(450.0, 20.0, 10.0), (380.0, -60.0, 0.0),
                                    (520.0, 80.0, 25.0)])
def test_triangulation_is_exact_for_a_pure_move_and_matches_binocular(target):
    t_bf1, t_bf2, _, t_bc1 = _scene()
    t_bc2 = camera_pose(t_bf2, T_FLANGE_CAM)
    c1, c2 = _project(np.array(target), t_bc1), _project(np.array(target), t_bc2)
    tri = triangulate(c1, c2, intrinsics=K, T_base_cam1=t_bc1, T_base_cam2=t_bc2)
    bino = locate_binocular(c1, c2, intrinsics=K, baseline_mm=D, T_base_cam1=t_bc1)
    assert tri.base_mm == pytest.approx(target, abs=1e-6)
    assert bino.base_mm == pytest.approx(target, abs=1e-6)
    assert tri.camera_mm == pytest.approx(bino.camera_mm, abs=1e-6)
    assert tri.disparity_px == pytest.approx(bino.disparity_px, abs=1e-6)
    assert tri.ray_gap_mm < 1e-6
    assert tri.baseline_mm == pytest.approx(D)


def test_reached_pose_error_does_not_bias_triangulation():
    """The robot reaches D + 0.8 mm with a 0.3 deg turn; the general method uses the
    reached poses and stays exact, the nominal binocular model does not."""
    target = np.array([470.0, 45.0, 12.0])
    t_bf1, _, t_bf2_reached, t_bc1 = _scene(err_mm=0.8, err_deg=0.3)
    t_bc2 = camera_pose(t_bf2_reached, T_FLANGE_CAM)
    c1, c2 = _project(target, t_bc1), _project(target, t_bc2)
    tri = triangulate(c1, c2, intrinsics=K, T_base_cam1=t_bc1, T_base_cam2=t_bc2)
    bino = locate_binocular(c1, c2, intrinsics=K, baseline_mm=D, T_base_cam1=t_bc1)
    assert tri.base_mm == pytest.approx(tuple(target), abs=1e-6)
    assert np.linalg.norm(np.subtract(bino.base_mm, target)) > 20.0


def test_sigma_matches_monte_carlo():
    target = np.array([440.0, 10.0, 5.0])
    t_bf1, t_bf2, _, t_bc1 = _scene()
    t_bc2 = camera_pose(t_bf2, T_FLANGE_CAM)
    c1, c2 = _project(target, t_bc1), _project(target, t_bc2)
    res = triangulate(c1, c2, intrinsics=K, T_base_cam1=t_bc1, T_base_cam2=t_bc2,
                      pixel_sigma=0.5)
    rng = np.random.default_rng(3)
    samples = np.array([
        triangulate(c1 + rng.normal(0, 0.5, 2), c2 + rng.normal(0, 0.5, 2), intrinsics=K,
                    T_base_cam1=t_bc1, T_base_cam2=t_bc2).camera_mm
        for _ in range(1500)])
    assert samples.std(axis=0) == pytest.approx(res.sigma_camera_mm, rel=0.12)
    # depth is the weak axis of a short baseline
    assert res.sigma_camera_mm[2] > 5 * max(res.sigma_camera_mm[:2])
    bino = locate_binocular(c1, c2, intrinsics=K, baseline_mm=D, T_base_cam1=t_bc1)
    assert bino.sigma_camera_mm == pytest.approx(res.sigma_camera_mm, rel=0.05)
    assert np.linalg.norm(res.sigma_base_mm) == pytest.approx(
        np.linalg.norm(res.sigma_camera_mm), rel=1e-6)


def test_inconsistent_centres_show_a_ray_gap():
    target = np.array([450.0, 20.0, 10.0])
    t_bf1, t_bf2, _, t_bc1 = _scene()
    t_bc2 = camera_pose(t_bf2, T_FLANGE_CAM)
    c1 = _project(target, t_bc1)
    c2 = _project(target, t_bc2) + (0.0, 6.0)      # 6 px off along the epipolar normal
    res = triangulate(c1, c2, intrinsics=K, T_base_cam1=t_bc1, T_base_cam2=t_bc2)
    assert res.ray_gap_mm > 2.0


def test_triangulation_degenerate():
    target = np.array([450.0, 20.0, 10.0])
    t_bf1, t_bf2, _, t_bc1 = _scene()
    t_bc2 = camera_pose(t_bf2, T_FLANGE_CAM)
    c1, c2 = _project(target, t_bc1), _project(target, t_bc2)
    kw = dict(intrinsics=K, T_base_cam1=t_bc1, T_base_cam2=t_bc2)

    def reason(*args, **over):
        with pytest.raises(DegenerateGeometry) as info:
            triangulate(*args, **{**kw, **over})
        return info.value.reason

    assert reason(c1, None) is DegenerateReason.MISSING_VIEW
    assert reason((np.nan, 3.0), c2) is DegenerateReason.NON_FINITE
    bad = t_bc2.copy()
    bad[0, 3] = np.inf
    assert reason(c1, c2, T_base_cam2=bad) is DegenerateReason.NON_FINITE
    assert reason(c1, c1, T_base_cam2=t_bc1) is DegenerateReason.ZERO_BASELINE
    # the same pixel in both views of a pure translation: parallel rays
    assert reason(c1, c1) is DegenerateReason.ZERO_DISPARITY
    # swapped views: the rays meet behind the cameras
    assert reason(c2, c1) is DegenerateReason.BEHIND_CAMERA
    with pytest.raises(ValueError, match="not a rigid transform"):
        triangulate(c1, c2, intrinsics=K, T_base_cam1=2 * t_bc1, T_base_cam2=t_bc2)
    with pytest.raises(ValueError, match="shape"):
        triangulate(c1, c2, intrinsics=K, T_base_cam1=np.eye(3), T_base_cam2=t_bc2)
