"""The view-2 planner, Qt-free: every border and corner of view 1, the depth-error
bound, the paper's fixed move, the refusal when no plan keeps the object in view."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from services.geometry import CameraIntrinsics, Pose, invert, pose_to_matrix
from services.pick.plan import PlanError
from services.pick.view_plan import ViewPlanError, fixed_views, outline_margin_px, plan_views
from services.settings import Settings, with_value

HOME = Pose(450.0, 0.0, 400.0, 180.0, 0.0, 0.0)
# a made-up camera (not the simulator's): 50 mm off the flange axis, turned 80 deg
MOUNT = pose_to_matrix(Pose(5.0, -50.0, 25.0, 2.0, -1.5, 80.0))
K = CameraIntrinsics(800.0, 800.0, 320.0, 240.0, 640, 480, (-0.08, 0.02, 0.0, 0.0, 0.0))
HEIGHT = 12.0  # the object's top above the table, mm
MARGIN = 20.0

# where view 1 sees the object's centre: each side and each corner, close to the border
BORDERS = {"left": (75, 240), "right": (565, 240), "top": (320, 45), "bottom": (320, 435),
           "top left": (75, 45), "top right": (565, 45), "bottom left": (75, 435),
           "bottom right": (565, 435)}


def _camera(pose: Pose) -> np.ndarray:
    return pose_to_matrix(pose) @ MOUNT


def _top_corners(centre_px, pose=HOME, half=(14.0, 10.0)) -> np.ndarray:
    """(4, 3) base-frame corners of a 28 x 20 mm top face whose centre view 1 sees at
    ``centre_px``."""
    t = _camera(pose)
    n = cv2.undistortPoints(np.array([[centre_px]], float), K.matrix,
                            K.dist_coeffs).reshape(2)
    d = t[:3, :3] @ np.r_[n, 1.0]
    p = t[:3, 3] + (HEIGHT - t[2, 3]) / d[2] * d
    a, b = half
    return np.array([[p[0] + sx * a, p[1] + sy * b, HEIGHT]
                     for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))])


def _project(points, t_base_cam) -> np.ndarray:
    ti = invert(t_base_cam)
    pc = points @ ti[:3, :3].T + ti[:3, 3]
    img, _ = cv2.projectPoints(pc.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K.matrix,
                               K.dist_coeffs)
    return img.reshape(-1, 2)


def _settings(**kw) -> Settings:
    s = Settings()
    for k, v in kw.items():
        s = with_value(s, k, v)
    return s


def _plan(outline, centre, pose=HOME, settings=None, **kw):
    s = settings or Settings()
    args = dict(intrinsics=K, T_flange_cam=MOUNT, baseline_mm=40.0, max_object_height_mm=50.0,
                margin_px=MARGIN, max_depth_sigma_mm=4.0, robot_settings=s.robot,
                speed_mm_s=150.0)
    args.update(kw)
    return plan_views(outline, centre, pose, **args)


@pytest.mark.parametrize("where", list(BORDERS))
def test_the_planned_views_keep_an_object_near_each_border_and_corner_in_the_image(where):
    u, v = BORDERS[where]
    corners = _top_corners((u, v))
    outline = _project(corners, _camera(HOME))
    assert outline_margin_px(outline, K) < 60  # view 1 really sees it near the border
    plan = _plan(outline, (u, v))
    view1 = plan.recentre or HOME
    for pose in (view1, plan.view2):
        # the true outline (its real height) from where the camera is planned to be
        seen = _project(corners, _camera(pose))
        assert outline_margin_px(seen, K) >= MARGIN - 0.5, (where, plan.describe())
    # the baseline lies in the image plane, at most D long, with the stated sigma
    rel = invert(_camera(view1)) @ _camera(plan.view2)
    assert np.allclose(rel[:3, :3], np.eye(3), atol=1e-9)
    assert rel[2, 3] == pytest.approx(0.0, abs=1e-6)
    assert np.linalg.norm(rel[:3, 3]) == pytest.approx(plan.baseline_mm, abs=1e-6)
    assert plan.baseline_mm <= 40.0 + 1e-9
    assert 0 < plan.depth_sigma_mm <= 4.0
    assert math.isfinite(plan.margin_px) and plan.margin_px >= MARGIN


def test_the_left_border_is_kept_where_the_fixed_move_loses_it():
    u, v = 100, 240
    corners = _top_corners((u, v))
    outline = _project(corners, _camera(HOME))
    fixed = fixed_views(HOME, T_flange_cam=MOUNT, baseline_mm=40.0)
    assert fixed.along_camera_x
    assert outline_margin_px(_project(corners, _camera(fixed.view2)), K) < 0  # out of frame
    plan = _plan(outline, (u, v))
    assert not plan.along_camera_x
    assert outline_margin_px(_project(corners, _camera(plan.view2)), K) >= MARGIN


def test_a_central_object_keeps_the_papers_move():
    outline = _project(_top_corners((320, 240)), _camera(HOME))
    plan = _plan(outline, (320, 240))
    assert plan.recentre is None and plan.along_camera_x and plan.baseline_mm == 40.0
    assert plan.describe().startswith("baseline 40.0 mm at +0 deg")


def test_a_shorter_baseline_is_taken_only_while_the_depth_sigma_allows_it():
    # the workspace lets the camera move only ~25 mm: the 40 mm baseline is refused
    s = _settings(**{"robot.workspace_min_mm": (425.0, -25.0, 40.0),
                     "robot.workspace_max_mm": (475.0, 25.0, 700.0)})
    outline = _project(_top_corners((320, 240)), _camera(HOME))
    loose = _plan(outline, (320, 240), settings=s, max_depth_sigma_mm=10.0)
    assert loose.baseline_mm < 40.0
    strict_sigma = loose.depth_sigma_mm * 0.9
    with pytest.raises(ViewPlanError, match="depth sigma"):
        _plan(outline, (320, 240), settings=s, max_depth_sigma_mm=strict_sigma)


def test_no_plan_within_the_workspace_is_refused_with_the_reason():
    # the flange may not leave a 10 mm box around home: no re-centring, no baseline
    s = _settings(**{"robot.workspace_min_mm": (445.0, -5.0, 40.0),
                     "robot.workspace_max_mm": (455.0, 5.0, 700.0)})
    u, v = BORDERS["left"]
    outline = _project(_top_corners((u, v)), _camera(HOME))
    with pytest.raises(ViewPlanError) as err:
        _plan(outline, (u, v), settings=s)
    text = str(err.value)
    assert "no pair of views keeps the object inside the image" in text
    assert "left border" in text and "refused by the workspace" in text
    assert "outside the workspace" in text


@pytest.mark.parametrize("bad", [np.full((4, 2), np.nan), np.zeros((1, 2))])
def test_a_malformed_outline_is_a_plan_error(bad):
    with pytest.raises(PlanError, match="outline"):
        _plan(bad, (320, 240))
