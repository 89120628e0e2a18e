"""View plans for calibration on the robot: where to pose the camera over the board.

Qt-free geometry, run by :class:`services.calibration.run.ViewPlanRun` through the console's
robot link. How a plan finds the board without knowing the camera's mount: it starts
where the operator put the robot (the whole board in view), backs off along the flange
z axis (the camera looks roughly along it, as on the paper's gripper) until the board
spans half the image, and orbits about the point it then looks at. For the camera
(no intrinsics yet) the board's distance comes from how its image shrinks over a known
back-off; for the hand-eye from the board's pose. The orbit views give a first
hand-eye estimate, from which the last views aim the camera itself at the board from a
ring of directions. Poses outside the settings' workspace box are never planned.

A plan is an object with ``expected_views``, ``name`` and three methods, all run in the
compute thread: ``next_stage(views) -> list of (4, 4) poses or STAY`` (``[]``: done),
``measure(image, T_base_flange) -> (CornerResult, PlanView or None)`` and
``finish(views) -> result``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from services.geometry import CameraIntrinsics, invert
from services.vision.calibration import (
    BoardSpec,
    CalibrationError,
    CornerResult,
    HandEyeCalibration,
    board_pose,
    calibrate_hand_eye,
    detect_corners,
)

__all__ = ["STAY", "PlanView", "inside", "back_off", "orbit_views", "ring_views",
           "CameraViewsPlan", "HandEyePlan"]

STAY = None  # a plan "pose" meaning: view from where the robot is

# ------------------------------------------------------------------ plan geometry (pure)

def _shift(dx: float, dy: float, dz: float) -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = (dx, dy, dz)
    return t


def _about(axis: np.ndarray, deg: float, point: np.ndarray) -> np.ndarray:
    """(4, 4) rotation by ``deg`` about the line through ``point`` along ``axis``."""
    r = np.eye(4)
    a = np.asarray(axis, dtype=float)
    r[:3, :3] = cv2.Rodrigues(a / np.linalg.norm(a) * math.radians(deg))[0]
    p = np.asarray(point, dtype=float)
    return _shift(*p) @ r @ _shift(*(-p))


def inside(T: np.ndarray, lo, hi) -> bool:
    """Whether the flange position of ``T`` (4, 4) lies in the box ``lo``..``hi`` mm."""
    p = np.asarray(T, dtype=float)[:3, 3]
    return bool(np.all(p >= np.asarray(lo, float)) and np.all(p <= np.asarray(hi, float)))


def back_off(T_base_flange: np.ndarray, distance_mm: float, *, lo, hi) -> np.ndarray:
    """The flange moved ``distance_mm`` along its own -z (away from what it looks at),
    shortened until it stays in the workspace box (the start pose if nothing fits)."""
    for k in range(12):
        t = T_base_flange @ _shift(0.0, 0.0, -distance_mm * 0.8 ** k)
        if inside(t, lo, hi):
            return t
    return np.array(T_base_flange, dtype=float)


def orbit_views(T_base_flange: np.ndarray, pivot_mm: float, n: int, *, tilt_deg: float,
                roll_deg: float, lo, hi) -> list[np.ndarray]:
    """``n`` flange poses turned by ``tilt_deg`` about the point ``pivot_mm`` along the
    flange's z axis, about axes spread around it, each rolled by +-``roll_deg``.

    Parameters
    ----------
    T_base_flange : (4, 4) float64
        The pose to orbit from (the board straight ahead, ``pivot_mm`` away).
    pivot_mm : float
    n : int
    tilt_deg, roll_deg : float
    lo, hi : sequence of 3 float
        Workspace box of the flange position, mm; poses outside it are dropped.

    Returns
    -------
    list of (4, 4) float64
    """
    t0 = np.asarray(T_base_flange, dtype=float)
    pivot = (t0 @ np.r_[0.0, 0.0, pivot_mm, 1.0])[:3]
    out = []
    for k in range(n):
        az = 2 * math.pi * k / n
        axis = t0[:3, :3] @ np.r_[math.cos(az), math.sin(az), 0.0]
        t = _about(axis, tilt_deg, pivot) @ t0
        t = t @ _about(np.r_[0.0, 0.0, 1.0], roll_deg * (1 if k % 2 == 0 else -1), np.zeros(3))
        if inside(t, lo, hi):
            out.append(t)
    return out


def ring_views(T_base_board: np.ndarray, board: BoardSpec, n: int, *, T_flange_cam: np.ndarray,
               x_hint, distance_mm: float, start_xyz=None, tilts_deg=(18.0, 30.0),
               roll_deg: float = 25.0, lo, hi, rng: np.random.Generator | None = None
               ) -> list[np.ndarray]:
    """``n`` flange poses that aim the camera at the board's centre from a ring around it.

    The camera's x axis keeps near ``x_hint`` (the heading at the start, so the wrist
    never spins round); tilts from the board's normal alternate between ``tilts_deg``,
    rolls between +- ``roll_deg`` (turns about several axes, as hand-eye needs), the
    distance by +-10 %. The ring starts at the azimuth of ``start_xyz``. A pose outside
    the workspace is retried with less tilt, then dropped.

    Returns
    -------
    list of (4, 4) float64 ``T_base_flange``
    """
    from services.calibration.sim import look_at

    rng = np.random.default_rng(0) if rng is None else rng
    tb = np.asarray(T_base_board, dtype=float)
    centre = (tb @ np.r_[(board.cols - 1) * board.square_mm / 2,
                         (board.rows - 1) * board.square_mm / 2, 0.0, 1.0])[:3]
    normal = tb[:3, 2] / np.linalg.norm(tb[:3, 2])
    u = np.cross(normal, [1.0, 0.0, 0.0])
    if np.linalg.norm(u) < 0.1:
        u = np.cross(normal, [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    az0 = 0.0
    if start_xyz is not None:
        d = np.asarray(start_xyz, dtype=float) - centre
        az0 = math.atan2(d @ v, d @ u)
    back = invert(np.asarray(T_flange_cam, dtype=float))
    out = []
    for k in range(n):
        az = az0 + 2 * math.pi * (k + 0.5) / n + rng.uniform(-0.15, 0.15)
        dist = distance_mm * (1.0 + 0.1 * ((k % 3) - 1))
        roll = roll_deg * (1 if k % 2 == 0 else -1) * rng.uniform(0.6, 1.0)
        tilt = tilts_deg[k % len(tilts_deg)]
        for _ in range(4):
            a = math.radians(tilt)
            eye = centre + dist * (math.sin(a) * (math.cos(az) * u + math.sin(az) * v)
                                   + math.cos(a) * normal)
            t = look_at(eye, centre, roll_deg=roll, x_hint=x_hint) @ back
            if inside(t, lo, hi):
                out.append(t)
                break
            tilt *= 0.7
    return out


def _spacing_px(corners: np.ndarray, board: BoardSpec) -> float:
    g = np.asarray(corners, dtype=float).reshape(board.rows, board.cols, 2)
    return float(np.mean(np.r_[np.linalg.norm(np.diff(g, axis=0), axis=2).ravel(),
                               np.linalg.norm(np.diff(g, axis=1), axis=2).ravel()]))


def _extent(corners: np.ndarray, size: tuple[int, int]) -> float:
    """The corners' span as a fraction of the image (the larger of width and height)."""
    c = np.asarray(corners, dtype=float)
    span = c.max(0) - c.min(0)
    return float(max(span[0] / size[0], span[1] / size[1]))


