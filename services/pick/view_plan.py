"""Planning the two views of a pick from what view 1 shows, Qt-free.

The paper moves the camera a fixed ``D`` along its own x axis between the two views.
That moves the image of a table object by ``f D / Z`` (about 90-130 px in the cell), so
an object that view 1 sees near the image border leaves the frame in view 2. Here the
second view is planned from view 1's detection instead:

1. The detected outline (the model crop's corners through the homography, which
   contain the object) is back-projected with the calibrated camera onto the two
   planes that bound the object's top: the table (``TABLE_Z_MM``, the plane the
   calibration board lay on) and ``max_object_height_mm`` above it. Whatever the
   object's height, its outline lies on those rays between the two planes.
2. A candidate camera move ``t`` (camera frame, in the image plane) is kept when
   every one of those points projects (with the calibrated distortion) at least
   ``margin_px`` inside the image from the moved camera, and when the flange target it
   needs passes the workspace check. A projected ray segment is a line segment and the
   image minus its margin is convex, so checking both ends checks the whole range.
3. The baseline directions tried are ``n_directions`` evenly spaced angles in the
   image plane, starting with the paper's +x; the lengths tried are ``baseline_mm``
   and then shorter ones, down to the length at which the expected depth error (the
   triangulation's first-order propagation of +-``pixel_sigma`` px,
   :func:`services.vision.stereo.triangulate`) would exceed ``max_depth_sigma_mm``.
   Of the moves kept, the longest wins; among equally long ones, those that keep
   ``COMFORT_PX`` to spare count as equal and the one nearest to +x wins, else the one
   with the widest margin.
4. When view 1 itself shows the outline closer than ``margin_px`` to the border, or
   no baseline works from view 1, a first move re-centres the camera over the object
   (the full way, or 3/4, or 1/2 of it) and the baseline is planned from there.
5. When nothing works, :class:`ViewPlanError` says why, before anything has moved.

``view2_plan = "fixed"`` keeps the paper's move (+D along camera x, no checks), for the
experiment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from services.geometry import (
    CameraIntrinsics,
    Pose,
    invert,
    matrix_to_pose,
    pose_to_matrix,
    translation,
)
from services.pick.plan import TABLE_Z_MM, PlanError
from services.robot.safety import UnsafeTarget, check_target
from services.vision.stereo import DegenerateGeometry, triangulate, undistort_centres

__all__ = ["ViewPlan", "ViewPlanError", "plan_views", "fixed_views", "outline_margin_px",
           "COMFORT_PX", "RECENTRE_FRACTIONS", "LENGTH_FRACTIONS"]

#: A margin this wide counts as comfortable: among such moves the one nearest +x wins.
COMFORT_PX = 60.0
#: How far a re-centring move goes towards putting the object on the optical axis.
RECENTRE_FRACTIONS = (1.0, 0.75, 0.5)
#: Baseline lengths tried, as fractions of ``baseline_mm`` (longest first).
LENGTH_FRACTIONS = (1.0, 0.875, 0.75, 0.625, 0.5, 0.375, 0.25)


class ViewPlanError(PlanError):
    """No pair of views keeps the object in the image within the workspace."""


@dataclass(frozen=True)
class ViewPlan:
    """Where the camera goes for the two views.

    Attributes
    ----------
    mode : {"planned", "fixed"}
    recentre : Pose or None
        Flange target of the first move that brings the object nearer the image centre
        (None: view 1 is taken where the robot stands).
    recentre_camera_mm : (3,) tuple or None
        That move in the camera frame at view 0, mm.
    view2 : Pose
        Flange target of view 2, planned from the (planned) view-1 pose.
    baseline_camera_mm : (3,) tuple
        The camera move from view 1 to view 2 in camera 1's frame, mm (z = 0).
    baseline_mm : float
        Its length.
    direction_deg : float
        Its direction in the image plane: from camera +x towards camera +y (image right
        towards image down), deg in (-180, 180].
    depth_sigma_mm : float
        Expected 1-sigma of the object's depth in camera 1's frame, from +-``pixel_sigma``
        px on both centres (nan for the fixed move, which is not checked).
    margin_px : float
        Smallest predicted distance of the outline from the image border over views 1
        and 2 and the whole height range, px (nan for the fixed move).
    """

    mode: str
    recentre: Pose | None
    recentre_camera_mm: tuple[float, float, float] | None
    view2: Pose
    baseline_camera_mm: tuple[float, float, float]
    baseline_mm: float
    direction_deg: float
    depth_sigma_mm: float
    margin_px: float

    @property
    def along_camera_x(self) -> bool:
        """True for the paper's move (+D along camera x): the binocular model applies."""
        b = self.baseline_camera_mm
        return b[0] > 0 and abs(b[1]) < 1e-9 and abs(b[2]) < 1e-9

    def describe(self) -> str:
        head = "" if self.recentre is None else (
            "re-centre the camera by (" + ", ".join(f"{v:.1f}" for v in
                                                    self.recentre_camera_mm[:2]) + ") mm, then ")
        if self.mode == "fixed":
            return head + f"the paper's fixed move: {self.baseline_mm:g} mm along camera x"
        return (head + f"baseline {self.baseline_mm:.1f} mm at {self.direction_deg:+.0f} deg "
                f"in the image plane, expected depth sigma {self.depth_sigma_mm:.2f} mm, "
                f"outline >= {self.margin_px:.0f} px inside the image in both views")

    def to_dict(self) -> dict:
        return {"mode": self.mode,
                "recentre": None if self.recentre is None else list(self.recentre.as_tuple()),
                "recentre_camera_mm": None if self.recentre_camera_mm is None
                else [round(v, 3) for v in self.recentre_camera_mm],
                "view2": list(self.view2.as_tuple()),
                "baseline_camera_mm": [round(v, 3) for v in self.baseline_camera_mm],
                "baseline_mm": round(self.baseline_mm, 3),
                "direction_deg": round(self.direction_deg, 2),
                "depth_sigma_mm": None if math.isnan(self.depth_sigma_mm)
                else round(self.depth_sigma_mm, 3),
                "margin_px": None if math.isnan(self.margin_px) else round(self.margin_px, 1)}


