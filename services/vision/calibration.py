"""Camera (intrinsics) and eye-in-hand (hand-eye) calibration from chessboard views.

* Camera: inner corners per view (``cv2.findChessboardCorners`` + ``cv2.cornerSubPix``),
  then ``cv2.calibrateCamera`` (Zhang's method) for the camera matrix and the
  ``(k1, k2, p1, p2, k3)`` distortion, with the RMS reprojection error.
* Hand-eye, camera on the flange: at each robot pose the board's pose in the camera
  (``T_cam_board``, ``cv2.solvePnP``) and the flange pose (``T_base_flange``, from the
  robot) give ``AX = XB``, solved by ``cv2.calibrateHandEye`` and then refined by
  minimising the corners' reprojection error over ``T_flange_cam`` and the board's
  fixed pose ``T_base_board`` together. The residual the operator reads is how much
  the board, seen through each view, seems to move in the base frame (it does not).

Both results save to and load from OpenCV FileStorage YAML, the format OpenCV's and
ROS's tools read (``camera_matrix``, ``distortion_coefficients``, ``image_width``,
``image_height``, ``rms``).

Board frame: origin at inner corner 0, x along a row of ``cols`` corners, y along
the ``rows`` direction, z out of the printed face (towards a camera that sees it).
Detected corners are put in that order whatever way up the board is seen, using the
colour of the first square, so boards with ``cols + rows`` odd (such as 9 x 6) give
a consistent ``T_cam_board`` for hand-eye calibration.

References
----------
.. [1] Z. Zhang, "A flexible new technique for camera calibration", IEEE TPAMI 22(11), 2000.
.. [2] F. C. Park, B. J. Martin, "Robot sensor calibration: solving AX = XB on the
   Euclidean group", IEEE Trans. Robotics and Automation 10(5), 1994.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from services.geometry import CameraIntrinsics, invert

__all__ = [
    "CalibrationError", "BoardSpec", "CornerResult", "CameraCalibration",
    "HandEyeCalibration", "detect_corners", "calibrate_camera", "board_pose",
    "calibrate_hand_eye", "board_pose_spread", "CalibrationSession", "HandEyeSession",
    "save_camera_calibration", "load_camera_calibration", "save_hand_eye", "load_hand_eye",
]

_SUBPIX = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
_HAND_EYE_METHODS = {"park": cv2.CALIB_HAND_EYE_PARK, "tsai": cv2.CALIB_HAND_EYE_TSAI,
                     "horaud": cv2.CALIB_HAND_EYE_HORAUD,
                     "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
                     "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS}


class CalibrationError(ValueError):
    """A calibration that cannot be computed or a file that cannot be read; says why."""


@dataclass(frozen=True)
class BoardSpec:
    """A chessboard target: ``cols x rows`` inner corners, squares of ``square_mm``.

    ``first_square_dark`` says whether the square between inner corners 0, 1, cols and
    cols + 1 (the same colour as the outer corner square at the origin) is the dark one.
    """

    cols: int = 9
    rows: int = 6
    square_mm: float = 25.0
    first_square_dark: bool = True

    def __post_init__(self) -> None:
        for name in ("cols", "rows"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 3:
                raise ValueError(f"BoardSpec.{name} must be an integer >= 3, got {v!r}")
        if not (isinstance(self.square_mm, (int, float)) and math.isfinite(self.square_mm)
                and self.square_mm > 0):
            raise ValueError(f"BoardSpec.square_mm must be positive, got {self.square_mm!r}")

    @property
    def pattern_size(self) -> tuple[int, int]:
        return (int(self.cols), int(self.rows))

    @property
    def n_corners(self) -> int:
        return int(self.cols * self.rows)

    @property
    def orientable(self) -> bool:
        """Whether the colours tell a 180-degree turn of the board (``cols + rows`` odd)."""
        return (self.cols + self.rows) % 2 == 1

    def object_points(self) -> np.ndarray:
        """(cols * rows, 3) float32 inner corners in the board frame, row-major, mm."""
        j, i = np.mgrid[0:self.rows, 0:self.cols]
        return np.c_[i.ravel(), j.ravel(), np.zeros(i.size)].astype(np.float32) * \
            np.float32(self.square_mm)


@dataclass(frozen=True, eq=False)
class CornerResult:
    """Corner detection in one view.

    Attributes
    ----------
    found : bool
    corners : (cols * rows, 2) float32 or None
        Sub-pixel inner corners in the board's order (see the module notes).
    image_size : (int, int)
        (width, height) of the view.
    oriented : bool
        True when the first-square colour fixed the corner order.
    message : str
        Why nothing was found, or a short summary.
    """

    found: bool
    corners: np.ndarray | None
    image_size: tuple[int, int]
    oriented: bool = False
    message: str = ""


def _grey(image: np.ndarray) -> np.ndarray:
    if not isinstance(image, np.ndarray):
        raise ValueError(f"image must be a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8 or image.ndim not in (2, 3) or \
            (image.ndim == 3 and image.shape[2] not in (1, 3)):
        raise ValueError(f"image must be (H, W) or (H, W, 3) uint8, got {image.shape} "
                         f"{image.dtype}")
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return image.reshape(image.shape[:2])


def _orient(grid: np.ndarray, grey: np.ndarray, board: BoardSpec) -> tuple[np.ndarray, bool]:
    """Reorder a (rows, cols, 2) corner grid into the board frame's order."""
    def cross(g: np.ndarray) -> float:
        ex, ey = g[0, 1] - g[0, 0], g[1, 0] - g[0, 0]
        return float(ex[0] * ey[1] - ex[1] * ey[0])

    # Seen from the front with z towards the camera, x then y turn counter-clockwise
    # on screen (image y points down): a negative 2-D cross product.
    cands = [g for g in (grid, grid[::-1], grid[:, ::-1], grid[::-1, ::-1]) if cross(g) < 0]

    def square_level(g: np.ndarray, i: int) -> float:
        c = g[0:2, i:i + 2].reshape(-1, 2).mean(0)
        x, y = int(round(c[0])), int(round(c[1]))
        h, w = grey.shape
        patch = grey[max(y - 1, 0):min(y + 2, h), max(x - 1, 0):min(x + 2, w)]
        return float(patch.mean()) if patch.size else float("nan")

    if board.orientable:
        for g in cands:
            first, second = square_level(g, 0), square_level(g, 1)
            if (first < second) == board.first_square_dark:
                return g, True
    return cands[0], False