# ------------------------------------------------------------------------- the plans

@dataclass(frozen=True, eq=False)
class PlanView:
    """One view of a plan: where the robot was and what the camera saw there.

    Attributes
    ----------
    T_base_flange : (4, 4) float64
        The pose the robot reported after the motion and the settle time.
    corners : (cols * rows, 2) float32
    image_size : (width, height)
    T_cam_board : (4, 4) float64 or None
        The board's pose in the camera (hand-eye plan only).
    """

    T_base_flange: np.ndarray
    corners: np.ndarray
    image_size: tuple[int, int]
    T_cam_board: np.ndarray | None = None


class CameraViewsPlan:
    """Robot views for the camera page: start, a probe back-off, orbits, then pans.

    No intrinsics are known: the board's distance comes from how much its image
    shrinks when the flange backs off ``probe_mm`` (``d0 = probe * s1 / (s0 - s1)``
    for corner spacings ``s0``, ``s1``), and a focal length good enough for aiming
    from the corner spacing at that distance (``s0 * d0 / square_mm``). The orbits keep
    the board in the middle and tilt it; four pans of the wrist (turns about the
    flange's x and y axes together) move it towards the image's corners, where the
    distortion is strongest. Methods run in the compute thread.
    """

    name = "robot views"

    def __init__(self, board: BoardSpec, *, orbits: int, lo, hi, probe_mm: float = 60.0,
                 tilt_deg: float = 14.0, roll_deg: float = 20.0, fill: float = 0.5,
                 pan_fraction: float = 0.2) -> None:
        self.board, self.orbits, self.lo, self.hi = board, int(orbits), lo, hi
        self.probe_mm, self.tilt_deg, self.roll_deg, self.fill = probe_mm, tilt_deg, roll_deg, fill
        self.pan_fraction = pan_fraction
        self.expected_views = 3 + self.orbits + 4
        self._stage = 0

    def measure(self, image: np.ndarray, T_base_flange: np.ndarray):
        res = detect_corners(image, self.board)
        view = (PlanView(T_base_flange, res.corners, res.image_size) if res.found else None)
        return res, view

    def next_stage(self, views: list[PlanView]) -> list:
        self._stage += 1
        if self._stage == 1:
            return [STAY]
        if not views:
            raise CalibrationError(f"no {self.board.cols} x {self.board.rows} board in view at "
                                   "the start pose: jog the robot until the camera sees all of "
                                   "it, then try again")
        first = views[0]
        if self._stage == 2:
            return [back_off(first.T_base_flange, self.probe_mm, lo=self.lo, hi=self.hi)]
        if self._stage == 3:
            moved = float(np.linalg.norm(views[-1].T_base_flange[:3, 3]
                                         - first.T_base_flange[:3, 3]))
            s0 = _spacing_px(first.corners, self.board)
            s1 = _spacing_px(views[-1].corners, self.board) if len(views) > 1 else s0
            if len(views) < 2 or moved < 10.0 or s0 - s1 < 0.01 * s0:
                raise CalibrationError("could not tell the board's distance: the view after "
                                       f"backing off {moved:.0f} mm is missing or not smaller")
            d0 = moved * s1 / (s0 - s1)
            target = d0 * _extent(first.corners, first.image_size) / self.fill
            lift = back_off(first.T_base_flange, target - d0, lo=self.lo, hi=self.hi)
            reached = d0 + float(np.linalg.norm(lift[:3, 3] - first.T_base_flange[:3, 3]))
            # turning by atan(shift / f) moves the image by ``shift`` px
            focal_px = s0 * d0 / self.board.square_mm
            pan = math.degrees(math.atan(self.pan_fraction * min(first.image_size) / focal_px))
            pans = [t for t in (lift @ _about(np.r_[1.0, 0.0, 0.0], a, np.zeros(3))
                                @ _about(np.r_[0.0, 1.0, 0.0], b, np.zeros(3))
                                for a, b in ((pan, pan), (-pan, pan), (-pan, -pan), (pan, -pan)))
                    if inside(t, self.lo, self.hi)]
            return [lift] + orbit_views(lift, reached, self.orbits, tilt_deg=self.tilt_deg,
                                        roll_deg=self.roll_deg, lo=self.lo, hi=self.hi) + pans
        return []

    def finish(self, views: list[PlanView]) -> int:
        return len(views)


