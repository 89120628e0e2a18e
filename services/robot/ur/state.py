"""What an RTDE data package says about the arm, and how the link judges a motion by it. Pure.

The link's output recipe is :data:`REQUIRED` plus :data:`OPTIONAL` (dropped, with a log
line, when the controller answers ``NOT_FOUND``: CB3 has no ``safety_status``, the
simulator models no joints). :func:`state_from_values` turns one package into a
:class:`URState` in Gripsight's units; :func:`motion_problem` names why a motion cannot
run or has to fail.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from services.geometry import Pose, pose_to_matrix
from services.robot.ur import rtde
from services.robot.ur.script import DONE_REGISTER, STARTED_REGISTER, ur_to_pose

__all__ = ["REQUIRED", "OPTIONAL", "URState", "state_from_values", "motion_problem",
           "pose_error", "RUNNING", "PLAYING"]

RUNNING = 7          # robot_mode
PLAYING = 2          # runtime_state
_NORMAL, _REDUCED = 1, 2

REQUIRED = ("timestamp", "actual_TCP_pose", "actual_TCP_speed", "robot_mode", "safety_mode",
            "runtime_state", f"output_int_register_{STARTED_REGISTER}",
            f"output_int_register_{DONE_REGISTER}")
OPTIONAL = ("actual_q", "safety_status", "speed_scaling")


@dataclass(frozen=True)
class URState:
    """One RTDE sample in Gripsight's units.

    ``pose`` is the TCP pose (mm, deg; the flange's once the link has set the TCP),
    ``speed_mm_s`` the TCP's linear speed and ``turn_deg_s`` its angular speed;
    ``q_deg`` the joint angles when the controller offers them.
    """

    timestamp: float
    pose: Pose
    speed_mm_s: float
    turn_deg_s: float
    robot_mode: int
    safety_mode: int
    runtime_state: int
    started: int
    finished: int
    safety_status: int | None = None
    speed_scaling: float | None = None
    q_deg: tuple[float, ...] | None = None

    @property
    def robot_mode_name(self) -> str:
        return rtde.ROBOT_MODES.get(self.robot_mode, f"robot mode {self.robot_mode}")

    @property
    def safety_name(self) -> str:
        code = self.safety_status if self.safety_status is not None else self.safety_mode
        return rtde.SAFETY_MODES.get(code, f"safety mode {code}")

    @property
    def runtime_name(self) -> str:
        return rtde.RUNTIME_STATES.get(self.runtime_state, f"runtime state {self.runtime_state}")

    @property
    def playing(self) -> bool:
        return self.runtime_state == PLAYING

    def at_rest(self, *, speed_mm_s: float = 0.5, turn_deg_s: float = 0.2) -> bool:
        return self.speed_mm_s <= speed_mm_s and self.turn_deg_s <= turn_deg_s


def state_from_values(values: dict) -> URState:
    """A :class:`URState` from a decoded data package; ``ValueError`` names a bad value."""
    missing = [n for n in REQUIRED if n not in values]
    if missing:
        raise ValueError(f"data package lacks {missing}")
    pose = ur_to_pose(values["actual_TCP_pose"])  # raises ValueError for non-finite values
    speed = [float(v) for v in values["actual_TCP_speed"]]
    if not all(math.isfinite(v) for v in speed):
        raise ValueError(f"actual_TCP_speed is not finite: {speed}")
    q = values.get("actual_q")
    scaling = values.get("speed_scaling")
    return URState(
        timestamp=float(values["timestamp"]), pose=pose,
        speed_mm_s=1000.0 * float(np.linalg.norm(speed[:3])),
        turn_deg_s=math.degrees(float(np.linalg.norm(speed[3:]))),
        robot_mode=int(values["robot_mode"]), safety_mode=int(values["safety_mode"]),
        runtime_state=int(values["runtime_state"]),
        started=int(values[f"output_int_register_{STARTED_REGISTER}"]),
        finished=int(values[f"output_int_register_{DONE_REGISTER}"]),
        safety_status=int(values["safety_status"]) if "safety_status" in values else None,
        speed_scaling=float(scaling) if scaling is not None else None,
        q_deg=tuple(math.degrees(v) for v in q) if q is not None else None)


def motion_problem(state: URState) -> str | None:
    """Why the arm cannot move now (a motion under way fails with it), or None."""
    safety = state.safety_status if state.safety_status is not None else state.safety_mode
    if safety == 3:
        return "protective stop"
    if safety in (6, 7):
        return f"emergency stop ({state.safety_name})"
    if safety in (5, 12, 13):
        return f"safeguard stop ({state.safety_name})"
    if safety not in (_NORMAL, _REDUCED):
        return f"safety mode {state.safety_name}"
    if state.robot_mode != RUNNING:
        return (f"robot not in normal mode (robot mode {state.robot_mode_name}; power it on "
                "and release the brakes)")
    return None


def pose_error(a: Pose, b: Pose) -> tuple[float, float]:
    """(position mm, rotation deg) between two poses, the rotation as the angle of
    ``Ra^T Rb`` (so equivalent angle triples compare equal)."""
    ta, tb = pose_to_matrix(a), pose_to_matrix(b)
    d = float(np.linalg.norm(ta[:3, 3] - tb[:3, 3]))
    cos = float(np.clip((np.trace(ta[:3, :3].T @ tb[:3, :3]) - 1.0) / 2.0, -1.0, 1.0))
    return d, math.degrees(math.acos(cos))
