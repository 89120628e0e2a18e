"""The grip forces each gripper kind can press with (Qt-free).

The sentence gripper takes (0, :data:`~services.gripper.protocol.MAX_FORCE_N`] N; a
Robotiq 2F takes its model's published range (2F-85: 20-235 N, 2F-140: 10-125 N). A
force outside the range is refused by the link with the range named; the *default*
force (``gripper.default_force_n``, used when a model sets none and for the jog panel)
is brought into the range, so that a console switched to another gripper still works.
"""

from __future__ import annotations

from services.gripper import protocol as gp
from services.gripper.robotiq import registers as rq

__all__ = ["force_range_n", "default_force_n"]


def force_range_n(settings) -> tuple[float, float]:
    """(least, most) grip force of ``settings.kind`` (and ``settings.model``), N."""
    if settings.kind == "robotiq-2f":
        spec = rq.model_spec(settings.model)
        return spec.force_min_n, spec.force_max_n
    return 0.0, gp.MAX_FORCE_N


def default_force_n(settings) -> float:
    """``settings.default_force_n`` brought into :func:`force_range_n`."""
    lo, hi = force_range_n(settings)
    return min(max(float(settings.default_force_n), lo), hi)
