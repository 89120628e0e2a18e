"""Where Gripsight keeps user data: models, calibrations, the run log.

``$GRIPSIGHT_DATA_DIR`` overrides the platform's user data directory (tests use it so
that no test touches the real user's files).
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["data_dir", "library_dir", "run_log_path", "intrinsics_path", "hand_eye_path"]


def data_dir() -> Path:
    env = os.environ.get("GRIPSIGHT_DATA_DIR")
    if env:
        return Path(env)
    from platformdirs import user_data_dir

    return Path(user_data_dir("gripsight", appauthor=False))


def library_dir(configured: str = "") -> Path:
    """The model library folder: the configured one, else ``<data>/models``."""
    return Path(configured).expanduser() if configured else data_dir() / "models"


def run_log_path() -> Path:
    return data_dir() / "runs.sqlite"


def intrinsics_path(configured: str = "") -> Path:
    return Path(configured).expanduser() if configured else data_dir() / "camera.yaml"


def hand_eye_path(configured: str = "") -> Path:
    return Path(configured).expanduser() if configured else data_dir() / "hand_eye.yaml"
