"""The geometry of a pick, Qt-free: second view, instance choice, grasp yaw, the targets.

Everything here is a pure function of calibrated quantities (intrinsics, the hand-eye
``T_flange_cam``), robot poses the robot reported, and detections; nothing reads the
simulator. Frames and units are those of :mod:`services.geometry`: base frame z up,
the table top at z = 0 (:data:`TABLE_Z_MM`), millimetres and degrees.

The gripper
-----------
The finger-tip centre (the TCP) is ``tcp_mm`` along the flange's +z axis and the two
fingers close along the flange's x axis (the cell's tool definition,
``settings.gripper.tcp_mm``). A grasp therefore turns the flange about the vertical
until its x axis lies across the object's short side.

Object height
-------------
Models carry no height, so the pick takes the height from the measurement: the
detected centre is the centre of the object's printed top face, its triangulated base
z is the top, and the object stands on the table at :data:`TABLE_Z_MM` (the cell's
convention, the same plane the calibration board lies on). The finger tips close
``grasp_depth_mm`` below the top, but never lower than :data:`MIN_TIP_CLEARANCE_MM`
above the table.

The object's short side
-----------------------
A model is taught from a box drawn tight around the object's top face, so the crop's
axes are the object's axes and its shorter side is the object's short side. The
detection's angle (the image direction of the crop's x axis) gives the short side's
direction in the image when the crop is taller than wide; otherwise the crop's y
axis, taken from the same homography, does. That image direction is carried onto the
horizontal plane of the top face with the calibrated camera, which gives the short
side's direction in the base frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from services.geometry import CameraIntrinsics, Pose, invert, matrix_to_pose, pose_to_matrix, rot_z
from services.robot.safety import UnsafeTarget, check_target
from services.vision.stereo import baseline_move, undistort_centres

__all__ = [
    "TABLE_Z_MM",
    "MIN_TIP_CLEARANCE_MM",
    "PLACE_CLEARANCE_MM",
    "PlanError",
    "PickPlan",
    "second_view_pose",
    "short_axis_image_direction",
    "image_direction_on_plane",
    "grasp_rotation",
    "epipolar_segment",
    "choose_consistent",
    "plan_pick",
    "check_targets",
    "describe_refusal",
]

#: Height of the table top in the base frame, mm (the cell's convention).
TABLE_Z_MM = 0.0
#: The finger tips never go lower than this above the table, mm.
MIN_TIP_CLEARANCE_MM = 1.0
#: The object is let go this far above the place surface, mm (it drops the rest).
PLACE_CLEARANCE_MM = 1.0


class PlanError(ValueError):
    """A pick that cannot be planned (no consistent instance, bad measurement...)."""


def _check_pose_matrix(t, name: str) -> np.ndarray:
    a = np.asarray(t, dtype=float)
    if a.shape != (4, 4) or not np.all(np.isfinite(a)):
        raise PlanError(f"{name} must be a finite (4, 4) transform, got shape {a.shape}")
    return a


# --------------------------------------------------------------------- the second view

def second_view_pose(pose1: Pose, T_flange_cam: np.ndarray, *, baseline_mm: float) -> Pose:
    """The flange pose that moves the camera ``baseline_mm`` along its own x axis.

    ``T_base_flange2 = T_base_flange1 @ T_flange_cam @ translation(D, 0, 0) @
    inv(T_flange_cam)`` (the paper's move from camera position 1 to 2), with the
    *calibrated* hand-eye transform.

    Parameters
    ----------
    pose1 : Pose
        The flange pose the robot reported at view 1.
    T_flange_cam : (4, 4) float
        Calibrated hand-eye transform.
    baseline_mm : float
        D, mm.
    """
    return matrix_to_pose(baseline_move(pose_to_matrix(pose1), T_flange_cam,
                                        baseline_mm=baseline_mm))


# -------------------------------------------------------------------- the short side

def _axis_jacobian(homography: np.ndarray, point: np.ndarray, column: int) -> np.ndarray:
    h = np.asarray(homography, dtype=float)
    u = h @ np.array([point[0], point[1], 1.0])
    return (h[:2, column] * u[2] - u[:2] * h[2, column]) / (u[2] * u[2])


def short_axis_image_direction(detection, crop_shape: Sequence[int], *,
                               short_axis_deg: float | None = None) -> np.ndarray:
    """Unit (2,) image vector along the object's short side at the detected centre.

    Parameters
    ----------
    detection : services.vision.results.Detection
        An accepted detection (``angle_deg`` and ``homography`` set).
    crop_shape : (h, w[, 3])
        Shape of the model's crop.
    short_axis_deg : float, optional, keyword-only
        The object's short side in crop coordinates (``Model.short_axis_deg``, from its
        silhouette), mapped through the homography. Without it the crop's own shorter
        side is taken, which is right only for a box drawn square to the object.

    Returns
    -------
    (2,) float64
        Image direction (x right, y down); the sign is arbitrary (a side has two ends).

    Raises
    ------
    PlanError
        If the detection has no angle or homography.
    """
    if detection.angle_deg is None or detection.homography is None:
        raise PlanError(f"detection of {detection.model_name!r} has no angle "
                        f"(reason: {detection.detail})")
    h, w = int(crop_shape[0]), int(crop_shape[1])
    if short_axis_deg is not None:
        if not math.isfinite(short_axis_deg):
            raise PlanError(f"short side direction must be finite, got {short_axis_deg!r}")
        centre = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
        a = math.radians(short_axis_deg)
        d = (math.cos(a) * _axis_jacobian(detection.homography, centre, 0)
             + math.sin(a) * _axis_jacobian(detection.homography, centre, 1))
        n = float(np.linalg.norm(d))
        if not math.isfinite(n) or n == 0:
            raise PlanError(f"detection of {detection.model_name!r} has a degenerate "
                            "homography")
        return d / n
    if w <= h:  # the crop's x axis is the short side: the detection's angle
        a = math.radians(detection.angle_deg)
        return np.array([math.cos(a), math.sin(a)])
    centre = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    d = _axis_jacobian(detection.homography, centre, 1)
    n = float(np.linalg.norm(d))
    if not math.isfinite(n) or n == 0:
        raise PlanError(f"detection of {detection.model_name!r} has a degenerate homography")
    return d / n


def _ray_on_plane(px: np.ndarray, intrinsics: CameraIntrinsics, T_base_cam: np.ndarray,
                  plane_z: float) -> np.ndarray:
    n = undistort_centres(np.asarray(px, float).reshape(1, 2), intrinsics)[0]
    d = T_base_cam[:3, :3] @ np.array([n[0], n[1], 1.0])
    o = T_base_cam[:3, 3]
    if abs(d[2]) < 1e-9:
        raise PlanError("the viewing ray is parallel to the table")
    s = (plane_z - o[2]) / d[2]
    if s <= 0:
        raise PlanError(f"the plane z = {plane_z:.1f} mm is behind the camera")
    return o + s * d


def image_direction_on_plane(centre_px, direction, *, intrinsics: CameraIntrinsics,
                             T_base_cam: np.ndarray, plane_z: float,
                             step_px: float = 10.0) -> float:
    """Base-frame angle (deg, about base z from base x) of an image direction at a point.

    Both ``centre_px`` and ``centre_px + step_px * direction`` are back-projected onto
    the horizontal plane ``z = plane_z``; the angle is that of their difference.

    Parameters
    ----------
    centre_px : (2,) float
        Observed pixel (distorted), where the direction is taken.
    direction : (2,) float
        Image direction (need not be unit).
    intrinsics : CameraIntrinsics
        Calibrated.
    T_base_cam : (4, 4) float
        Camera pose in the base frame (robot pose @ calibrated hand-eye).
    plane_z : float
        Height of the plane, mm.
    """
    c = np.asarray(centre_px, float).reshape(2)
    d = np.asarray(direction, float).reshape(2)
    d = d / (np.linalg.norm(d) or 1.0)
    t = _check_pose_matrix(T_base_cam, "T_base_cam")
    p0 = _ray_on_plane(c, intrinsics, t, plane_z)
    p1 = _ray_on_plane(c + step_px * d, intrinsics, t, plane_z)
    v = p1 - p0
    return math.degrees(math.atan2(v[1], v[0]))


def _wrap_half_turn(deg: float) -> float:
    """Angle in (-90, 90]: a two-finger grasp is the same after half a turn."""
    a = math.fmod(deg, 180.0)
    if a <= -90.0:
        a += 180.0
    elif a > 90.0:
        a -= 180.0
    return a


def grasp_rotation(reference: Pose, short_axis_deg: float) -> tuple[np.ndarray, float]:
    """Flange rotation for a grasp: ``reference`` turned about base z so that the flange
    x axis (the fingers' closing axis) lies along the object's short side.

    The turn is the smallest one (within +-90 deg), since the fingers are symmetric.

    Parameters
    ----------
    reference : Pose
        A pose with the tool pointing down (the home pose).
    short_axis_deg : float
        Base-frame angle of the short side, deg.

    Returns
    -------
    R : (3, 3) float64
        The grasp rotation.
    turn_deg : float
        The turn about base z applied to ``reference``.
    """
    r0 = pose_to_matrix(reference)[:3, :3]
    fx = r0[:, 0]
    if math.hypot(fx[0], fx[1]) < 1e-6:
        raise PlanError(f"the reference pose's closing axis is vertical: {reference}")
    current = math.degrees(math.atan2(fx[1], fx[0]))
    turn = _wrap_half_turn(short_axis_deg - current)
    return rot_z(turn) @ r0, turn


# ------------------------------------------------------------------ instance choice

def epipolar_segment(centre1_px, *, intrinsics: CameraIntrinsics, T_base_cam1: np.ndarray,
                     T_base_cam2: np.ndarray, z_range_mm: tuple[float, float]) -> np.ndarray:
    """Where view 1's object can appear in view 2: a (2, 2) pixel segment.

    The viewing ray of ``centre1_px`` is cut by the planes ``z = z_range_mm[0]`` and
    ``z = z_range_mm[1]`` (base frame) and both points are projected into view 2
    (with distortion).
    """
    t1 = _check_pose_matrix(T_base_cam1, "T_base_cam1")
    t2 = _check_pose_matrix(T_base_cam2, "T_base_cam2")
    pts = np.array([_ray_on_plane(np.asarray(centre1_px, float), intrinsics, t1, z)
                    for z in z_range_mm])
    t21 = invert(t2)
    pc = pts @ t21[:3, :3].T + t21[:3, 3]
    img, _ = cv2.projectPoints(pc.reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                               intrinsics.matrix, intrinsics.dist_coeffs)
    return img.reshape(2, 2)


def _distance_to_segment(p: np.ndarray, seg: np.ndarray) -> float:
    a, b = seg
    ab = b - a
    denom = float(ab @ ab)
    s = 0.0 if denom == 0 else float(np.clip((p - a) @ ab / denom, 0.0, 1.0))
    return float(np.linalg.norm(p - (a + s * ab)))


def choose_consistent(candidates, segment: np.ndarray, *, max_distance_px: float = 20.0):
    """The view-2 detection consistent with view 1: the one closest to the epipolar
    segment, if within ``max_distance_px``.

    Parameters
    ----------
    candidates : sequence of Detection
        Accepted detections of the model in view 2.
    segment : (2, 2) float
        From :func:`epipolar_segment`.

    Returns
    -------
    (Detection, float)
        The chosen detection and its distance to the segment, px.

    Raises
    ------
    PlanError
        If none is close enough; the message gives the distances.
    """
    seg = np.asarray(segment, float)
    scored = [(_distance_to_segment(np.asarray(d.centre, float), seg), i, d)
              for i, d in enumerate(candidates) if d.centre is not None]
    if not scored:
        raise PlanError("no accepted instance in view 2")
    scored.sort(key=lambda s: (s[0], s[1]))
    dist, _, best = scored[0]
    if dist > max_distance_px:
        shown = ", ".join(f"{s[0]:.0f}" for s in scored)
        raise PlanError(f"no instance in view 2 is consistent with view 1 (distances to the "
                        f"epipolar segment {shown} px > {max_distance_px:g} px)")
    return best, dist


# ------------------------------------------------------------------------ the targets

@dataclass(frozen=True)
class PickPlan:
    """Every flange target of a pick, computed before the first of them is sent.

    Attributes
    ----------
    object_base_mm : (3,) tuple
        Centre of the object's top face, base frame.
    object_height_mm : float
        Top z minus the table.
    short_axis_deg : float
        Base-frame direction of the object's short side.
    turn_deg : float
        Turn about base z from the home orientation.
    tip_grasp_z_mm : float
        Finger-tip height at the grasp.
    approach, grasp, lift, above_place, place, retreat, home : Pose
        Flange targets in sequence order.
    place_mm : (3,) tuple
        Where the object is put down (x, y, surface z).
    """

    object_base_mm: tuple[float, float, float]
    object_height_mm: float
    short_axis_deg: float
    turn_deg: float
    tip_grasp_z_mm: float
    approach: Pose
    grasp: Pose
    lift: Pose
    above_place: Pose
    place: Pose
    retreat: Pose
    home: Pose
    place_mm: tuple[float, float, float]

    def targets(self) -> list[tuple[str, Pose]]:
        """(step name, target) in the order they are sent."""
        return [("approach", self.approach), ("descend", self.grasp), ("lift", self.lift),
                ("transfer", self.above_place), ("place", self.place),
                ("retreat", self.retreat), ("home", self.home)]

    def to_dict(self) -> dict:
        return {"object_base_mm": list(self.object_base_mm),
                "object_height_mm": self.object_height_mm,
                "short_axis_deg": self.short_axis_deg, "turn_deg": self.turn_deg,
                "tip_grasp_z_mm": self.tip_grasp_z_mm, "place_mm": list(self.place_mm),
                "targets": {n: list(p.as_tuple()) for n, p in self.targets()}}


def _flange_for_tip(tip: np.ndarray, r: np.ndarray, tcp_mm: float) -> Pose:
    t = np.eye(4)
    t[:3, :3] = r
    t[:3, 3] = np.asarray(tip, float) - r @ np.array([0.0, 0.0, tcp_mm])
    return matrix_to_pose(t)


def plan_pick(object_top_base_mm, short_axis_deg: float, *, home: Pose,
              place_mm: Sequence[float], tcp_mm: float, approach_mm: float,
              grasp_depth_mm: float, lift_mm: float,
              table_z_mm: float = TABLE_Z_MM) -> PickPlan:
    """All flange targets of a pick and place.

    Parameters
    ----------
    object_top_base_mm : (3,) float
        Triangulated centre of the object's top face, base frame, mm.
    short_axis_deg : float
        Base-frame direction of the object's short side, deg.
    home : Pose
        Home pose (tool pointing down); also the orientation the grasp turns from.
    place_mm : (3,) float
        Place position: x, y and the z of the surface the object is put on, mm.
    tcp_mm : float
        Finger-tip centre along the flange +z, mm.
    approach_mm, grasp_depth_mm, lift_mm : float
        ``settings.pick``.
    table_z_mm : float
        Height of the table the object stands on.

    Raises
    ------
    PlanError
        For non-finite input or an object top below the table.
    """
    top = np.asarray(object_top_base_mm, dtype=float).reshape(-1)
    place = np.asarray(place_mm, dtype=float).reshape(-1)
    if top.shape != (3,) or not np.all(np.isfinite(top)):
        raise PlanError(f"object position must be 3 finite numbers, got {object_top_base_mm!r}")
    if place.shape != (3,) or not np.all(np.isfinite(place)):
        raise PlanError(f"place position must be 3 finite numbers (x, y, z), got {place_mm!r}")
    if not math.isfinite(short_axis_deg):
        raise PlanError(f"short-side direction must be finite, got {short_axis_deg!r}")
    height = float(top[2] - table_z_mm)
    if height <= 0:
        raise PlanError(f"the object's top at z = {top[2]:.1f} mm is not above the table "
                        f"(z = {table_z_mm:.1f} mm): the measurement is wrong")
    r_grasp, turn = grasp_rotation(home, short_axis_deg)
    tip_z = max(top[2] - grasp_depth_mm, table_z_mm + MIN_TIP_CLEARANCE_MM)
    below_top = top[2] - tip_z          # the tips hold the object this far below its top
    tip_place_z = place[2] + height - below_top + PLACE_CLEARANCE_MM
    high = max(top[2], place[2] + height) + lift_mm
    tip = {
        "approach": (top[0], top[1], top[2] + approach_mm),
        "grasp": (top[0], top[1], tip_z),
        "lift": (top[0], top[1], high),
        "above_place": (place[0], place[1], high),
        "place": (place[0], place[1], tip_place_z),
        "retreat": (place[0], place[1], place[2] + height + approach_mm),
    }
    poses = {k: _flange_for_tip(np.array(v), r_grasp, tcp_mm) for k, v in tip.items()}
    return PickPlan((float(top[0]), float(top[1]), float(top[2])), height, float(short_axis_deg),
                    float(turn), float(tip_z), poses["approach"], poses["grasp"], poses["lift"],
                    poses["above_place"], poses["place"], poses["retreat"], home,
                    (float(place[0]), float(place[1]), float(place[2])))


def describe_refusal(exc: UnsafeTarget, pose, robot_settings) -> str:
    """The operator's message for a refused target: the target and the workspace limits."""
    lo, hi = robot_settings.workspace_min_mm, robot_settings.workspace_max_mm
    limits = " ".join(f"{n} [{a:g}, {b:g}]" for n, a, b in zip("xyz", lo, hi, strict=True))
    text = str(exc)
    try:
        vals = pose.as_tuple() if isinstance(pose, Pose) else tuple(float(v) for v in pose)
        where = " ".join(f"{n}={v:.1f}" for n, v in zip("xyz", vals[:3], strict=True))
    except (TypeError, ValueError):
        where = repr(pose)[:80]
    if "outside the workspace" in text:
        return f"target outside the workspace: {where} mm ({text}); limits {limits} mm"
    if "not a finite" in text:
        return f"target refused, not finite: {where} ({text})"
    return f"target refused: {text}"


def check_targets(targets, speed_mm_s: float, robot_settings) -> None:
    """Check every (name, Pose) target with the robot link's safety check, in order.

    Raises
    ------
    UnsafeTarget
        For the first refused target; the message names the step, the value and the
        workspace limits.
    """
    s = robot_settings
    for name, pose in targets:
        try:
            check_target(pose, speed_mm_s, workspace_min=s.workspace_min_mm,
                         workspace_max=s.workspace_max_mm, max_speed=s.max_speed_mm_s)
        except UnsafeTarget as exc:
            raise UnsafeTarget(f"{name}: {describe_refusal(exc, pose, s)}") from None
