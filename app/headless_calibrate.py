"""``gripsight calibrate --sim``: camera and hand-eye calibration on the simulated cell.

The calibration itself (chessboard views rendered by the simulator, Zhang + Park) is
:func:`services.calibration.sim.sim_calibration`; this command runs it with the
settings' board, saves the two results as OpenCV YAML in the user data directory (or
``--out``) and prints them beside the simulator's truth, clearly labelled.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from services import paths
from services.calibration.sim import sim_calibration
from services.progress import Progress
from services.settings import load_settings
from services.vision.calibration import (
    BoardSpec,
    CalibrationError,
    save_camera_calibration,
    save_hand_eye,
)

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--sim", action="store_true",
                        help="calibrate on the in-process simulated cell (required: a real "
                             "camera is calibrated in the console's wizard)")
    parser.add_argument("--out", type=Path, default=None,
                        help="folder for camera.yaml and hand_eye.yaml (default: the "
                             "configured files, else the user data directory)")
    parser.add_argument("--seed", type=int, default=1, help="scene, view plan and noise seed")
    parser.add_argument("--views", type=int, default=20, help="robot poses to try (>= 5)")
    parser.add_argument("--noise", type=float, default=2.0,
                        help="simulated sensor noise, grey levels")
    parser.add_argument("--free-k3", action="store_true", help="estimate k3 too")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args: argparse.Namespace) -> int:
    if not args.sim:
        print("gripsight calibrate: only --sim is available headless; calibrate a real "
              "camera with the console's calibration wizard")
        return 2
    if args.views < 5:
        print(f"gripsight calibrate: --views must be >= 5, got {args.views}")
        return 2
    settings, _problems = load_settings()
    c = settings.calibration
    board = BoardSpec(c.board_cols, c.board_rows, c.square_mm)
    try:
        res = sim_calibration(seed=args.seed, n_views=args.views, board=board,
                              noise_sigma=args.noise, fix_k3=not args.free_k3,
                              progress=(progress := Progress(args.views, what="view")))
        progress.close()
    except (CalibrationError, ValueError) as exc:
        progress.close()
        print(f"gripsight calibrate: {exc}")
        return 1
    if args.out is not None:
        cam_path, he_path = args.out / "camera.yaml", args.out / "hand_eye.yaml"
    else:
        cam_path = paths.intrinsics_path(c.intrinsics_file)
        he_path = paths.hand_eye_path(c.hand_eye_file)
    save_camera_calibration(cam_path, res.camera)
    save_hand_eye(he_path, res.hand_eye)
    if args.json:
        print(json.dumps({**res.summary(), "files": [str(cam_path), str(he_path)]}, indent=2))
        return 0
    i, he = res.camera.intrinsics, res.hand_eye
    t = np.asarray(he.T_flange_cam)
    print(f"camera: {res.camera_views} of {res.views_planned} views, RMS reprojection "
          f"{res.camera.rms_px:.3f} px")
    print(f"  fx {i.fx:.2f}  fy {i.fy:.2f}  cx {i.cx:.2f}  cy {i.cy:.2f} px;  dist "
          + " ".join(f"{v:+.4f}" for v in i.dist))
    print(f"hand-eye: {he.n_views} views ({he.method}), corner reprojection "
          f"{he.reprojection_rms_px:.3f} px")
    print(f"  camera in flange frame: t = ({t[0, 3]:.2f}, {t[1, 3]:.2f}, {t[2, 3]:.2f}) mm")
    print(f"  board pose consistency in the base frame: translation spread "
          f"{he.translation_spread_mm:.2f} mm RMS (max {he.translation_max_mm:.2f}), rotation "
          f"{he.rotation_spread_deg:.3f} deg RMS (max {he.rotation_max_deg:.3f})")
    print("vs the simulator's ground truth (known only in simulation):")
    print(f"  fx {res.fx_error_pct:+.3f} %  fy {res.fy_error_pct:+.3f} %  principal point "
          f"{res.principal_point_error_px:.2f} px;  mount translation "
          f"{res.mount_translation_error_mm:.2f} mm, rotation {res.mount_rotation_error_deg:.3f} deg")
    print(f"saved {cam_path}\nsaved {he_path}")
    return 0
