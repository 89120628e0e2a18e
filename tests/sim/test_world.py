"""The simulated world: deterministic scenes, everything in view, textures, held objects."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from services.geometry import Pose, pose_to_matrix
from services.sim import textures
from services.sim.render import Renderer, project_point
from services.sim.world import (
    DEFAULT_MOUNT,
    HOME_POSE,
    VIEW_MARGIN_PX,
    World,
    WorldError,
    default_intrinsics,
    home_camera_pose,
)


def _layout(w: World):
    return [(o.name, o.x, o.y, o.yaw_deg) for o in w.objects]


def test_random_is_deterministic_in_seed():
    assert _layout(World.random(3)) == _layout(World.random(3))
    assert _layout(World.random(3)) != _layout(World.random(4))


def test_scene_holds_the_papers_pair_and_three_distractors():
    w = World.random(11)
    names = [o.name for o in w.objects]
    assert names[:2] == ["yellow_clip", "white_clip"]
    assert len(names) == 5 and len(set(names)) == 5
    y, wh = w.get("yellow_clip"), w.get("white_clip")
    assert (y.width_mm, y.length_mm, y.height_mm) == (wh.width_mm, wh.length_mm, wh.height_mm)
    assert y.colour == "yellow" and wh.colour == "white"


@pytest.mark.parametrize("seed", range(0, 40, 3))
def test_objects_lie_in_the_home_view_and_apart(seed):
    w = World.random(seed)
    intr = default_intrinsics()
    t_cam = home_camera_pose()
    m = VIEW_MARGIN_PX - 4  # distortion moves points a few px towards the centre, never out
    for o in w.objects:
        corners = o.box_corners() @ o.table_matrix()[:3, :3].T + o.table_matrix()[:3, 3]
        for p in corners:
            u, v = project_point(intr, t_cam, p)
            assert m <= u <= intr.width - 1 - m and m <= v <= intr.height - 1 - m, (o.name, u, v)
    for i, a in enumerate(w.objects):
        for b in w.objects[i + 1:]:
            # the closest pair of footprint points: sample the edges densely
            pa = _edge_points(a.footprint())
            pb = _edge_points(b.footprint())
            d = np.min(np.linalg.norm(pa[:, None] - pb[None], axis=2))
            assert d >= 10.0 - 0.2, (a.name, b.name, d)


def _edge_points(quad: np.ndarray, n: int = 60) -> np.ndarray:
    s = np.linspace(0, 1, n, endpoint=False)[:, None]
    return np.vstack([quad[k] + s * (quad[(k + 1) % 4] - quad[k]) for k in range(4)])


def test_clip_prints_share_their_grey_structure():
    w = World.random(1)
    ty = w.get("yellow_clip").texture.astype(float).mean(2)
    tw = w.get("white_clip").texture.astype(float).mean(2)
    assert ty.shape == tw.shape == (512, 256)
    assert np.corrcoef(ty.ravel(), tw.ravel())[0, 1] > 0.999
    assert np.abs(w.get("yellow_clip").texture.mean((0, 1)) - w.get("white_clip").texture.mean((0, 1))).max() > 30
    # and the print is the product's: the same in every scene
    assert np.array_equal(World.random(2).get("yellow_clip").texture, w.get("yellow_clip").texture)


def test_tint_validates_and_keeps_input():
    g = textures.print_pattern(5, 64, 64)
    out = textures.tint(g, (0, 255, 255))
    assert out.dtype == np.uint8 and out.shape == (64, 64, 3) and not out[..., 0].any()
    with pytest.raises(ValueError, match="bgr"):
        textures.tint(g, (0, 300, 0))
    with pytest.raises(ValueError, match="uint8"):
        textures.tint(g.astype(float), (1, 2, 3))


def test_object_tops_are_keypoint_rich_and_the_table_is_not():
    w = World.random(7)
    img = Renderer(default_intrinsics(), rng=0).render(w, home_camera_pose())
    kp = cv2.SIFT_create().detect(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), None)
    pts = np.array([k.pt for k in kp], np.float32)
    inside_any = np.zeros(len(pts), bool)
    for o in w.objects:
        top = o.box_corners()[4:] @ o.table_matrix()[:3, :3].T + o.table_matrix()[:3, 3]
        poly = np.array([project_point(default_intrinsics(), home_camera_pose(), p) for p in top],
                        np.float32)
        inside = np.array([cv2.pointPolygonTest(poly, tuple(map(float, p)), False) >= 0 for p in pts])
        inside_any |= inside
        assert inside.sum() >= 80, (o.name, int(inside.sum()))
    # the table (everything else) is far poorer per pixel than any print
    assert (~inside_any).sum() < 0.1 * len(pts)


def test_chessboard_truth_and_modes():
    w = World.random(7)
    assert w.visible_objects() and w.mode == "objects"
    w.show_chessboard(True)
    assert w.mode == "calibration" and w.visible_objects() == []
    cb = w.chessboard
    pts = cb.corners_base()
    assert pts.shape == (54, 3) and np.allclose(pts[:, 2], 0)
    assert np.allclose(np.linalg.norm(pts[1] - pts[0]), 25.0)
    assert np.allclose(np.linalg.norm(pts[9] - pts[0]), 25.0)
    t = cb.T_base_board()
    assert np.allclose(t[:3, 3], pts[0])
    with pytest.raises(WorldError, match="mode"):
        w.set_mode("party")


def test_held_object_moves_with_the_flange_and_drops_straight_down():
    w = World.random(7)
    o = w.get("yellow_clip")
    w.set_flange(pose_to_matrix(Pose(o.x, o.y, 146.0, 180.0, 0.0, -o.yaw_deg)))
    w.grasp("yellow_clip")
    before = w.object_matrix(o).copy()
    w.set_flange(pose_to_matrix(Pose(o.x + 40, o.y - 10, 300.0, 180.0, 0.0, -o.yaw_deg + 25)))
    after = w.object_matrix(o)
    assert np.allclose(after[:3, 3] - before[:3, 3], (40, -10, 154), atol=1e-9)
    w.release("yellow_clip")
    assert (o.held, o.z) == (False, 0.0)
    assert np.isclose(o.x, after[0, 3]) and np.isclose(o.y, after[1, 3])
    # the flange turned by +25 deg about its (downward) z: the object turned -25 deg about base z
    before_yaw = np.degrees(np.arctan2(before[1, 0], before[0, 0]))
    assert abs((o.yaw_deg - (before_yaw - 25.0) + 180.0) % 360.0 - 180.0) < 1e-6


def test_world_refuses_bad_requests_with_what_arrived():
    w = World.random(7)
    with pytest.raises(WorldError, match="'ghost'"):
        w.get("ghost")
    with pytest.raises(WorldError, match="finite"):
        w.place("yellow_clip", float("nan"), 0.0)
    with pytest.raises(WorldError, match="n_distractors"):
        World.random(1, n_distractors=9)
    with pytest.raises(WorldError, match="seed"):
        World.random("7")


def test_mount_and_home_constants():
    assert np.allclose(DEFAULT_MOUNT, pose_to_matrix(Pose(0.0, -55.0, 30.0, 1.5, -1.0, 90.0)))
    assert HOME_POSE.as_tuple() == (450.0, 0.0, 400.0, 180.0, 0.0, 0.0)
    cam = home_camera_pose()
    assert cam[2, 2] < -0.99  # looking down at the table


def test_camera_pose_for_a_flange_pose():
    from services.sim.world import camera_pose

    p = Pose(400.0, 30.0, 350.0, 175.0, 5.0, 20.0)
    assert np.allclose(camera_pose(p), pose_to_matrix(p) @ DEFAULT_MOUNT)
    assert np.allclose(camera_pose(pose_to_matrix(p)), camera_pose(p))
    with pytest.raises(ValueError, match="shape"):
        camera_pose(np.eye(3))
