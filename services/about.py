"""What Help → About and ``gripsight --version`` say: versions and configured devices.

Qt-free apart from asking QtCore its version (imported only when asked).
"""

from __future__ import annotations

import platform
from importlib import metadata

__all__ = ["gripsight_version", "versions", "device_lines"]


def gripsight_version() -> str:
    """The installed distribution's version ("unknown" when run from a bare checkout)."""
    try:
        return metadata.version("gripsight")
    except metadata.PackageNotFoundError:
        return "unknown (not installed)"


def versions() -> dict[str, str]:
    """Gripsight and the libraries it runs on, in the order About shows them."""
    import cv2
    import numpy
    import PySide6
    from PySide6 import QtCore

    out = {"Gripsight": gripsight_version(), "Python": platform.python_version(),
           "Qt": QtCore.qVersion(), "PySide6": PySide6.__version__,
           "OpenCV": cv2.__version__, "numpy": numpy.__version__}
    try:
        out["pyqtgraph"] = metadata.version("pyqtgraph")
    except metadata.PackageNotFoundError:
        pass
    return out


def device_lines(settings, *, camera: str, robot: tuple[str, int] | None,
                 gripper: str | None, simulated: bool) -> list[str]:
    """One line per device: its kind, where it is reached, and whether the simulated
    cell stands in for it (what the settings leave unset)."""
    sim = " (simulated cell)"
    where = f"{robot[0]}:{robot[1]}" if robot else "not configured"
    return [
        f"camera: {camera}" + (sim if simulated and settings.camera.source == "sim" else ""),
        f"robot: {settings.robot.kind}, {where}"
        + (sim if simulated and robot and not settings.robot.port else ""),
        f"gripper: {settings.gripper.kind}, {gripper or 'not configured'}"
        + (sim if simulated and gripper and not settings.gripper.port else ""),
    ]
