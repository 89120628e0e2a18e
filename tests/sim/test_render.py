"""The renderer: shapes, geometry against project_point, distortion, noise, odd poses."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from services.geometry import Pose, pose_to_matrix
from services.sim.render import Renderer, RenderError, project_point
from services.sim.world import (
    DEFAULT_MOUNT,
    SceneObject,
    World,
    default_intrinsics,
    home_camera_pose,
)

INTR = default_intrinsics()


def _marker_object(x: float, y: float, height: float = 12.0) -> SceneObject:
    """A white 30 x 30 mm block with a black 6 mm disc printed at the centre of its top."""
    tex = np.full((240, 240, 3), 240, np.uint8)
    # the texture's centre is at pixel coordinate 119.5 (pixel centres are integers)
    cv2.circle(tex, (119 * 16 + 8, 119 * 16 + 8), 24 * 16, (20, 20, 20), -1, cv2.LINE_AA, shift=4)
    return SceneObject("marker", "white", 30.0, 30.0, height, x, y, 0.0, 20.0, texture=tex)


def _point_on_plane_for_pixel(t_base_cam: np.ndarray, u: float, v: float, z: float) -> np.ndarray:
    """The point at height z that the (distorted) pixel (u, v) sees."""
    n = cv2.undistortPoints(np.array([[[u, v]]], np.float64), INTR.matrix, INTR.dist_coeffs,
                            None, None, None,
                            (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12))
    d = t_base_cam[:3, :3] @ np.array([n[0, 0, 0], n[0, 0, 1], 1.0])
    s = (z - t_base_cam[2, 3]) / d[2]
    return t_base_cam[:3, 3] + s * d


def _dark_centroid(img: np.ndarray) -> tuple[float, float]:
    mask = (cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) < 100).astype(np.uint8)
    m = cv2.moments(mask, binaryImage=True)
    assert m["m00"] > 20, "marker not visible"
    return m["m10"] / m["m00"], m["m01"] / m["m00"]


def test_render_shape_dtype_and_noise():
    w = World.random(7)
    r = Renderer(INTR, noise_sigma=2.0, rng=1)
    a = r.render(w, home_camera_pose())
    b = r.render(w, home_camera_pose())
    assert a.shape == (480, 640, 3) and a.dtype == np.uint8
    diff = a.astype(float) - b.astype(float)
    assert 1.5 < diff.std() / np.sqrt(2) < 2.5  # two independent draws of sigma 2
    clean = Renderer(INTR, noise_sigma=0.0).render(w, home_camera_pose())
    assert np.abs(a.astype(float) - clean).mean() < 3.0


def test_same_seed_same_frames():
    w = World.random(7)
    a = Renderer(INTR, rng=5).render(w, home_camera_pose())
    b = Renderer(INTR, rng=5).render(w, home_camera_pose())
    assert np.array_equal(a, b)


@pytest.mark.parametrize("pixel", [(320, 240), (70, 60), (580, 60), (70, 420), (575, 425)])
@pytest.mark.parametrize("tilt", [(180.0, 0.0, 0.0), (170.0, 8.0, 35.0)])
def test_projected_centre_matches_project_point(pixel, tilt):
    t_base_cam = pose_to_matrix(Pose(450.0, 0.0, 400.0, *tilt)) @ DEFAULT_MOUNT
    p = _point_on_plane_for_pixel(t_base_cam, *pixel, z=12.0)
    w = World([_marker_object(p[0], p[1])])
    img = Renderer(INTR, noise_sigma=0.0).render(w, t_base_cam)
    want = project_point(INTR, t_base_cam, (p[0], p[1], 12.0))
    assert np.allclose(want, pixel, atol=1e-3)
    got = _dark_centroid(img)
    # the brief asks for 1.5 px; the renderer measures < 0.06 px, so a half-texel slip shows
    assert np.hypot(got[0] - want[0], got[1] - want[1]) < 0.3, (got, want)


def test_distortion_is_applied():
    """Near a corner the distorted position differs from the pinhole one by several px."""
    t = home_camera_pose()
    p = _point_on_plane_for_pixel(t, 60, 50, z=12.0)
    pc = np.linalg.inv(t) @ np.r_[p, 1.0]
    pinhole = (INTR.fx * pc[0] / pc[2] + INTR.cx, INTR.fy * pc[1] / pc[2] + INTR.cy)
    assert np.hypot(pinhole[0] - 60, pinhole[1] - 50) > 4.0
    img = Renderer(INTR, noise_sigma=0.0).render(World([_marker_object(p[0], p[1])]), t)
    got = _dark_centroid(img)
    assert np.hypot(got[0] - 60, got[1] - 50) < 0.3


def test_chessboard_corners_match_the_truth():
    w = World.random(7)
    w.show_chessboard(True)
    t = home_camera_pose()
    img = Renderer(INTR, noise_sigma=2.0, rng=3).render(w, t)
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    ok, corners = cv2.findChessboardCorners(grey, (9, 6))
    assert ok
    corners = cv2.cornerSubPix(grey, corners, (5, 5), (-1, -1),
                               (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 40, 1e-3))
    truth = np.array([project_point(INTR, t, p) for p in w.chessboard.corners_base()])
    found = corners.reshape(-1, 2)
    # the detector may start from any outer corner: match each found corner to the nearest truth
    d = np.linalg.norm(found[:, None] - truth[None], axis=2)
    assert len(set(d.argmin(1))) == 54
    err = d.min(1)
    assert err.mean() < 0.2 and err.max() < 0.5, (err.mean(), err.max())  # measured 0.10 / 0.21


def test_odd_poses_do_not_crash():
    w = World.random(7)
    r = Renderer(INTR, noise_sigma=0.0)
    poses = [
        Pose(450, 0, 60, 90, 0, 0),        # looking along the table: horizon in view
        Pose(450, 0, -50, 0, 0, 0),         # under the table looking down
        Pose(450, 0, 400, 0, 0, 0),         # looking up at the sky
        Pose(2000, 0, 5, 90, 0, 90),        # far outside the table, grazing
    ]
    for pose in poses:
        img = r.render(w, pose_to_matrix(pose))
        assert img.shape == (480, 640, 3) and img.dtype == np.uint8
    # a camera inside an object, and a held object straddling the near plane
    o = w.objects[0]
    img = r.render(w, pose_to_matrix(Pose(o.x, o.y, 5.0, 180, 0, 0)))
    assert img.shape == (480, 640, 3)
    up = r.render(w, pose_to_matrix(Pose(450, 0, 400, 0, 0, 0)))
    assert np.ptp(up.reshape(-1, 3), axis=0).max() < 10  # only the empty background


def test_static_view_is_cached_and_movement_is_not():
    w = World.random(7)
    r = Renderer(INTR, noise_sigma=0.0)
    a = r.render_clean(w, home_camera_pose())
    assert r.render_clean(w, home_camera_pose()) is a
    moved = home_camera_pose()
    moved[0, 3] += 10.0
    b = r.render_clean(w, moved)
    assert b is not a and np.abs(a.astype(int) - b).mean() > 1.0
    w.place("yellow_clip", 450.0, 0.0, 0.0)
    assert r.render_clean(w, moved) is not b


def test_bad_input_is_refused_with_what_arrived():
    r = Renderer(INTR)
    with pytest.raises(RenderError, match=r"\(3, 3\)"):
        r.render(World.random(7), np.eye(3))
    bad = np.eye(4)
    bad[0, 3] = np.nan
    with pytest.raises(RenderError, match="finite"):
        r.render(World.random(7), bad)
    with pytest.raises(RenderError, match="behind"):
        project_point(INTR, home_camera_pose(), (450.0, 0.0, 1000.0))
    with pytest.raises(RenderError, match="noise_sigma"):
        Renderer(INTR, noise_sigma=-1.0)