class HandEyePlan:
    """The hand-eye view plan: start, back-off and orbits, a rough mount, then a ring.

    Methods run in the compute thread.
    """

    name = "hand-eye plan"

    def __init__(self, board: BoardSpec, intrinsics: CameraIntrinsics, *, orbits: int,
                 ring: int, lo, hi, tilt_deg: float = 12.0, roll_deg: float = 15.0,
                 fill: float = 0.5, rng: np.random.Generator | None = None) -> None:
        if not board.orientable:
            raise ValueError(f"a {board.cols} x {board.rows} board looks the same turned by "
                             "180 degrees; hand-eye calibration needs cols + rows odd (e.g. 9 x 6)")
        self.board, self.intrinsics = board, intrinsics
        self.orbits, self.ring, self.lo, self.hi = int(orbits), int(ring), lo, hi
        self.tilt_deg, self.roll_deg, self.fill = tilt_deg, roll_deg, fill
        self.rng = np.random.default_rng(0) if rng is None else rng
        self.expected_views = 2 + self.orbits + self.ring
        self.rough: HandEyeCalibration | None = None
        self._stage = 0
        self._distance = 0.0

    def measure(self, image: np.ndarray, T_base_flange: np.ndarray):
        res = detect_corners(image, self.board)
        size = (int(self.intrinsics.width), int(self.intrinsics.height))
        if res.image_size != size:
            raise CalibrationError(f"the camera delivers {res.image_size[0]} x "
                                   f"{res.image_size[1]} px but the intrinsics are for "
                                   f"{size[0]} x {size[1]} px: calibrate the camera again")
        if res.found and not res.oriented:
            return CornerResult(False, res.corners, res.image_size, False,
                                "board found but its orientation is ambiguous"), None
        if not res.found:
            return res, None
        t_cb, _rms = board_pose(res.corners, self.board, self.intrinsics)
        return res, PlanView(T_base_flange, res.corners, res.image_size, t_cb)

    def _centre_depth(self, view: PlanView) -> float:
        c = np.r_[(self.board.cols - 1) * self.board.square_mm / 2,
                  (self.board.rows - 1) * self.board.square_mm / 2, 0.0, 1.0]
        return float((view.T_cam_board @ c)[2])

    def next_stage(self, views: list[PlanView]) -> list:
        self._stage += 1
        if self._stage == 1:
            return [STAY]
        if not views:
            raise CalibrationError(f"no {self.board.cols} x {self.board.rows} board (with a "
                                   "readable orientation) in view at the start pose: jog the "
                                   "robot until the camera sees all of it, then run the plan")
        first = views[0]
        if self._stage == 2:
            d0 = self._centre_depth(first)
            target = d0 * _extent(first.corners, first.image_size) / self.fill
            lift = back_off(first.T_base_flange, target - d0, lo=self.lo, hi=self.hi)
            self._distance = d0 + float(np.linalg.norm(lift[:3, 3] - first.T_base_flange[:3, 3]))
            return [lift] + orbit_views(lift, self._distance, self.orbits,
                                        tilt_deg=self.tilt_deg, roll_deg=self.roll_deg,
                                        lo=self.lo, hi=self.hi)
        if self._stage == 3 and self.ring > 0:
            self.rough = self._calibrate(views, refine=False)
            x_hint = (first.T_base_flange @ self.rough.T_flange_cam)[:3, 0]
            return ring_views(self.rough.T_base_board, self.board, self.ring,
                              T_flange_cam=self.rough.T_flange_cam, x_hint=x_hint,
                              distance_mm=self._distance,
                              start_xyz=views[-1].T_base_flange[:3, 3], lo=self.lo,
                              hi=self.hi, rng=self.rng)
        return []

    def _calibrate(self, views: list[PlanView], *, refine: bool) -> HandEyeCalibration:
        extra = ([v.corners for v in views], self.board, self.intrinsics) if refine else None
        return calibrate_hand_eye([v.T_base_flange for v in views],
                                  [v.T_cam_board for v in views], refine_with=extra)

    def finish(self, views: list[PlanView]) -> HandEyeCalibration:
        return self._calibrate(views, refine=True)