def detect_corners(image: np.ndarray, board: BoardSpec, *, fast_check: bool = True
                   ) -> CornerResult:
    """Find the board's inner corners in one view, to sub-pixel accuracy.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) uint8
        Grey or BGR view.
    board : BoardSpec
    fast_check : bool
        Let OpenCV give up quickly on views without a board (live preview rates).

    Returns
    -------
    CornerResult
    """
    grey = _grey(image)
    size = (int(grey.shape[1]), int(grey.shape[0]))
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    if fast_check:
        flags |= cv2.CALIB_CB_FAST_CHECK
    found, corners = cv2.findChessboardCorners(grey, board.pattern_size, None, flags)
    if not found or corners is None or len(corners) != board.n_corners:
        return CornerResult(False, None, size, False,
                            f"no {board.cols} x {board.rows} chessboard found")
    # The refinement window must stay inside one square: a third of the smallest spacing.
    grid = corners.reshape(board.rows, board.cols, 2)
    spacing = min(np.linalg.norm(np.diff(grid, axis=0), axis=2).min(),
                  np.linalg.norm(np.diff(grid, axis=1), axis=2).min())
    win = int(np.clip(spacing / 3, 2, 11))
    corners = cv2.cornerSubPix(grey, corners, (win, win), (-1, -1), _SUBPIX)
    grid, oriented = _orient(corners.reshape(board.rows, board.cols, 2), grey, board)
    out = np.ascontiguousarray(grid.reshape(-1, 2), dtype=np.float32)
    out.setflags(write=False)
    return CornerResult(True, out, size, oriented, f"{board.n_corners} corners")


# ------------------------------------------------------------------------ camera

@dataclass(frozen=True)
class CameraCalibration:
    """Intrinsics from chessboard views.

    Attributes
    ----------
    intrinsics : CameraIntrinsics
    rms_px : float
        RMS reprojection error over all corners of all views, px.
    n_views : int
    per_view_rms_px : tuple of float
        RMS reprojection error of each view, px (empty when loaded from a file).
    """

    intrinsics: CameraIntrinsics
    rms_px: float
    n_views: int
    per_view_rms_px: tuple[float, ...] = ()