def _flange_for_camera_move(t_base_flange: np.ndarray, t_flange_cam: np.ndarray,
                            move_cam: np.ndarray) -> np.ndarray:
    """``T_base_flange @ X @ translation(move) @ inv(X)``: the camera moves ``move`` in its
    own frame, the orientation is kept."""
    return t_base_flange @ t_flange_cam @ translation(*move_cam) @ invert(t_flange_cam)


def _rays_between(px: np.ndarray, intrinsics: CameraIntrinsics, t_base_cam: np.ndarray,
                  z_range: tuple[float, float]) -> np.ndarray:
    """(2N, 3) base-frame points where the rays of ``px`` (N, 2) cut the two planes."""
    n = undistort_centres(px, intrinsics)
    d = np.c_[n, np.ones(len(n))] @ t_base_cam[:3, :3].T
    o = t_base_cam[:3, 3]
    if np.any(np.abs(d[:, 2]) < 1e-9):
        raise ViewPlanError("a viewing ray of the outline is parallel to the table")
    out = []
    for z in z_range:
        s = (z - o[2]) / d[:, 2]
        if np.any(s <= 0):
            raise ViewPlanError(f"the plane z = {z:.1f} mm is behind the camera")
        out.append(o + s[:, None] * d)
    return np.vstack(out)


