"""One device link per kind, behind one interface: which link class a setting names.

    settings.robot.kind   --make_robot_link-->   RobotLinkLike   ("line", "ur")
    settings.gripper.kind --make_gripper_link--> GripperLinkLike ("sentence", "robotiq-2f")

Every kind's link offers the same signals and commands (:class:`RobotLinkLike`,
:class:`GripperLinkLike`), so the jog panel, the calibration plans and the pick sequence
never ask which kind they drive. Every robot link is reached with
``connect_to(host, port)`` (for a UR controller, ``port`` is the RTDE port; the other
ports come from its settings), every gripper link with ``open_port(device)``.

Only ``app`` calls these (nothing else constructs a device). A kind's module is imported
when that kind is asked for, so a console on the line protocol never loads the others.
"""

from __future__ import annotations

import importlib

from PySide6 import QtCore

from services.gripper.link import GripperLinkLike
from services.robot.link import RobotLinkLike
from services.settings import GRIPPER_KINDS, ROBOT_KINDS, GripperSettings, RobotSettings

__all__ = ["LinkKindError", "make_robot_link", "make_gripper_link", "ROBOT_LINKS",
           "GRIPPER_LINKS"]

# kind -> (module, class). Each class takes (settings, *, poll_..._hz=, parent=).
ROBOT_LINKS: dict[str, tuple[str, str]] = {
    "line": ("services.robot.link", "RobotLink"),
    "ur": ("services.robot.ur.link", "URRobotLink"),
}
GRIPPER_LINKS: dict[str, tuple[str, str]] = {
    "sentence": ("services.gripper.link", "GripperLink"),
    "robotiq-2f": ("services.gripper.robotiq.link", "RobotiqGripperLink"),
}
assert set(ROBOT_LINKS) == set(ROBOT_KINDS) and set(GRIPPER_LINKS) == set(GRIPPER_KINDS)


class LinkKindError(ValueError):
    """A device kind that names no link this build has; the message names the kind."""


def _link_class(table: dict[str, tuple[str, str]], setting: str, kind: str):
    try:
        module, name = table[kind]
    except KeyError:
        raise LinkKindError(f"{setting} {kind!r} is not one of "
                            f"{', '.join(repr(k) for k in table)}") from None
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise LinkKindError(f"{setting} {kind!r}: its link ({module}.{name}) cannot be "
                            f"loaded: {exc}") from exc


def make_robot_link(settings: RobotSettings, *, poll_pose_hz: float | None = 5.0,
                    parent: QtCore.QObject | None = None) -> RobotLinkLike:
    """The robot link of ``settings.kind``; raises :class:`LinkKindError` for no such kind."""
    cls = _link_class(ROBOT_LINKS, "robot.kind", settings.kind)
    return cls(settings, poll_pose_hz=poll_pose_hz, parent=parent)


def make_gripper_link(settings: GripperSettings, *, poll_status_hz: float | None = 10.0,
                      parent: QtCore.QObject | None = None) -> GripperLinkLike:
    """The gripper link of ``settings.kind``; raises :class:`LinkKindError` for no such kind."""
    cls = _link_class(GRIPPER_LINKS, "gripper.kind", settings.kind)
    return cls(settings, poll_status_hz=poll_status_hz, parent=parent)