def calibrate_camera(corner_sets: Sequence[np.ndarray], board: BoardSpec,
                     image_size: tuple[int, int], *, fix_k3: bool = False) -> CameraCalibration:
    """Camera matrix and distortion from the corners of several views (Zhang [1]_).

    Parameters
    ----------
    corner_sets : sequence of (cols * rows, 2) float32
        Detected corners of each view.
    board : BoardSpec
    image_size : (width, height)
    fix_k3 : bool
        Keep k3 = 0 (advisable for narrow lenses and few views).

    Returns
    -------
    CameraCalibration

    Raises
    ------
    CalibrationError
        Fewer than 3 views, wrong corner counts, or OpenCV failing.
    """
    sets = [np.asarray(c, dtype=np.float32).reshape(-1, 1, 2) for c in corner_sets]
    if len(sets) < 3:
        raise CalibrationError(f"camera calibration needs at least 3 board views, got {len(sets)}")
    for k, c in enumerate(sets):
        if c.shape[0] != board.n_corners or not np.all(np.isfinite(c)):
            raise CalibrationError(f"view {k} has {c.shape[0]} corners (or non-finite ones); "
                                   f"the board has {board.n_corners}")
    obj = [board.object_points().reshape(-1, 1, 3)] * len(sets)
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-10)
    w, h = int(image_size[0]), int(image_size[1])
    try:
        rms, k, dist, rvecs, tvecs = cv2.calibrateCamera(obj, sets, (w, h), None, None,
                                                         flags=flags, criteria=crit)
    except cv2.error as exc:
        raise CalibrationError(f"cv2.calibrateCamera failed: {exc}") from None
    per_view = []
    for o, c, r, t in zip(obj, sets, rvecs, tvecs, strict=True):
        proj, _ = cv2.projectPoints(o, r, t, k, dist)
        per_view.append(float(np.sqrt(np.mean(np.sum((proj - c) ** 2, axis=2)))))
    intr = CameraIntrinsics.from_matrix(k, dist.ravel()[:5], width=w, height=h)
    return CameraCalibration(intr, float(rms), len(sets), tuple(per_view))


class CalibrationSession:
    """Collects chessboard views one frame at a time, then calibrates the camera.

    For the calibration wizard: :meth:`add_view` returns the corners to overlay, and
    :attr:`count` is the progress.

    Parameters
    ----------
    board : BoardSpec
    fix_k3 : bool
        Passed to :func:`calibrate_camera`.
    """

    def __init__(self, board: BoardSpec, *, fix_k3: bool = False) -> None:
        self.board = board
        self.fix_k3 = fix_k3
        self._corners: list[np.ndarray] = []
        self._size: tuple[int, int] | None = None

    @property
    def count(self) -> int:
        """Views with a board found so far."""
        return len(self._corners)

    @property
    def image_size(self) -> tuple[int, int] | None:
        return self._size

    def detect(self, image: np.ndarray) -> CornerResult:
        """Corners of one frame without keeping it (for a live preview)."""
        return detect_corners(image, self.board)

    def add_view(self, image: np.ndarray) -> CornerResult:
        """Detect the board in ``image`` and keep the view if it was found."""
        res = detect_corners(image, self.board)
        if self._size is not None and res.image_size != self._size:
            raise ValueError(f"view is {res.image_size[0]} x {res.image_size[1]}, the "
                             f"session's views are {self._size[0]} x {self._size[1]}")
        if res.found:
            self._size = res.image_size
            self._corners.append(res.corners)
        return res

    def calibrate(self) -> CameraCalibration:
        if self._size is None:
            raise CalibrationError("no view with a chessboard yet")
        return calibrate_camera(self._corners, self.board, self._size, fix_k3=self.fix_k3)


# ----------------------------------------------------------------------- hand-eye