def _project(points: np.ndarray, intrinsics: CameraIntrinsics,
             t_base_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t = invert(t_base_cam)
    pc = points @ t[:3, :3].T + t[:3, 3]
    img, _ = cv2.projectPoints(pc.reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                               intrinsics.matrix, intrinsics.dist_coeffs)
    return img.reshape(-1, 2), pc[:, 2]


def outline_margin_px(px, intrinsics: CameraIntrinsics) -> float:
    """Smallest distance of pixels ``px`` (N, 2) from the image border (negative outside)."""
    p = np.asarray(px, float).reshape(-1, 2)
    w, h = intrinsics.width - 1, intrinsics.height - 1
    return float(np.min(np.minimum.reduce([p[:, 0], w - p[:, 0], p[:, 1], h - p[:, 1]])))


def _margin(points: np.ndarray, intrinsics: CameraIntrinsics, t_base_cam: np.ndarray) -> float:
    img, z = _project(points, intrinsics, t_base_cam)
    if np.any(z <= 1.0):
        return -math.inf
    return outline_margin_px(img, intrinsics)


def _border_words(points: np.ndarray, intrinsics: CameraIntrinsics,
                  t_base_cam: np.ndarray) -> str:
    """Which borders the projected points come nearest to ("left", "top left"...)."""
    return _border_words_px(_project(points, intrinsics, t_base_cam)[0], intrinsics)


def _border_words_px(img: np.ndarray, intrinsics: CameraIntrinsics) -> str:
    w, h = intrinsics.width - 1, intrinsics.height - 1
    m = min(img[:, 0].min(), w - img[:, 0].max(), img[:, 1].min(), h - img[:, 1].max())
    words = []
    if min(img[:, 1].min(), h - img[:, 1].max()) <= m + 1e-6:
        words.append("top" if img[:, 1].min() < h - img[:, 1].max() else "bottom")
    if min(img[:, 0].min(), w - img[:, 0].max()) <= m + 1e-6:
        words.append("left" if img[:, 0].min() < w - img[:, 0].max() else "right")
    return " ".join(words)


def _depth_sigma(centre_base: np.ndarray, intrinsics: CameraIntrinsics, t1: np.ndarray,
                 t2: np.ndarray, pixel_sigma: float) -> float:
    c1, _ = _project(centre_base[None], intrinsics, t1)
    c2, _ = _project(centre_base[None], intrinsics, t2)
    try:
        tri = triangulate(c1[0], c2[0], intrinsics=intrinsics, T_base_cam1=t1, T_base_cam2=t2,
                          pixel_sigma=pixel_sigma)
    except (DegenerateGeometry, ValueError):
        return math.inf
    return float(tri.sigma_camera_mm[2])


def _reachable(t_flange: np.ndarray, robot_settings, speed_mm_s: float) -> str:
    """'' when the flange target passes the workspace check, else the refusal."""
    s = robot_settings
    try:
        check_target(matrix_to_pose(t_flange), speed_mm_s, workspace_min=s.workspace_min_mm,
                     workspace_max=s.workspace_max_mm, max_speed=s.max_speed_mm_s)
    except UnsafeTarget as exc:
        return str(exc)
    return ""


@dataclass
class _Best:
    """The closest miss, for the refusal's message."""

    margin: float = -math.inf
    text: str = ""
    refused: int = 0
    refusal: str = ""


def _direction(k: int, n: int) -> float:
    """Angles 0, +a, -a, +2a, -2a, ... (deg): the paper's +x first, then ever further."""
    step = 360.0 / n
    j = (k + 1) // 2
    a = j * step * (1 if k % 2 else -1)
    return (a if a > -180.0 else a + 360.0) + 0.0  # never -0.0


def _baseline_from(points, centre, t_flange1, x, intrinsics, *, baseline_mm, margin_px,
                   max_depth_sigma_mm, n_directions, pixel_sigma, robot_settings, speed_mm_s,
                   best: _Best):
    """The best baseline from the camera at ``t_flange1 @ x``; None when none works."""
    t1 = t_flange1 @ x
    for frac in LENGTH_FRACTIONS:
        length = baseline_mm * frac
        found = []
        sigma_checked = None
        for k in range(n_directions):
            deg = _direction(k, n_directions)
            a = math.radians(deg)
            move = np.array([length * math.cos(a), length * math.sin(a), 0.0])
            t_f2 = _flange_for_camera_move(t_flange1, x, move)
            t2 = t_f2 @ x
            m = _margin(points, intrinsics, t2)
            if m < margin_px:
                if m > best.margin:
                    best.margin = m
                    best.text = (f"a {length:.0f} mm baseline at {deg:+.0f} deg leaves it "
                                 f"{m:.0f} px from the {_border_words(points, intrinsics, t2)} "
                                 "border in view 2")
                continue
            why = _reachable(t_f2, robot_settings, speed_mm_s)
            if why:
                best.refused += 1
                best.refusal = best.refusal or f"view 2 at {deg:+.0f} deg: {why}"
                continue
            if sigma_checked is None:
                sigma_checked = _depth_sigma(centre, intrinsics, t1, t2, pixel_sigma)
                if sigma_checked > max_depth_sigma_mm:
                    best.text = best.text or (
                        f"a {length:.0f} mm baseline gives a depth sigma of "
                        f"{sigma_checked:.1f} mm > {max_depth_sigma_mm:g} mm")
                    return None  # shorter baselines are worse still
            found.append((min(m, COMFORT_PX), -abs(deg), m, deg, move, t_f2, sigma_checked))
        if found:
            found.sort(key=lambda f: (f[0], f[1]), reverse=True)
            _, _, m, deg, move, t_f2, _ = found[0]
            sigma = _depth_sigma(centre, intrinsics, t1, t_f2 @ x, pixel_sigma)
            return m, deg, move, t_f2, sigma, length
    return None


def plan_views(outline_px, centre_px, pose1: Pose, *, intrinsics: CameraIntrinsics,
               T_flange_cam: np.ndarray, baseline_mm: float, max_object_height_mm: float,
               margin_px: float, max_depth_sigma_mm: float, robot_settings,
               speed_mm_s: float, n_directions: int = 16, pixel_sigma: float = 0.5,
               allow_recentre: bool = True, table_z_mm: float = TABLE_Z_MM) -> ViewPlan:
    """Plan view 2 (and a re-centring move before view 1 where needed) from view 1.

    Parameters
    ----------
    outline_px : (N, 2) float
        The object's outline in the current image (e.g. ``Detection.corners``), observed
        pixels.
    centre_px : (2,) float
        The detected centre, observed pixels.
    pose1 : Pose
        The flange pose the robot reported for this image.
    intrinsics : CameraIntrinsics
        Calibrated (image size included).
    T_flange_cam : (4, 4) float
        Calibrated hand-eye transform.
    baseline_mm : float
        The longest baseline, mm (``pick.baseline_mm``).
    max_object_height_mm : float
        The object's top lies between the table and this far above it.
    margin_px : float
        The outline must stay this far inside the image in both views.
    max_depth_sigma_mm : float
        No baseline whose expected depth sigma is larger is chosen.
    robot_settings : RobotSettings
        Workspace and speed limits; every planned target must pass them.
    speed_mm_s : float
        The speed of the moves (checked against the cap).
    n_directions : int
        Baseline directions tried in the image plane.
    pixel_sigma : float
        Centre error, px, behind the expected depth sigma.
    allow_recentre : bool
        Whether a first re-centring move may be planned.

    Returns
    -------
    ViewPlan

    Raises
    ------
    ViewPlanError
        When no plan keeps the outline ``margin_px`` inside the image in both views
        within the workspace; the message gives the closest miss.
    PlanError
        For malformed input.
    """
    outline = np.asarray(outline_px, float).reshape(-1, 2)
    centre = np.asarray(centre_px, float).reshape(2)
    if len(outline) < 3 or not np.all(np.isfinite(outline)) or not np.all(np.isfinite(centre)):
        raise PlanError(f"the outline must be >= 3 finite pixels and the centre finite, got "
                        f"{outline.tolist()} and {centre.tolist()}")
    for name, v in (("baseline_mm", baseline_mm), ("margin_px", margin_px),
                    ("max_depth_sigma_mm", max_depth_sigma_mm),
                    ("max_object_height_mm", max_object_height_mm)):
        if not (math.isfinite(v) and v >= 0) or (name == "baseline_mm" and v == 0):
            raise PlanError(f"{name} must be a finite positive number, got {v!r}")
    x = np.asarray(T_flange_cam, float)
    t_f1 = pose_to_matrix(pose1)
    t_c1 = t_f1 @ x
    z_range = (table_z_mm, table_z_mm + max_object_height_mm)
    points = _rays_between(np.vstack([outline, centre]), intrinsics, t_c1, z_range)
    mid = _rays_between(centre[None], intrinsics, t_c1, (table_z_mm + max_object_height_mm / 2,
                                                         ) * 2)[0]
    kw = dict(baseline_mm=baseline_mm, margin_px=margin_px,
              max_depth_sigma_mm=max_depth_sigma_mm, n_directions=n_directions,
              pixel_sigma=pixel_sigma, robot_settings=robot_settings, speed_mm_s=speed_mm_s)
    best = _Best()
    m1 = outline_margin_px(outline, intrinsics)
    if m1 >= margin_px:
        got = _baseline_from(points, mid, t_f1, x, intrinsics, best=best, **kw)
        if got is not None:
            m, deg, move, t_f2, sigma, length = got
            return ViewPlan("planned", None, None, matrix_to_pose(t_f2),
                            tuple(float(v) for v in move), float(length), float(deg), sigma,
                            min(m, m1))
    view1 = (f"view 1 shows the outline {m1:.0f} px from the "
             f"{_border_words_px(outline, intrinsics)} border")
    if allow_recentre:
        c_cam = invert(t_c1) @ np.r_[mid, 1.0]
        for frac in RECENTRE_FRACTIONS:
            shift = np.array([c_cam[0] * frac, c_cam[1] * frac, 0.0])
            t_f1r = _flange_for_camera_move(t_f1, x, shift)
            why = _reachable(t_f1r, robot_settings, speed_mm_s)
            if why:
                best.refused += 1
                best.refusal = best.refusal or f"re-centring ({frac:g} of the way): {why}"
                continue
            m1r = _margin(points, intrinsics, t_f1r @ x)
            if m1r < margin_px:
                continue
            got = _baseline_from(points, mid, t_f1r, x, intrinsics, best=best, **kw)
            if got is not None:
                m, deg, move, t_f2, sigma, length = got
                return ViewPlan("planned", matrix_to_pose(t_f1r),
                                tuple(float(v) for v in shift), matrix_to_pose(t_f2),
                                tuple(float(v) for v in move), float(length), float(deg),
                                sigma, min(m, m1r))
    parts = [view1 + f" (margin {margin_px:g} px)"]
    if best.text:
        parts.append("closest: " + best.text)
    if best.refused:
        parts.append(f"{best.refused} moves refused by the workspace, e.g. {best.refusal}")
    raise ViewPlanError("no pair of views keeps the object inside the image within the "
                        "workspace: " + "; ".join(parts))


def fixed_views(pose1: Pose, *, T_flange_cam: np.ndarray, baseline_mm: float) -> ViewPlan:
    """The paper's move: +``baseline_mm`` along camera x, nothing checked (the experiment)."""
    x = np.asarray(T_flange_cam, float)
    move = np.array([float(baseline_mm), 0.0, 0.0])
    t_f2 = _flange_for_camera_move(pose_to_matrix(pose1), x, move)
    return ViewPlan("fixed", None, None, matrix_to_pose(t_f2), (float(baseline_mm), 0.0, 0.0),
                    float(baseline_mm), 0.0, math.nan, math.nan)
