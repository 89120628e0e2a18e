"""The calibration a pick uses: intrinsics and hand-eye from the calibration YAMLs.

The files are ``services.paths.intrinsics_path`` / ``hand_eye_path`` (the settings'
``calibration.intrinsics_file`` / ``hand_eye_file``, else the user data directory). The
pick never looks at a simulator's true camera; when the files are missing on the
simulated cell, ``app`` runs the headless calibration once and saves them
(:func:`app.pick_wiring.ensure_calibration`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from services import paths
from services.geometry import CameraIntrinsics
from services.vision.calibration import (
    CalibrationError,
    load_camera_calibration,
    load_hand_eye,
)

__all__ = ["CellCalibration", "CalibrationMissing", "calibration_files",
           "load_cell_calibration"]


class CalibrationMissing(CalibrationError):
    """No calibration file where the settings say; ``missing`` lists the paths."""

    def __init__(self, missing: list[Path]) -> None:
        super().__init__("no calibration: missing " + ", ".join(str(p) for p in missing)
                         + " (run 'gripsight calibrate --sim' or the console's calibration)")
        self.missing = missing


@dataclass(frozen=True, eq=False)
class CellCalibration:
    """Calibrated camera intrinsics and camera mount on the flange.

    Attributes
    ----------
    intrinsics : CameraIntrinsics
    T_flange_cam : (4, 4) float64, read-only
    description : str
        Which files, and their figures of merit (for the log and the run log).
    """

    intrinsics: CameraIntrinsics
    T_flange_cam: np.ndarray
    description: str

    def __post_init__(self) -> None:
        t = np.array(self.T_flange_cam, dtype=float)
        if t.shape != (4, 4) or not np.all(np.isfinite(t)):
            raise CalibrationError(f"T_flange_cam must be a finite (4, 4) transform, got "
                                   f"shape {t.shape}")
        t.setflags(write=False)
        object.__setattr__(self, "T_flange_cam", t)


def calibration_files(calibration_settings) -> tuple[Path, Path]:
    """(intrinsics YAML, hand-eye YAML) named by ``settings.calibration``."""
    c = calibration_settings
    return paths.intrinsics_path(c.intrinsics_file), paths.hand_eye_path(c.hand_eye_file)


def load_cell_calibration(calibration_settings) -> CellCalibration:
    """Load both calibration files.

    Raises
    ------
    CalibrationMissing
        If either file does not exist.
    CalibrationError
        If one cannot be read; the message names the file.
    """
    cam_path, he_path = calibration_files(calibration_settings)
    missing = [p for p in (cam_path, he_path) if not p.is_file()]
    if missing:
        raise CalibrationMissing(missing)
    cam = load_camera_calibration(cam_path)
    he = load_hand_eye(he_path)
    t = np.asarray(he.T_flange_cam)
    desc = (f"intrinsics {cam_path} (fx {cam.intrinsics.fx:.1f}, fy {cam.intrinsics.fy:.1f} px, "
            f"RMS {cam.rms_px:.3f} px); hand-eye {he_path} (camera at "
            f"({t[0, 3]:.1f}, {t[1, 3]:.1f}, {t[2, 3]:.1f}) mm on the flange, "
            f"{he.method}, reprojection {he.reprojection_rms_px:.3f} px)")
    return CellCalibration(cam.intrinsics, t, desc)