def _rt(r: np.ndarray, t: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = r
    out[:3, 3] = np.asarray(t, dtype=float).ravel()
    return out


def _exp(v: np.ndarray) -> np.ndarray:
    """(4, 4) transform of a 6-vector (rotation vector, translation)."""
    return _rt(cv2.Rodrigues(np.asarray(v[:3], dtype=float))[0], v[3:6])


def _angle_deg(r: np.ndarray) -> float:
    return math.degrees(math.acos(float(np.clip((np.trace(r) - 1) / 2, -1.0, 1.0))))


def board_pose(corners: np.ndarray, board: BoardSpec, intrinsics: CameraIntrinsics
               ) -> tuple[np.ndarray, float]:
    """``T_cam_board`` of one view by ``cv2.solvePnP``, and its reprojection RMS (px).

    Parameters
    ----------
    corners : (cols * rows, 2) float32
        Corners in the board's order.
    board : BoardSpec
    intrinsics : CameraIntrinsics

    Returns
    -------
    T_cam_board : (4, 4) float64
    rms_px : float
    """
    img = np.asarray(corners, dtype=np.float64).reshape(-1, 1, 2)
    obj = board.object_points().astype(np.float64).reshape(-1, 1, 3)
    k, d = intrinsics.matrix, intrinsics.dist_coeffs
    ok, rvec, tvec = cv2.solvePnP(obj, img, k, d, flags=cv2.SOLVEPNP_IPPE)
    if ok:
        ok, rvec, tvec = cv2.solvePnP(obj, img, k, d, rvec, tvec, True, cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise CalibrationError("cv2.solvePnP found no board pose")
    proj, _ = cv2.projectPoints(obj, rvec, tvec, k, d)
    rms = float(np.sqrt(np.mean(np.sum((proj - img) ** 2, axis=2))))
    return _rt(cv2.Rodrigues(rvec)[0], tvec), rms


def board_pose_spread(flange_poses: Sequence[np.ndarray], board_poses: Sequence[np.ndarray],
                      T_flange_cam: np.ndarray) -> tuple[np.ndarray, float, float, float, float]:
    """How far the board seems to move in the base frame across the views.

    Returns
    -------
    T_base_board : (4, 4) float64
        The mean board pose (chordal mean of the rotations).
    translation_rms_mm, translation_max_mm : float
        RMS and largest distance of each view's board origin from the mean.
    rotation_rms_deg, rotation_max_deg : float
        RMS and largest angle of each view's board rotation from the mean.
    """
    ts = [np.asarray(f) @ T_flange_cam @ np.asarray(b)
          for f, b in zip(flange_poses, board_poses, strict=True)]
    p = np.array([t[:3, 3] for t in ts])
    u, _, vt = np.linalg.svd(sum(t[:3, :3] for t in ts))
    r_mean = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    dist = np.linalg.norm(p - p.mean(0), axis=1)
    ang = np.array([_angle_deg(r_mean.T @ t[:3, :3]) for t in ts])
    return (_rt(r_mean, p.mean(0)), float(np.sqrt(np.mean(dist ** 2))), float(dist.max()),
            float(np.sqrt(np.mean(ang ** 2))), float(ang.max()))


@dataclass(frozen=True, eq=False)
class HandEyeCalibration:
    """The camera's pose on the flange, ``T_flange_cam``, and how well it fits.

    Attributes
    ----------
    T_flange_cam : (4, 4) float64
        Maps camera coordinates to flange coordinates (``T_base_cam = T_base_flange @
        T_flange_cam``).
    n_views : int
    translation_spread_mm, rotation_spread_deg : float
        RMS scatter of the board's apparent pose in the base frame over the views
        (zero for a perfect calibration); ``*_max_*`` the worst view.
    reprojection_rms_px : float
        Corner reprojection RMS through the whole chain (nan when not refined).
    method : str
    T_base_board : (4, 4) float64
        The board's pose in the base frame implied by the calibration.
    """

    T_flange_cam: np.ndarray
    n_views: int
    translation_spread_mm: float
    translation_max_mm: float
    rotation_spread_deg: float
    rotation_max_deg: float
    reprojection_rms_px: float
    method: str
    T_base_board: np.ndarray

    def __post_init__(self) -> None:
        for name in ("T_flange_cam", "T_base_board"):
            a = np.array(getattr(self, name), dtype=float)
            a.setflags(write=False)
            object.__setattr__(self, name, a)


def _check_motion(flange_poses: Sequence[np.ndarray]) -> None:
    axes, angles = [], []
    f0 = flange_poses[0]
    for f in flange_poses[1:]:
        rel = invert(f0) @ f
        rvec = cv2.Rodrigues(rel[:3, :3])[0].ravel()
        angles.append(math.degrees(np.linalg.norm(rvec)))
        if angles[-1] > 2.0:
            axes.append(rvec / np.linalg.norm(rvec))
    if not axes:
        raise CalibrationError(f"the robot poses differ by at most {max(angles):.2f} deg in "
                               "rotation; hand-eye calibration needs turns of several degrees")
    s = np.linalg.svd(np.array(axes), compute_uv=False)
    if len(s) < 2 or s[1] < 0.1 * s[0]:
        raise CalibrationError("all robot turns are about (nearly) one axis; turn the flange "
                               "about at least two different axes")


def calibrate_hand_eye(flange_poses: Sequence[np.ndarray], board_poses: Sequence[np.ndarray],
                       *, method: str = "park", refine_with: tuple | None = None
                       ) -> HandEyeCalibration:
    """Eye-in-hand calibration ``AX = XB`` from paired flange and board poses.

    Parameters
    ----------
    flange_poses : sequence of (4, 4) float64
        ``T_base_flange`` reported by the robot at each view.
    board_poses : sequence of (4, 4) float64
        ``T_cam_board`` of the same views (:func:`board_pose`).
    method : {"park", "tsai", "horaud", "andreff", "daniilidis"}
        The closed-form solver of ``cv2.calibrateHandEye``.
    refine_with : (corner_sets, BoardSpec, CameraIntrinsics), optional
        When given, ``T_flange_cam`` and ``T_base_board`` are refined together by
        Levenberg-Marquardt on the corners' reprojection error.

    Returns
    -------
    HandEyeCalibration

    Raises
    ------
    CalibrationError
        Fewer than 3 views, mismatched lists, or too little rotation between poses.
    """
    if method not in _HAND_EYE_METHODS:
        raise ValueError(f"method must be one of {sorted(_HAND_EYE_METHODS)}, got {method!r}")
    fs = [np.asarray(f, dtype=float) for f in flange_poses]
    bs = [np.asarray(b, dtype=float) for b in board_poses]
    if len(fs) != len(bs):
        raise CalibrationError(f"{len(fs)} flange poses but {len(bs)} board poses")
    if len(fs) < 3:
        raise CalibrationError(f"hand-eye calibration needs at least 3 views, got {len(fs)}")
    for k, t in enumerate(fs + bs):
        if t.shape != (4, 4) or not np.all(np.isfinite(t)):
            raise CalibrationError(f"pose {k} is not a finite (4, 4) transform: {t.shape}")
    _check_motion(fs)
    r_x, t_x = cv2.calibrateHandEye([f[:3, :3] for f in fs], [f[:3, 3] for f in fs],
                                    [b[:3, :3] for b in bs], [b[:3, 3] for b in bs],
                                    method=_HAND_EYE_METHODS[method])
    x = _rt(r_x, t_x)
    rms = float("nan")
    if refine_with is not None:
        x, rms = _refine(fs, x, bs, *refine_with)
        method = f"{method}+reprojection"
    t_bb, t_rms, t_max, r_rms, r_max = board_pose_spread(fs, bs, x)
    return HandEyeCalibration(x, len(fs), t_rms, t_max, r_rms, r_max, rms, method, t_bb)


def _refine(fs, x0, bs, corner_sets, board: BoardSpec, intr: CameraIntrinsics,
            iterations: int = 30):
    """Levenberg-Marquardt over (T_flange_cam, T_base_board) on corner reprojection."""
    obj = board.object_points().astype(np.float64).reshape(-1, 1, 3)
    img = np.concatenate([np.asarray(c, dtype=np.float64).reshape(-1, 2) for c in corner_sets])
    k, d = intr.matrix, intr.dist_coeffs
    inv_f = [invert(f) for f in fs]

    def residual(x, b):
        out = []
        inv_x = invert(x)
        for fi in inv_f:
            t = inv_x @ fi @ b
            rvec = cv2.Rodrigues(t[:3, :3])[0]
            out.append(cv2.projectPoints(obj, rvec, t[:3, 3], k, d)[0].reshape(-1, 2))
        return (np.concatenate(out) - img).ravel()

    x = x0
    b = board_pose_spread(fs, bs, x0)[0]
    r = residual(x, b)
    lam, eps = 1e-3, 1e-6
    for _ in range(iterations):
        jac = np.empty((r.size, 12))
        for j in range(12):
            dv = np.zeros(12)
            dv[j] = eps
            jac[:, j] = (residual(x @ _exp(dv[:6]), b @ _exp(dv[6:])) - r) / eps
        g, h = jac.T @ r, jac.T @ jac
        while True:
            step = np.linalg.solve(h + lam * np.diag(np.diag(h) + 1e-12), -g)
            xn, bn = x @ _exp(step[:6]), b @ _exp(step[6:])
            rn = residual(xn, bn)
            if rn @ rn < r @ r:
                x, b, r, lam = xn, bn, rn, lam * 0.3
                break
            lam *= 10
            if lam > 1e8:
                break
        if lam > 1e8 or np.linalg.norm(step) < 1e-10:
            break
    return x, float(np.sqrt(np.mean(np.sum(r.reshape(-1, 2) ** 2, axis=1))))


class HandEyeSession:
    """Collects (board view, flange pose) pairs, then calibrates the camera's mount.

    Parameters
    ----------
    board : BoardSpec
        Must be orientable (``cols + rows`` odd) so that every view names the same corner
        as corner 0.
    intrinsics : CameraIntrinsics
        From a camera calibration of the same camera.
    """

    def __init__(self, board: BoardSpec, intrinsics: CameraIntrinsics) -> None:
        if not board.orientable:
            raise ValueError(f"a {board.cols} x {board.rows} board looks the same turned by "
                             "180 degrees; hand-eye calibration needs cols + rows odd (e.g. 9 x 6)")
        self.board, self.intrinsics = board, intrinsics
        self._flange: list[np.ndarray] = []
        self._board: list[np.ndarray] = []
        self._corners: list[np.ndarray] = []
        self.view_rms_px: list[float] = []

    @property
    def count(self) -> int:
        return len(self._flange)

    def add_view(self, image: np.ndarray, T_base_flange: np.ndarray) -> CornerResult:
        """Detect the board and, if found, keep its pose with the robot's flange pose."""
        t = np.asarray(T_base_flange, dtype=float)
        if t.shape != (4, 4) or not np.all(np.isfinite(t)):
            raise ValueError(f"T_base_flange must be a finite (4, 4) transform, got {t.shape}")
        res = detect_corners(image, self.board)
        if res.found and res.oriented:
            t_cb, rms = board_pose(res.corners, self.board, self.intrinsics)
            self._flange.append(t.copy())
            self._board.append(t_cb)
            self._corners.append(res.corners)
            self.view_rms_px.append(rms)
        elif res.found:
            res = CornerResult(False, res.corners, res.image_size, False,
                               "board found but its orientation is ambiguous in this view")
        return res

    def calibrate(self, *, method: str = "park", refine: bool = True) -> HandEyeCalibration:
        extra = (self._corners, self.board, self.intrinsics) if refine else None
        return calibrate_hand_eye(self._flange, self._board, method=method, refine_with=extra)


# -------------------------------------------------------------------------- files

def _open(path: Path, mode: int) -> cv2.FileStorage:
    try:
        fs = cv2.FileStorage(str(path), mode)
    except (cv2.error, SystemError) as exc:  # a parse error surfaces as either
        raise CalibrationError(f"cannot read {path}: {exc}") from None
    if not fs.isOpened():
        raise CalibrationError(f"cannot open {path}")
    return fs


def _read_mat(fs: cv2.FileStorage, key: str, shape: tuple, path: Path) -> np.ndarray:
    node = fs.getNode(key)
    m = None if node.empty() else node.mat()
    if m is None or m.size != int(np.prod(shape)) or not np.all(np.isfinite(m)):
        got = "nothing" if m is None else f"shape {m.shape}"
        raise CalibrationError(f"{path}: {key} must be a finite {shape} matrix, got {got}")
    return np.asarray(m, dtype=float).reshape(shape)


def _read_real(fs: cv2.FileStorage, key: str, path: Path, default=None) -> float:
    node = fs.getNode(key)
    if node.empty():
        if default is None:
            raise CalibrationError(f"{path}: {key} is missing")
        return default
    return float(node.real())


def save_camera_calibration(path, calib: CameraCalibration) -> Path:
    """Write OpenCV FileStorage YAML (camera_matrix, distortion_coefficients, ...)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fs = _open(path, cv2.FILE_STORAGE_WRITE)
    intr = calib.intrinsics
    fs.writeComment("Gripsight camera calibration (OpenCV pinhole + k1 k2 p1 p2 k3)")
    fs.write("image_width", int(intr.width))
    fs.write("image_height", int(intr.height))
    fs.write("camera_matrix", intr.matrix)
    fs.write("distortion_coefficients", intr.dist_coeffs.reshape(1, 5))
    fs.write("rms", float(calib.rms_px))
    fs.write("n_views", int(calib.n_views))
    fs.release()
    return path


def load_camera_calibration(path) -> CameraCalibration:
    """Read a file written by :func:`save_camera_calibration` (or OpenCV's tools)."""
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"no camera calibration at {path}")
    fs = _open(path, cv2.FILE_STORAGE_READ)
    try:
        k = _read_mat(fs, "camera_matrix", (3, 3), path)
        node = fs.getNode("distortion_coefficients")
        d = np.zeros(5) if node.empty() else np.asarray(node.mat(), dtype=float).ravel()
        if d.size < 4 or not np.all(np.isfinite(d)):
            raise CalibrationError(f"{path}: distortion_coefficients must hold 4 or more "
                                   f"finite values, got {d.tolist()}")
        w = int(_read_real(fs, "image_width", path))
        h = int(_read_real(fs, "image_height", path))
        rms = _read_real(fs, "rms", path, default=float("nan"))
        n = int(_read_real(fs, "n_views", path, default=0))
    finally:
        fs.release()
    try:
        intr = CameraIntrinsics.from_matrix(k, d[:5], width=w, height=h)
    except ValueError as exc:
        raise CalibrationError(f"{path}: {exc}") from None
    return CameraCalibration(intr, rms, n)


def save_hand_eye(path, calib: HandEyeCalibration) -> Path:
    """Write OpenCV FileStorage YAML with ``T_flange_cam`` and the residuals."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fs = _open(path, cv2.FILE_STORAGE_WRITE)
    fs.writeComment("Gripsight eye-in-hand calibration: T_flange_cam maps camera to flange "
                    "coordinates, mm")
    fs.write("T_flange_cam", np.asarray(calib.T_flange_cam, dtype=float))
    fs.write("T_base_board", np.asarray(calib.T_base_board, dtype=float))
    fs.write("n_views", int(calib.n_views))
    for key in ("translation_spread_mm", "translation_max_mm", "rotation_spread_deg",
                "rotation_max_deg", "reprojection_rms_px"):
        fs.write(key, float(getattr(calib, key)))
    fs.write("method", calib.method)
    fs.release()
    return path


def load_hand_eye(path) -> HandEyeCalibration:
    """Read a file written by :func:`save_hand_eye`."""
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"no hand-eye calibration at {path}")
    fs = _open(path, cv2.FILE_STORAGE_READ)
    try:
        x = _read_mat(fs, "T_flange_cam", (4, 4), path)
        node = fs.getNode("T_base_board")
        b = np.eye(4) if node.empty() else _read_mat(fs, "T_base_board", (4, 4), path)
        vals = {k: _read_real(fs, k, path, default=float("nan")) for k in (
            "translation_spread_mm", "translation_max_mm", "rotation_spread_deg",
            "rotation_max_deg", "reprojection_rms_px")}
        n = int(_read_real(fs, "n_views", path, default=0))
        method = fs.getNode("method").string() or "unknown"
    finally:
        fs.release()
    r = x[:3, :3]
    if not np.allclose(r.T @ r, np.eye(3), atol=1e-6) or not np.allclose(x[3], (0, 0, 0, 1)):
        raise CalibrationError(f"{path}: T_flange_cam is not a rigid transform: {x.tolist()}")
    return HandEyeCalibration(x, n, vals["translation_spread_mm"], vals["translation_max_mm"],
                              vals["rotation_spread_deg"], vals["rotation_max_deg"],
                              vals["reprojection_rms_px"], method, b)
