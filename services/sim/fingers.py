"""The fingers, force and object physics every simulated gripper shares (Qt-free).

Each simulated gripper kind (:mod:`services.sim.gripper_sim`, the sentence protocol;
:mod:`services.sim.robotiq`, Modbus RTU) speaks its own protocol and drives one
:class:`Fingers`, so a grip behaves the same whichever protocol asked for it.

Model (every method is called with the cell's lock held):

* The fingers move at the motion's speed between 0 and the stroke; they close along
  the flange's x axis.
* Closing towards a target opening: if an object is between the fingers (see
  :meth:`Fingers.object_between_fingers`) and wider than the target, they stop at
  contact, at an opening equal to the object's extent along the closing axis, and the
  force rises with :data:`STIFFNESS_N_MM` per mm of squeeze at the motion's speed until
  it reaches the target force: the object is then held and moves with the flange
  (:meth:`Fingers.step` returns ``"gripped"``). With nothing in the way they reach the
  target with force 0 (``"reached"``).
* Opening: a held object is released at once (it drops straight onto the table); the
  fingers open to the target (``"reached"``).
* :meth:`Fingers.stop`: the fingers stop where they are; squeezed but not at the target
  force counts as held (unless the motor lost its torque, ``grasp=False``).
"""

from __future__ import annotations

import logging

import numpy as np

from services.geometry import translation
from services.sim.world import GRIPPER_MAX_OPENING_MM, GRIPPER_TCP_MM, SceneObject

__all__ = ["Fingers", "FINGER_SPEED_MM_S", "STIFFNESS_N_MM", "FOOTPRINT_TOLERANCE_MM"]

log = logging.getLogger("gripsight.sim.fingers")

FINGER_SPEED_MM_S = 50.0
STIFFNESS_N_MM = 3.0
FOOTPRINT_TOLERANCE_MM = 3.0


