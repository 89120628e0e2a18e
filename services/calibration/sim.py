"""Camera and hand-eye calibration on the simulated cell (``gripsight calibrate --sim``).

The robot is posed at views of the chessboard lying on the table (the flange's z axis
aimed at the board from 480-620 mm, tilted up to 35 degrees, rolled +-35 degrees);
each view is rendered by the simulator with its lens distortion and sensor noise.
The board's corners give the intrinsics (:class:`CalibrationSession`); the same views
with the flange poses give the camera's mount on the flange (:class:`HandEyeSession`).
``gripsight calibrate --sim`` (:mod:`app.headless_calibrate`) saves the two results as
OpenCV YAML in the user data directory (or ``--out``).

Only in the simulator is the truth known: the report compares the calibration with
the simulated camera's true intrinsics and mount, clearly labelled; the calibration
itself never sees them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from services.geometry import invert, rot_z
from services.progress import Progress
from services.vision.calibration import (
    BoardSpec,
    CalibrationSession,
    CameraCalibration,
    HandEyeCalibration,
    HandEyeSession,
)

__all__ = ["SimCalibration", "look_at", "plan_board_views", "sim_calibration"]


def look_at(eye, target, *, roll_deg: float = 0.0, x_hint=(0.0, 1.0, 0.0)) -> np.ndarray:
    """(4, 4) pose at ``eye`` whose z axis points at ``target`` (base frame, mm).

    The x axis is ``x_hint`` made perpendicular to z, then turned ``roll_deg`` about z;
    a fixed hint keeps the heading steady across views, so that the differences
    between views are turns about several axes (what hand-eye calibration needs).
    """
    eye, target = np.asarray(eye, dtype=float), np.asarray(target, dtype=float)
    z = target - eye
    z /= np.linalg.norm(z)
    hint = np.asarray(x_hint, dtype=float)
    x = hint - (hint @ z) * z
    if np.linalg.norm(x) < 1e-6:
        raise ValueError(f"x_hint {tuple(hint)} is parallel to the viewing direction")
    x /= np.linalg.norm(x)
    t = np.eye(4)
    t[:3, :3] = np.c_[x, np.cross(z, x), z] @ rot_z(roll_deg)
    t[:3, 3] = eye
    return t


def plan_board_views(board_centre, n: int, *, rng: np.random.Generator,
                     T_flange_cam=None, distance_mm=(480.0, 620.0),
                     max_tilt_deg: float = 35.0, max_roll_deg: float = 35.0
                     ) -> list[np.ndarray]:
    """``n`` flange poses (4, 4) from which the board near ``board_centre`` is seen.

    Without ``T_flange_cam`` the camera's mount is not known yet and the flange's z axis
    is aimed at the board (a camera looking roughly along it sees the board, though
    off-centre); with a (first, rough) ``T_flange_cam`` the camera itself is aimed.
    """
    c = np.asarray(board_centre, dtype=float)
    back = np.eye(4) if T_flange_cam is None else invert(np.asarray(T_flange_cam, float))
    out = []
    for _ in range(n):
        dist = rng.uniform(*distance_mm)
        tilt = math.radians(rng.uniform(0.0, max_tilt_deg))
        az = rng.uniform(0.0, 2 * math.pi)
        eye = c + dist * np.array([math.sin(tilt) * math.cos(az),
                                   math.sin(tilt) * math.sin(az), math.cos(tilt)])
        aim = c + np.r_[rng.uniform(-30.0, 30.0, 2), 0.0]
        out.append(look_at(eye, aim, roll_deg=rng.uniform(-max_roll_deg, max_roll_deg)) @ back)
    return out


@dataclass(frozen=True, eq=False)
class SimCalibration:
    """A calibration run on the simulated cell, with its comparison to the truth."""

    camera: CameraCalibration
    hand_eye: HandEyeCalibration
    views_planned: int
    camera_views: int
    hand_eye_views: int
    fx_error_pct: float
    fy_error_pct: float
    principal_point_error_px: float
    mount_translation_error_mm: float
    mount_rotation_error_deg: float

    def summary(self) -> dict:
        cam, he = self.camera, self.hand_eye
        i = cam.intrinsics
        return {
            "camera": {"fx": i.fx, "fy": i.fy, "cx": i.cx, "cy": i.cy, "dist": list(i.dist),
                       "rms_px": cam.rms_px, "views": cam.n_views},
            "hand_eye": {"T_flange_cam": np.asarray(he.T_flange_cam).tolist(),
                         "views": he.n_views, "method": he.method,
                         "board_translation_spread_mm": he.translation_spread_mm,
                         "board_translation_max_mm": he.translation_max_mm,
                         "board_rotation_spread_deg": he.rotation_spread_deg,
                         "board_rotation_max_deg": he.rotation_max_deg,
                         "reprojection_rms_px": he.reprojection_rms_px},
            "views_planned": self.views_planned,
            "vs_simulator_truth": {
                "fx_error_pct": self.fx_error_pct, "fy_error_pct": self.fy_error_pct,
                "principal_point_error_px": self.principal_point_error_px,
                "mount_translation_error_mm": self.mount_translation_error_mm,
                "mount_rotation_error_deg": self.mount_rotation_error_deg},
        }


def sim_calibration(*, seed: int = 1, n_views: int = 20, board: BoardSpec | None = None,
                    noise_sigma: float = 2.0, fix_k3: bool = True,
                    progress=None) -> SimCalibration:
    """Calibrate the simulated camera and its mount from rendered chessboard views.

    Parameters
    ----------
    seed : int
        Seeds the scene, the view plan and the sensor noise.
    n_views : int
        Robot poses to try; views without a (well-oriented) board are skipped.
    board : BoardSpec, optional
        Defaults to the simulator's board.
    noise_sigma : float
        The renderer's sensor noise, grey levels.
    fix_k3 : bool
        Keep k3 = 0 in the camera model.

    Returns
    -------
    SimCalibration
    """
    from services.sim.render import Renderer
    from services.sim.world import DEFAULT_MOUNT, World, camera_pose, default_intrinsics

    world = World.random(seed)
    world.show_chessboard(True)
    cb = world.chessboard
    board = board or BoardSpec(cb.inner_cols, cb.inner_rows, cb.square_mm)
    truth = default_intrinsics()
    renderer = Renderer(truth, noise_sigma=noise_sigma, rng=np.random.default_rng(seed))
    rng = np.random.default_rng(seed + 1000)

    progress = progress or Progress(None, enabled=False)  # over the views rendered

    def shoot(flanges):
        # The simulator's physics: the camera sits where its true mount puts it.
        out = []
        for f in flanges:
            progress.start_item()
            out.append((renderer.render(world, camera_pose(f)), f))
            progress.finish_item(ok=True)
        return out

    # Pass 1 aims the flange (the mount is unknown) and gives a rough mount; pass 2
    # aims the camera with it so that the board fills the views; both passes are used.
    first = n_views // 2
    views = shoot(plan_board_views((cb.x, cb.y, 0.0), first, rng=rng))
    progress.step("calibrating (pass 1)")
    camera, hand_eye = _calibrate(views, board, fix_k3)
    views += shoot(plan_board_views((cb.x, cb.y, 0.0), n_views - first, rng=rng,
                                    T_flange_cam=hand_eye.T_flange_cam))
    progress.step("calibrating (pass 2)")
    camera, hand_eye, n_cam, n_he = _calibrate(views, board, fix_k3, counts=True)

    i = camera.intrinsics
    d = invert(DEFAULT_MOUNT) @ hand_eye.T_flange_cam
    rot_err = math.degrees(math.acos(float(np.clip((np.trace(d[:3, :3]) - 1) / 2, -1, 1))))
    return SimCalibration(
        camera, hand_eye, n_views, n_cam, n_he,
        100.0 * (i.fx / truth.fx - 1), 100.0 * (i.fy / truth.fy - 1),
        float(math.hypot(i.cx - truth.cx, i.cy - truth.cy)),
        float(np.linalg.norm(d[:3, 3])), rot_err)


def _calibrate(views, board: BoardSpec, fix_k3: bool, *, counts: bool = False):
    cam_session = CalibrationSession(board, fix_k3=fix_k3)
    for img, _ in views:
        cam_session.add_view(img)
    camera = cam_session.calibrate()
    he_session = HandEyeSession(board, camera.intrinsics)
    for img, f in views:
        he_session.add_view(img, f)
    hand_eye = he_session.calibrate()
    if counts:
        return camera, hand_eye, cam_session.count, he_session.count
    return camera, hand_eye
