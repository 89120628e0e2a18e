"""The pick's geometry, Qt-free: second view, grasp yaw, targets, instance choice."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from services.geometry import CameraIntrinsics, Pose, invert, pose_to_matrix, rot_x, rot_z
from services.pick.plan import (
    MIN_TIP_CLEARANCE_MM,
    PlanError,
    check_targets,
    choose_consistent,
    epipolar_segment,
    grasp_rotation,
    image_direction_on_plane,
    plan_pick,
    second_view_pose,
    short_axis_image_direction,
)
from services.robot.safety import UnsafeTarget
from services.settings import Settings

HOME = Pose(450.0, 0.0, 400.0, 180.0, 0.0, 0.0)
# a made-up camera mount (not the simulator's): 50 mm off the flange axis, turned 80 deg
MOUNT = pose_to_matrix(Pose(5.0, -50.0, 25.0, 2.0, -1.5, 80.0))
K = CameraIntrinsics(800.0, 800.0, 320.0, 240.0)
TCP = 140.0


def test_the_second_view_moves_the_camera_d_along_its_own_x_axis():
    p2 = second_view_pose(HOME, MOUNT, baseline_mm=40.0)
    t1 = pose_to_matrix(HOME) @ MOUNT
    t2 = pose_to_matrix(p2) @ MOUNT
    rel = invert(t1) @ t2
    assert np.allclose(rel[:3, :3], np.eye(3), atol=1e-9)
    assert np.allclose(rel[:3, 3], (40.0, 0.0, 0.0), atol=1e-9)
    assert HOME.distance_to(p2) == pytest.approx(40.0)


@pytest.mark.parametrize("short_deg", [0.0, 30.0, 89.0, 91.0, 120.0, -150.0, 270.0])
def test_the_grasp_turns_the_closing_axis_across_the_short_side_by_less_than_90(short_deg):
    r, turn = grasp_rotation(HOME, short_deg)
    assert -90.0 < turn <= 90.0
    fx = r[:, 0]
    assert fx[2] == pytest.approx(0.0, abs=1e-12)       # the fingers close horizontally
    ang = math.degrees(math.atan2(fx[1], fx[0]))
    diff = (ang - short_deg) % 180.0
    assert min(diff, 180.0 - diff) == pytest.approx(0.0, abs=1e-9)
    assert r[:, 2] == pytest.approx((0.0, 0.0, -1.0))   # the tool still points down


def _tip(pose: Pose) -> np.ndarray:
    return (pose_to_matrix(pose) @ np.array([0.0, 0.0, TCP, 1.0]))[:3]


def test_plan_puts_the_finger_tips_where_the_settings_say():
    plan = plan_pick((452.0, 10.0, 12.0), 30.0, home=HOME, place_mm=(450.0, 250.0, 0.0),
                     tcp_mm=TCP, approach_mm=80.0, grasp_depth_mm=8.0, lift_mm=100.0)
    assert plan.object_height_mm == pytest.approx(12.0)
    assert _tip(plan.approach) == pytest.approx((452.0, 10.0, 92.0))
    assert _tip(plan.grasp) == pytest.approx((452.0, 10.0, 4.0))
    assert _tip(plan.lift) == pytest.approx((452.0, 10.0, 112.0))
    assert _tip(plan.above_place) == pytest.approx((450.0, 250.0, 112.0))
    # the object's bottom 1 mm above the place surface when let go: tips 12 - 8 + 1 up
    assert _tip(plan.place) == pytest.approx((450.0, 250.0, 5.0))
    assert _tip(plan.retreat) == pytest.approx((450.0, 250.0, 92.0))
    assert plan.home == HOME
    assert [n for n, _ in plan.targets()] == ["approach", "descend", "lift", "transfer",
                                             "place", "retreat", "home"]
    # every pose of the object phase keeps the same grasp orientation
    r = pose_to_matrix(plan.grasp)[:3, :3]
    for _n, p in plan.targets()[:-1]:
        assert np.allclose(pose_to_matrix(p)[:3, :3], r, atol=1e-9)


def test_a_grasp_deeper_than_the_object_stops_above_the_table():
    plan = plan_pick((450.0, 0.0, 3.0), 0.0, home=HOME, place_mm=(450.0, 250.0, 0.0),
                     tcp_mm=TCP, approach_mm=80.0, grasp_depth_mm=8.0, lift_mm=100.0)
    assert _tip(plan.grasp)[2] == pytest.approx(MIN_TIP_CLEARANCE_MM)


@pytest.mark.parametrize("top, place, match", [
    ((450.0, 0.0, -2.0), (450.0, 250.0, 0.0), "not above the table"),
    ((450.0, float("nan"), 12.0), (450.0, 250.0, 0.0), "object position"),
    ((450.0, 0.0, 12.0), (450.0, 250.0), "place position"),
])
def test_impossible_plans_are_refused_with_a_reason(top, place, match):
    with pytest.raises(PlanError, match=match):
        plan_pick(top, 0.0, home=HOME, place_mm=place, tcp_mm=TCP, approach_mm=80.0,
                  grasp_depth_mm=8.0, lift_mm=100.0)


def test_a_target_outside_the_workspace_is_refused_naming_the_step_target_and_limits():
    robot = Settings().robot
    ok = ("approach", Pose(450.0, 0.0, 232.0, 180.0, 0.0, 0.0))
    bad = ("place", Pose(2000.0, 0.0, 232.0, 180.0, 0.0, 0.0))
    check_targets([ok], 150.0, robot)
    with pytest.raises(UnsafeTarget) as err:
        check_targets([ok, bad], 150.0, robot)
    msg = str(err.value)
    assert msg.startswith("place: target outside the workspace: x=2000.0 y=0.0 z=232.0 mm")
    assert "limits x [150, 750] y [-400, 400] z [40, 700] mm" in msg
    with pytest.raises(UnsafeTarget, match="not finite"):
        check_targets([("descend", (450.0, 0.0, float("inf"), 180.0, 0.0, 0.0))], 150.0, robot)
    with pytest.raises(UnsafeTarget, match="above the cap"):
        check_targets([ok], 5000.0, robot)


def _down_camera(x, y, z):
    """Camera at (x, y, z) looking straight down: camera x = base x, camera y = -base y."""
    t = np.eye(4)
    t[:3, :3] = rot_x(180.0)
    t[:3, 3] = (x, y, z)
    return t


def test_image_directions_are_carried_onto_the_table_plane():
    t = _down_camera(450.0, 0.0, 400.0)
    assert image_direction_on_plane((320, 240), (1, 0), intrinsics=K, T_base_cam=t,
                                    plane_z=12.0) == pytest.approx(0.0, abs=1e-6)
    assert image_direction_on_plane((100, 400), (0, 1), intrinsics=K, T_base_cam=t,
                                    plane_z=12.0) == pytest.approx(-90.0, abs=1e-6)
    turned = t.copy()
    turned[:3, :3] = rot_z(30.0) @ t[:3, :3]
    assert image_direction_on_plane((320, 240), (1, 0), intrinsics=K, T_base_cam=turned,
                                    plane_z=0.0) == pytest.approx(30.0, abs=1e-6)


def _project(t_base_cam, p):
    pc = invert(t_base_cam) @ np.r_[p, 1.0]
    return np.array([K.fx * pc[0] / pc[2] + K.cx, K.fy * pc[1] / pc[2] + K.cy])


def test_view_2s_instance_is_the_one_on_view_1s_epipolar_segment():
    t1 = _down_camera(450.0, 0.0, 400.0)
    t2 = _down_camera(450.0, -40.0, 400.0)
    obj, other = np.array([470.0, 20.0, 12.0]), np.array([430.0, -30.0, 6.0])
    seg = epipolar_segment(_project(t1, obj), intrinsics=K, T_base_cam1=t1, T_base_cam2=t2,
                           z_range_mm=(-10.0, 250.0))
    good = SimpleNamespace(centre=_project(t2, obj))
    wrong = SimpleNamespace(centre=_project(t2, other))
    chosen, dist = choose_consistent([wrong, good], seg)
    assert chosen is good and dist < 1e-6
    with pytest.raises(PlanError, match="consistent with view 1"):
        choose_consistent([wrong], seg)
    with pytest.raises(PlanError, match="no accepted instance"):
        choose_consistent([], seg)


def _detection(angle_deg):
    a = math.radians(angle_deg)
    h = np.eye(3)
    h[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
    h[:2, 2] = (300.0, 200.0)
    return SimpleNamespace(model_name="m", angle_deg=angle_deg % 360.0, homography=h,
                           detail="")


def test_the_short_side_comes_from_the_crop_axis_that_is_shorter():
    d = _detection(30.0)
    tall = short_axis_image_direction(d, (64, 32, 3))   # crop x is the short side
    wide = short_axis_image_direction(d, (32, 64, 3))   # crop y is the short side
    assert math.degrees(math.atan2(tall[1], tall[0])) == pytest.approx(30.0)
    assert math.degrees(math.atan2(wide[1], wide[0])) == pytest.approx(120.0)
    with pytest.raises(PlanError, match="no angle"):
        short_axis_image_direction(SimpleNamespace(model_name="m", angle_deg=None,
                                                   homography=None, detail="rejected"),
                                   (64, 32, 3))


@pytest.mark.parametrize("axis_deg", [0.0, 25.0, 90.0, 150.0])
def test_the_short_side_from_the_silhouette_is_carried_through_the_homography(axis_deg):
    # the model's short side at axis_deg in the crop, the object turned 30 deg in the
    # image: whatever the crop's shape, the grasp side is at axis_deg + 30
    d = _detection(30.0)
    for shape in ((64, 32, 3), (32, 64, 3), (40, 40, 3)):
        v = short_axis_image_direction(d, shape, short_axis_deg=axis_deg)
        got = math.degrees(math.atan2(v[1], v[0])) % 180.0
        assert abs((got - (axis_deg + 30.0) + 90.0) % 180.0 - 90.0) < 1e-6
    with pytest.raises(PlanError, match="must be finite"):
        short_axis_image_direction(d, (64, 32, 3), short_axis_deg=float("nan"))
