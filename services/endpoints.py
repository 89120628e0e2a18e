"""Where a cell's three devices are: what the settings name, the rest from the simulator.

Pure (no Qt): the console (:mod:`app.composition`) and ``gripsight serve`` both resolve
their devices here.
"""

from __future__ import annotations

from dataclasses import dataclass

from services.settings import Settings

__all__ = ["Endpoints", "resolve_endpoints", "needs_sim"]


@dataclass(frozen=True)
class Endpoints:
    """Where the console's three devices are."""

    camera: str           # a source spec: index, URL, file or folder
    robot: tuple[str, int] | None
    gripper: str | None   # serial device name


def resolve_endpoints(settings: Settings, sim=None) -> Endpoints:
    """Settings name the hardware; what they leave to the simulator, ``sim`` provides."""
    cam = settings.camera.source
    if cam == "sim":
        if sim is None:
            raise ValueError("camera source is 'sim' but no simulated cell is running")
        cam = sim.camera_url
    robot: tuple[str, int] | None
    if settings.robot.port:
        robot = (settings.robot.host, settings.robot.port)
    elif sim is not None:
        robot = tuple(sim.robot_address)
    else:
        robot = None
    gripper = settings.gripper.port or (sim.gripper_port if sim is not None else None)
    return Endpoints(cam, robot, gripper)


def needs_sim(settings: Settings) -> bool:
    """True when any device is left to the simulated cell."""
    return (settings.camera.source == "sim" or not settings.robot.port
            or not settings.gripper.port)
