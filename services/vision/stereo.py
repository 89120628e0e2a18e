"""Three-dimensional position of an object from two views of one eye-in-hand camera.

Two methods, both returning the object's centre in camera 1's frame and, given the
camera pose, in the robot base frame:

* :func:`binocular_position` -- the paper's binocular model, eqs. (2)-(4), in its
  general signed form (the camera moves ``D`` along its own x axis, no rotation).
  :func:`paper_binocular_position` evaluates the equations exactly as printed, for
  comparison; ``docs/stereo.md`` shows where the two agree.
* :func:`triangulate` -- the general method: undistort both centres with the
  calibrated intrinsics and intersect the two viewing rays from the camera poses the
  robot actually reached, ``T_base_cam = T_base_flange @ T_flange_cam``. A move that
  is not exactly ``D`` or carries a small rotation does not bias it.

Degenerate input (no second view, non-finite values, zero or tiny disparity, a point
behind the camera) raises :class:`DegenerateGeometry` and reports no position.

References
----------
.. [1] "An intelligent robot gripper with an eye-in-hand camera" (the seed paper,
   ``/work/shared/seed/paper-eye-in-hand-gripper.md``), section III.C, eqs. (2)-(4).
.. [2] R. Hartley, A. Zisserman, *Multiple View Geometry*, 2nd ed., sec. 12.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum

import cv2
import numpy as np

from services.geometry import CameraIntrinsics, invert, translation

__all__ = [
    "DegenerateReason",
    "DegenerateGeometry",
    "StereoPosition",
    "binocular_position",
    "paper_binocular_position",
    "locate_binocular",
    "triangulate",
    "undistort_centres",
    "camera_pose",
    "baseline_move",
]

#: Default 1-sigma error of a detected object centre, px (the issue's +-0.5 px).
DEFAULT_PIXEL_SIGMA = 0.5
#: Disparities below this (px) are too small to give a depth.
DEFAULT_MIN_DISPARITY_PX = 1.0


class DegenerateReason(StrEnum):
    """Why two views give no position."""

    MISSING_VIEW = "missing_view"      # the object was not found in one of the views
    NON_FINITE = "non_finite"          # NaN or inf in a centre, focal length or pose
    ZERO_BASELINE = "zero_baseline"    # the camera did not move
    ZERO_DISPARITY = "zero_disparity"  # the rays (nearly) coincide: no depth
    BEHIND_CAMERA = "behind_camera"    # the rays meet behind a camera


class DegenerateGeometry(ValueError):
    """Two views from which no position can be computed.

    Attributes
    ----------
    reason : DegenerateReason
        The machine-readable cause; ``str(error)`` says what arrived.
    """

    def __init__(self, reason: DegenerateReason, message: str) -> None:
        super().__init__(f"{reason.value}: {message}")
        self.reason = reason


@dataclass(frozen=True)
class StereoPosition:
    """An object's position from two views.

    Attributes
    ----------
    method : str
        ``"binocular"`` (eqs. (2)-(4), nominal move) or ``"triangulation"``.
    camera_mm : tuple of 3 float
        (X, Y, Z) in camera 1's frame (OpenCV: x right, y down, z forward), mm.
    base_mm : tuple of 3 float or None
        The same point in the robot base frame, mm; None when no camera pose was given.
    sigma_camera_mm, sigma_base_mm : tuple of 3 float (or None)
        1-sigma per axis, mm: an isotropic, independent error of ``pixel_sigma`` px on
        each of the four centre coordinates propagated to first order through the
        whole computation (undistortion included) by its Jacobian.
    disparity_px : float
        Binocular: ``x_i1 - x_i2`` (ideal pixel coordinates). Triangulation: the shift
        along the baseline after removing camera 2's rotation, positive in front (nan
        when view 2's ray points backwards in camera 1's orientation).
    ray_gap_mm : float
        Shortest distance between the two viewing rays (0 for the binocular model,
        whose rays meet by construction). Large gaps mean inconsistent input, e.g. the
        two centres are not the same physical point or the poses are wrong.
    baseline_mm : float
        Length of the camera move between the views, mm.
    pixel_sigma : float
        The centre error (px) behind the sigmas.
    """

    method: str
    camera_mm: tuple[float, float, float]
    base_mm: tuple[float, float, float] | None
    sigma_camera_mm: tuple[float, float, float]
    sigma_base_mm: tuple[float, float, float] | None
    disparity_px: float
    ray_gap_mm: float
    baseline_mm: float
    pixel_sigma: float

    @property
    def depth_mm(self) -> float:
        """Z in camera 1's frame, mm."""
        return self.camera_mm[2]


