"""The last check before a motion leaves the console: finite, inside the box, sane speed.

Pure and Qt-free. :class:`~services.robot.link.RobotLink` calls :func:`check_target` for
every ``MOVEL`` before a byte is written; a refused target is never sent.

>>> check_target((450, 0, 400, 180, 0, 0), 100.0, workspace_min=(150, -400, 40),
...              workspace_max=(750, 400, 700), max_speed=250.0)
>>> try:
...     check_target((450, 0, 10, 180, 0, 0), 100.0, workspace_min=(150, -400, 40),
...                  workspace_max=(750, 400, 700), max_speed=250.0)
... except UnsafeTarget as exc:
...     print(exc)
target z = 10.000 mm is outside the workspace [40.000, 700.000] mm
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from services.geometry import Pose

__all__ = ["UnsafeTarget", "check_target"]

_NAMES = ("x", "y", "z", "rx", "ry", "rz")


class UnsafeTarget(ValueError):
    """A motion target or speed the robot must not be sent; the message names the value."""


def _values(pose) -> tuple[float, ...]:
    if isinstance(pose, Pose):
        return pose.as_tuple()
    try:
        vals = tuple(float(v) for v in pose)
    except (TypeError, ValueError):
        raise UnsafeTarget(f"target must be a Pose or 6 numbers, got {pose!r:.80}") from None
    if len(vals) != 6:
        raise UnsafeTarget(f"target must have 6 values (x y z rx ry rz), got {len(vals)}")
    return vals


def _box(corner: Sequence[float], what: str) -> tuple[float, float, float]:
    vals = tuple(float(v) for v in corner)
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise UnsafeTarget(f"{what} must be 3 finite numbers (x, y, z) mm, got {corner!r}")
    return vals  # type: ignore[return-value]


def check_target(pose, speed: float, *, workspace_min: Sequence[float],
                 workspace_max: Sequence[float], max_speed: float) -> None:
    """Raise :class:`UnsafeTarget` unless a linear move to ``pose`` at ``speed`` is safe.

    Parameters
    ----------
    pose : Pose or sequence of 6 float
        Flange target ``(x, y, z)`` mm and ``(rx, ry, rz)`` deg in the base frame.
    speed : float
        Tool speed, mm/s. Must be in ``(0, max_speed]``.
    workspace_min, workspace_max : sequence of 3 float
        Opposite corners of the allowed box for the flange position, mm, base frame.
    max_speed : float
        Speed cap, mm/s.

    Raises
    ------
    UnsafeTarget
        For a non-finite value, a position outside the box (bounds inclusive), a speed
        that is not positive or above the cap, or an empty box. The message names the
        value and the bound it broke.
    """
    vals = _values(pose)
    for name, v in zip(_NAMES, vals, strict=True):
        if not math.isfinite(v):
            raise UnsafeTarget(f"target {name} = {v!r} is not a finite number")
    lo = _box(workspace_min, "workspace_min")
    hi = _box(workspace_max, "workspace_max")
    for name, v, a, b in zip(_NAMES[:3], vals[:3], lo, hi, strict=True):
        if a > b:
            raise UnsafeTarget(f"workspace is empty along {name}: min {a} > max {b}")
        if not a <= v <= b:
            raise UnsafeTarget(f"target {name} = {v:.3f} mm is outside the workspace "
                               f"[{a:.3f}, {b:.3f}] mm")
    try:
        s = float(speed)
    except (TypeError, ValueError):
        raise UnsafeTarget(f"speed must be a number in mm/s, got {speed!r}") from None
    cap = float(max_speed)
    if not math.isfinite(s):
        raise UnsafeTarget(f"speed = {s!r} mm/s is not a finite number")
    if s <= 0:
        raise UnsafeTarget(f"speed = {s:g} mm/s must be positive")
    if not math.isfinite(cap) or s > cap:
        raise UnsafeTarget(f"speed = {s:g} mm/s is above the cap of {cap:g} mm/s")