class Fingers:
    """Two fingers, their force and what they hold, in the cell's world.

    Parameters
    ----------
    cell : services.sim.cell.Cell
        Gives ``world`` (objects and the flange pose); callers hold ``cell.lock``.
    stroke_mm : float
        The widest opening.
    """

    def __init__(self, cell, *, stroke_mm: float = GRIPPER_MAX_OPENING_MM) -> None:
        self._cell = cell
        self.stroke_mm = float(stroke_mm)
        self.reset()

    def reset(self) -> None:
        """Open, empty, still."""
        self.opening_mm = self.stroke_mm
        self.force_n = 0.0
        self.held: SceneObject | None = None
        self.contact: SceneObject | None = None
        self.moving = False
        self.closing = False
        self.target_mm = self.stroke_mm
        self.speed_mm_s = FINGER_SPEED_MM_S
        self.target_force_n = 0.0

    # --- commands ----------------------------------------------------------------------
    def begin(self, target_mm: float, *, speed_mm_s: float = FINGER_SPEED_MM_S,
              force_n: float = 0.0) -> None:
        """Start moving towards ``target_mm`` (closing presses with ``force_n``)."""
        self.target_mm = float(np.clip(target_mm, 0.0, self.stroke_mm))
        self.speed_mm_s, self.target_force_n = float(speed_mm_s), float(force_n)
        self.closing = self.target_mm <= self.opening_mm
        if not self.closing:
            self.release()
        elif self.held is not None:
            self.contact = self.held
        self.moving = True

    def release(self) -> None:
        """Let go of what is held (it drops onto the table) and of any contact."""
        if self.held is not None:
            self._cell.world.release(self.held.name)
            log.info("fingers: released %s", self.held.name)
        self.held, self.contact, self.force_n = None, None, 0.0

    def stop(self, *, grasp: bool = True) -> None:
        """Stop where they are; squeezed counts as held when ``grasp``."""
        if not self.moving:
            return
        self.moving = False
        if not grasp:
            if self.held is None:
                self.contact, self.force_n = None, 0.0
            return
        if self.contact is not None and self.force_n > 0 and self.held is None:
            self._grasp(self.contact)

    def lose_object(self) -> None:
        """The held object was taken away: the fingers close on nothing, to the target
        of a close (0 when none was asked)."""
        self.moving = False
        self.held, self.contact, self.force_n = None, None, 0.0
        self.opening_mm = self.target_mm if self.closing else 0.0
        self.closing = True

    # --- the world ---------------------------------------------------------------------
    def object_between_fingers(self) -> SceneObject | None:
        """The table object the fingers would close on, if any.

        The finger-tip centre (flange at ``GRIPPER_TCP_MM`` along +z) must lie over the
        object's footprint grown by :data:`FOOTPRINT_TOLERANCE_MM`, between the table
        and the object's top, and the object's extent along the closing axis (flange x)
        must be smaller than the current opening.
        """
        world = self._cell.world
        t_tip = world.T_base_flange @ translation(0.0, 0.0, GRIPPER_TCP_MM)
        tip, axis = t_tip[:3, 3], world.T_base_flange[:3, 0]
        for obj in world.visible_objects():
            if obj.held:
                continue
            t = world.object_matrix(obj)
            local = t[:3, :3].T @ (tip - t[:3, 3])
            if abs(local[0]) > obj.width_mm / 2 + FOOTPRINT_TOLERANCE_MM:
                continue
            if abs(local[1]) > obj.length_mm / 2 + FOOTPRINT_TOLERANCE_MM:
                continue
            if not -1e-6 <= local[2] <= obj.height_mm:
                continue
            if self.extent_along_fingers(obj, axis) < self.opening_mm:
                return obj
        return None

    def extent_along_fingers(self, obj: SceneObject, axis: np.ndarray) -> float:
        """Width of ``obj`` along the closing axis, from the yaw difference, mm."""
        r = self._cell.world.object_matrix(obj)[:3, :3]
        a = r.T @ np.asarray(axis, dtype=float)
        n = float(np.hypot(a[0], a[1]))
        if n < 1e-9:  # fingers closing vertically: no sensible grip
            return float("inf")
        c, s = abs(a[0]) / n, abs(a[1]) / n
        return obj.width_mm * c + obj.length_mm * s

    def _grasp(self, obj: SceneObject) -> None:
        self._cell.world.grasp(obj.name)
        self.held = obj
        log.info("fingers: holding %s at %.1f mm, %.1f N", obj.name, self.opening_mm,
                 self.force_n)

    # --- time --------------------------------------------------------------------------
    def step(self, dt: float) -> str | None:
        """Advance ``dt`` seconds; ``"reached"`` or ``"gripped"`` when the motion ends."""
        if not self.moving or dt <= 0:
            return None
        travel = self.speed_mm_s * min(dt, 0.1)
        if not self.closing:
            self.opening_mm = min(self.target_mm, self.opening_mm + travel)
            if self.opening_mm >= self.target_mm:
                self.moving = False
                return "reached"
            return None
        if self.contact is None:
            obj = self.object_between_fingers()
            new_opening = self.opening_mm - travel
            if obj is not None:
                extent = self.extent_along_fingers(obj, self._cell.world.T_base_flange[:3, 0])
                if extent > self.target_mm:  # in the way of the fingers
                    if new_opening <= extent:
                        self.opening_mm, self.contact = extent, obj
                        log.info("fingers: contact with %s at %.1f mm", obj.name, extent)
                    else:
                        self.opening_mm = new_opening
                    return None
            if new_opening <= self.target_mm:
                self.opening_mm, self.force_n, self.moving = self.target_mm, 0.0, False
                return "reached"
            self.opening_mm = new_opening
            return None
        rate = STIFFNESS_N_MM * travel
        diff = self.target_force_n - self.force_n
        self.force_n += float(np.clip(diff, -rate, rate))
        if abs(self.target_force_n - self.force_n) < 1e-9:
            self.force_n = self.target_force_n
            if self.held is None:
                self._grasp(self.contact)
            self.moving = False
            return "gripped"
        return None