# ----------------------------------------------------------------------------- checks

def _point2(p, name: str) -> np.ndarray:
    if p is None:
        raise DegenerateGeometry(DegenerateReason.MISSING_VIEW,
                                 f"{name} is None: the object was not found in that view")
    try:
        a = np.asarray(p, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be two numbers (x, y) in px, got {p!r}") from None
    if a.shape != (2,):
        raise ValueError(f"{name} must be two numbers (x, y) in px, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise DegenerateGeometry(DegenerateReason.NON_FINITE, f"{name} = {tuple(a)}")
    return a


def _focal(focal_px) -> tuple[float, float]:
    try:
        f = np.asarray(focal_px, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"focal_px must be a number or (fx, fy), got {focal_px!r}") from None
    if f.shape == (1,):
        f = np.array([f[0], f[0]])
    if f.shape != (2,):
        raise ValueError(f"focal_px must be a number or (fx, fy), got {focal_px!r}")
    if not np.all(np.isfinite(f)):
        raise DegenerateGeometry(DegenerateReason.NON_FINITE, f"focal_px = {focal_px!r}")
    if np.any(f <= 0):
        raise ValueError(f"focal_px must be positive, got {focal_px!r}")
    return float(f[0]), float(f[1])


def _baseline(baseline_mm) -> float:
    try:
        d = float(baseline_mm)
    except (TypeError, ValueError):
        raise ValueError(f"baseline_mm must be a number, got {baseline_mm!r}") from None
    if not math.isfinite(d):
        raise DegenerateGeometry(DegenerateReason.NON_FINITE, f"baseline_mm = {baseline_mm!r}")
    if d == 0.0:
        raise DegenerateGeometry(DegenerateReason.ZERO_BASELINE, "baseline_mm = 0")
    return d


def _transform(t, name: str) -> np.ndarray:
    try:
        a = np.asarray(t, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (4, 4) rigid transform, got {t!r}") from None
    if a.shape != (4, 4):
        raise ValueError(f"{name} must be a (4, 4) rigid transform, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise DegenerateGeometry(DegenerateReason.NON_FINITE, f"{name} holds NaN or inf")
    r = a[:3, :3]
    if (not np.allclose(r.T @ r, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0
            or not np.allclose(a[3], (0, 0, 0, 1))):
        raise ValueError(f"{name} is not a rigid transform (rotation not orthonormal "
                         f"or last row not 0 0 0 1): {a.tolist()}")
    return a


# ------------------------------------------------------------------ the binocular model

def binocular_position(p1, p2, *, focal_px, baseline_mm,
                       min_disparity_px: float = DEFAULT_MIN_DISPARITY_PX
                       ) -> tuple[float, float, float]:
    r"""The paper's binocular model, eqs. (2)-(4), in its general signed form.

    Camera 1 is at the origin of its frame; camera 2 is the same camera translated by
    ``D`` along camera 1's x axis without rotation, so camera 2's centre is ``(D, 0, 0)``.
    Each view's centre is measured in that view's own image, from the principal point,
    x to the right and y down, in ideal (undistorted) pixels.

    Derivation. A point ``P = (X, Y, Z)`` in camera 1's frame projects to

    .. math::

        x_{i1} = f X / Z, \quad x_{i2} = f (X - D) / Z, \quad
        y_{i1} = y_{i2} = f_y Y / Z,

    so the disparity is :math:`d = x_{i1} - x_{i2} = f D / Z` whatever the sign of
    ``X``, and

    .. math::

        Z = \frac{f D}{x_{i1} - x_{i2}}, \quad X = \frac{x_{i1}}{f} Z
          = \frac{1}{2}\Big(\frac{x_{i1}}{f} + \frac{x_{i2}}{f}\Big) Z + \frac{D}{2},
        \quad Y = \frac{1}{2}\,\frac{y_{i1} + y_{i2}}{f_y}\,Z .

    Eq. (2) writes the denominator as :math:`|x_{i1}| + |x_{i2}|`, which equals
    :math:`x_{i1} - x_{i2}` only while :math:`x_{i1} \ge 0 \ge x_{i2}`, i.e. while the
    object lies between the two camera positions (:math:`0 \le X \le D`). Eq. (3)'s
    printed difference :math:`\tfrac12(x_{i1}/f - x_{i2}/f) Z` is the X of the point
    measured from the middle of the baseline when :math:`x_{i2}` is measured with the
    x axis mirrored (positive towards camera 1); with :math:`x_{i2}` in camera 2's own
    image it is ``D/2`` for every point. Eq. (4) holds as printed; both views' y are
    averaged here. See :func:`paper_binocular_position` and ``docs/stereo.md``.

    Parameters
    ----------
    p1, p2 : (2,) array_like of float
        The object's centre ``(x_i, y_i)`` in views 1 and 2, ideal px from the
        principal point. ``p2 = None`` means the object was not found in view 2.
    focal_px : float or (2,) array_like
        Focal length f in px, or ``(fx, fy)``.
    baseline_mm : float
        The signed move D of the camera along its own x axis from view 1 to view 2, mm.
    min_disparity_px : float
        Smaller disparities are rejected as degenerate.

    Returns
    -------
    (X, Y, Z) : tuple of 3 float
        The centre in camera 1's frame, mm.

    Raises
    ------
    DegenerateGeometry
        Missing view, non-finite input, zero baseline, ``|d| < min_disparity_px``, or a
        disparity whose sign puts the point behind the camera (``Z <= 0``).
    ValueError
        Malformed input (wrong shapes, non-positive focal length).

    References
    ----------
    Seed paper, sec. III.C, eqs. (2)-(4).

    Examples
    --------
    >>> binocular_position((60.0, 30.0), (-20.0, 30.0), focal_px=800, baseline_mm=40)
    (30.0, 15.0, 400.0)
    """
    a, b = _point2(p1, "p1"), _point2(p2, "p2")
    fx, fy = _focal(focal_px)
    d_mm = _baseline(baseline_mm)
    disparity = a[0] - b[0]
    if abs(disparity) < min_disparity_px:
        raise DegenerateGeometry(
            DegenerateReason.ZERO_DISPARITY,
            f"disparity x_i1 - x_i2 = {disparity:.4g} px is below {min_disparity_px} px")
    z = fx * d_mm / disparity
    if z <= 0:
        raise DegenerateGeometry(
            DegenerateReason.BEHIND_CAMERA,
            f"disparity {disparity:.4g} px with baseline {d_mm:.4g} mm gives Z = {z:.4g} mm")
    x = a[0] / fx * z
    y = 0.5 * (a[1] + b[1]) / fy * z
    return (float(x), float(y), float(z))


def paper_binocular_position(p1, p2, *, focal_px, baseline_mm, x2_axis: str = "mirrored"
                             ) -> tuple[float, float, float]:
    """Eqs. (2)-(4) exactly as printed, for comparison with :func:`binocular_position`.

    Parameters
    ----------
    p1, p2 : (2,) array_like of float
        Centres in each view's own image, ideal px from the principal point, x right,
        y down (the same input as :func:`binocular_position`).
    focal_px : float
        ``f_1 = f_2``, px.
    baseline_mm : float
        D, mm (positive: camera 2 is to camera 1's right).
    x2_axis : {"mirrored", "camera"}
        How the printed formulas read ``x_i2``: ``"mirrored"`` negates view 2's x
        (measured positive towards camera 1, the reading under which eq. (3) is the X
        from the middle of the baseline); ``"camera"`` uses it as measured.

    Returns
    -------
    (x_p, y_p, z_p) : tuple of 3 float
        The printed ``x_p`` (from the reference point of eq. (3)), ``y_p`` (eq. (4), view
        1) and ``z_p`` (eq. (2)), mm. They equal camera 1's ``(X - D/2, Y, Z)`` only for
        ``x2_axis="mirrored"`` and an object between the two camera positions.

    Raises
    ------
    DegenerateGeometry
        Missing view or non-finite input, or ``|x_i1| + |x_i2| = 0``.
    """
    if x2_axis not in ("mirrored", "camera"):
        raise ValueError(f"x2_axis must be 'mirrored' or 'camera', got {x2_axis!r}")
    a, b = _point2(p1, "p1"), _point2(p2, "p2")
    f, _ = _focal(focal_px)
    d_mm = _baseline(baseline_mm)
    x1, y1 = a
    x2 = -b[0] if x2_axis == "mirrored" else b[0]
    denom = abs(x1) / f + abs(x2) / f
    if denom == 0.0:
        raise DegenerateGeometry(DegenerateReason.ZERO_DISPARITY, "|x_i1| + |x_i2| = 0")
    z = d_mm / denom                              # eq. (2)
    x = 0.5 * (x1 / f - x2 / f) * z               # eq. (3)
    y = z / f * y1                                # eq. (4)
    return (float(x), float(y), float(z))


# ---------------------------------------------------------------------- pixel handling

def undistort_centres(centres_px, intrinsics: CameraIntrinsics) -> np.ndarray:
    """Normalised, undistorted image coordinates of detected centres.

    Parameters
    ----------
    centres_px : (N, 2) array_like of float
        Observed (distorted) pixel coordinates.
    intrinsics : CameraIntrinsics
        Calibrated camera matrix and distortion.

    Returns
    -------
    (N, 2) float64
        ``(x/z, y/z)`` of each viewing ray in the camera frame.
    """
    pts = np.asarray(centres_px, dtype=np.float64).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    out = cv2.undistortPoints(pts, intrinsics.matrix, intrinsics.dist_coeffs, criteria=crit)
    return out.reshape(-1, 2)


def _first_order_sigma(fn: Callable[[np.ndarray], np.ndarray], c: np.ndarray,
                       pixel_sigma: float, step: float = 0.05) -> np.ndarray:
    """(3, 3) covariance of ``fn(c)`` for i.i.d. ``pixel_sigma`` errors on ``c`` (4,)."""
    jac = np.empty((3, c.size))
    for k in range(c.size):
        dc = np.zeros(c.size)
        dc[k] = step
        jac[:, k] = (fn(c + dc) - fn(c - dc)) / (2 * step)
    return pixel_sigma ** 2 * jac @ jac.T


def _sig(cov: np.ndarray) -> tuple[float, float, float]:
    return tuple(float(v) for v in np.sqrt(np.clip(np.diag(cov), 0, None)))


def _to_base(t_base_cam1, p_cam, cov_cam):
    if t_base_cam1 is None:
        return None, None
    r = t_base_cam1[:3, :3]
    p = r @ p_cam + t_base_cam1[:3, 3]
    return tuple(float(v) for v in p), _sig(r @ cov_cam @ r.T)


def locate_binocular(centre1_px, centre2_px, *, intrinsics: CameraIntrinsics,
                     baseline_mm: float, T_base_cam1=None,
                     pixel_sigma: float = DEFAULT_PIXEL_SIGMA,
                     min_disparity_px: float = DEFAULT_MIN_DISPARITY_PX) -> StereoPosition:
    """The paper's method on detected centres: undistort, then eqs. (2)-(4).

    Assumes the nominal move: camera 2 = camera 1 translated ``baseline_mm`` along its
    own x axis, with no rotation.

    Parameters
    ----------
    centre1_px, centre2_px : (2,) array_like of float or None
        Detected centres, observed pixel coordinates (not from the principal point).
    intrinsics : CameraIntrinsics
        Calibrated intrinsics; both centres are undistorted with them first.
    baseline_mm : float
        The commanded move D along camera x, mm.
    T_base_cam1 : (4, 4) array_like, optional
        Camera 1's pose in the base frame (``T_base_flange1 @ T_flange_cam``), for the
        base-frame result.
    pixel_sigma : float
        Centre error propagated into the sigmas, px.
    min_disparity_px : float
        See :func:`binocular_position`.

    Returns
    -------
    StereoPosition
    """
    c1, c2 = _point2(centre1_px, "centre1_px"), _point2(centre2_px, "centre2_px")
    t1 = None if T_base_cam1 is None else _transform(T_base_cam1, "T_base_cam1")
    fx, fy = intrinsics.fx, intrinsics.fy

    def ideal(c4: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = undistort_centres(c4.reshape(2, 2), intrinsics)
        return n[0] * (fx, fy), n[1] * (fx, fy)

    i1, i2 = ideal(np.concatenate([c1, c2]))
    p = np.array(binocular_position(i1, i2, focal_px=(fx, fy), baseline_mm=baseline_mm,
                                    min_disparity_px=min_disparity_px))

    def fn(c4: np.ndarray) -> np.ndarray:
        a, b = ideal(c4)
        z = fx * baseline_mm / (a[0] - b[0])
        return np.array([a[0] / fx * z, 0.5 * (a[1] + b[1]) / fy * z, z])

    cov = _first_order_sigma(fn, np.concatenate([c1, c2]), float(pixel_sigma))
    base, sig_base = _to_base(t1, p, cov)
    return StereoPosition("binocular", tuple(float(v) for v in p), base, _sig(cov), sig_base,
                          float(i1[0] - i2[0]), 0.0, abs(float(baseline_mm)),
                          float(pixel_sigma))


# --------------------------------------------------------------- the general method

def camera_pose(T_base_flange, T_flange_cam) -> np.ndarray:
    """Camera pose in the base frame, ``T_base_cam = T_base_flange @ T_flange_cam``."""
    return _transform(T_base_flange, "T_base_flange") @ _transform(T_flange_cam, "T_flange_cam")


def baseline_move(T_base_flange1, T_flange_cam, *, baseline_mm: float) -> np.ndarray:
    """The flange pose that moves the camera ``baseline_mm`` along its own x axis.

    ``T_base_flange2 = T_base_flange1 @ T_flange_cam @ translation(D, 0, 0) @
    inv(T_flange_cam)``: the paper's move from camera position 1 to 2.

    Returns
    -------
    (4, 4) float64
    """
    d = _baseline(baseline_mm)
    tf = _transform(T_flange_cam, "T_flange_cam")
    return _transform(T_base_flange1, "T_base_flange1") @ tf @ translation(d, 0, 0) @ invert(tf)


def _midpoint(n1: np.ndarray, n2: np.ndarray, t1: np.ndarray, t2: np.ndarray):
    """Closest points of two rays from normalised coordinates; returns (mid, s, t, gap)."""
    o1, o2 = t1[:3, 3], t2[:3, 3]
    d1 = t1[:3, :3] @ np.array([n1[0], n1[1], 1.0])
    d2 = t2[:3, :3] @ np.array([n2[0], n2[1], 1.0])
    w0 = o1 - o2
    a, b, c = d1 @ d1, d1 @ d2, d2 @ d2
    d, e = d1 @ w0, d2 @ w0
    den = a * c - b * b
    s = (b * e - c * d) / den
    t = (a * e - b * d) / den
    q1, q2 = o1 + s * d1, o2 + t * d2
    return 0.5 * (q1 + q2), s, t, float(np.linalg.norm(q1 - q2))


def triangulate(centre1_px, centre2_px, *, intrinsics: CameraIntrinsics, T_base_cam1,
                T_base_cam2, pixel_sigma: float = DEFAULT_PIXEL_SIGMA,
                min_disparity_px: float = DEFAULT_MIN_DISPARITY_PX) -> StereoPosition:
    """The general method: intersect the two undistorted viewing rays.

    The camera poses are the ones the robot reached, ``T_base_cam_i = T_base_flange_i @
    T_flange_cam``. The point is the midpoint of the shortest segment between the rays
    ([2]_, sec. 12.1), and ``ray_gap_mm`` is that segment's length.

    Parameters
    ----------
    centre1_px, centre2_px : (2,) array_like of float or None
        Detected centres, observed pixel coordinates.
    intrinsics : CameraIntrinsics
        Calibrated intrinsics.
    T_base_cam1, T_base_cam2 : (4, 4) array_like
        Camera poses at the two views, base frame, mm.
    pixel_sigma : float
        Centre error propagated into the sigmas, px.
    min_disparity_px : float
        Rays whose parallax (the angle between them times f, px) is below this are
        rejected.

    Returns
    -------
    StereoPosition

    Raises
    ------
    DegenerateGeometry
        Missing view, non-finite input, no camera move, parallax below
        ``min_disparity_px``, or rays that meet behind either camera.
    """
    c1, c2 = _point2(centre1_px, "centre1_px"), _point2(centre2_px, "centre2_px")
    t1, t2 = _transform(T_base_cam1, "T_base_cam1"), _transform(T_base_cam2, "T_base_cam2")
    t_c1_c2 = invert(t1) @ t2
    b = t_c1_c2[:3, 3]                              # camera 2's centre in camera 1's frame
    length = float(np.linalg.norm(b))
    if length < 1e-6:
        raise DegenerateGeometry(DegenerateReason.ZERO_BASELINE,
                                 f"the camera moved {length:.3g} mm between the views")
    fx, fy = intrinsics.fx, intrinsics.fy
    n = undistort_centres(np.stack([c1, c2]), intrinsics)
    # Parallax: the angle between the two rays, in camera 1's pixels (f * angle).
    r1 = np.array([n[0, 0], n[0, 1], 1.0])
    r2 = t_c1_c2[:3, :3] @ np.array([n[1, 0], n[1, 1], 1.0])
    angle = math.atan2(float(np.linalg.norm(np.cross(r1, r2))), float(r1 @ r2))
    parallax_px = math.sqrt(fx * fy) * angle
    if parallax_px < min_disparity_px:
        raise DegenerateGeometry(
            DegenerateReason.ZERO_DISPARITY,
            f"parallax {parallax_px:.4g} px is below {min_disparity_px} px")
    # Disparity as the paper has it: view 2's centre turned into camera 1's
    # orientation, its shift from view 1's centre along the baseline's image direction.
    disparity = float("nan")
    if r2[2] > 0:
        shift = (n[0] - r2[:2] / r2[2]) * (fx, fy)
        b_img = b[:2] / (np.linalg.norm(b[:2]) or 1.0)
        disparity = float(shift @ b_img)
    mid, s, t, gap = _midpoint(n[0], n[1], t1, t2)
    p_cam = invert(t1)[:3, :3] @ mid + invert(t1)[:3, 3]
    p_cam2 = invert(t2)[:3, :3] @ mid + invert(t2)[:3, 3]
    if s <= 0 or t <= 0 or p_cam[2] <= 0 or p_cam2[2] <= 0:
        raise DegenerateGeometry(
            DegenerateReason.BEHIND_CAMERA,
            f"the rays meet at depth {p_cam[2]:.4g} mm (camera 1), {p_cam2[2]:.4g} mm "
            "(camera 2)")
    t1_inv = invert(t1)

    def fn(c4: np.ndarray) -> np.ndarray:
        m = undistort_centres(c4.reshape(2, 2), intrinsics)
        q = _midpoint(m[0], m[1], t1, t2)[0]
        return t1_inv[:3, :3] @ q + t1_inv[:3, 3]

    cov = _first_order_sigma(fn, np.concatenate([c1, c2]), float(pixel_sigma))
    base, sig_base = _to_base(t1, p_cam, cov)
    return StereoPosition("triangulation", tuple(float(v) for v in p_cam), base, _sig(cov),
                          sig_base, disparity, gap, length, float(pixel_sigma))

