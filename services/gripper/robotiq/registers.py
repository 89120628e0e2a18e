"""The Robotiq 2F register map, its fields and the units of each model (Qt-free).

From Robotiq's 2F-85 & 2F-140 instruction manual, section 4 ("Control"): the gripper is
a Modbus RTU slave (id 9 by default, 115200 baud 8N1). Its robot-output (request)
registers start at 0x03E8 (1000), its robot-input (status) registers at 0x07D0 (2000);
each register holds two bytes, the first byte in the high half::

    request 0x03E8  byte 0  action request: rARD (bit 5), rATR (4), rGTO (3), rACT (0)
                    byte 1  reserved
            0x03E9  byte 2  reserved
                    byte 3  rPR  position request, 0x00 open .. 0xFF closed
            0x03EA  byte 4  rSP  speed, 0x00 slowest .. 0xFF fastest
                    byte 5  rFR  force, 0x00 least .. 0xFF most
    status  0x07D0  byte 0  gOBJ (bits 7-6), gSTA (5-4), gGTO (3), gACT (0)
                    byte 1  reserved
            0x07D1  byte 2  fault status: kFLT (bits 7-4), gFLT (3-0)
                    byte 3  gPR  echo of the position request
            0x07D2  byte 4  gPO  actual position, 0x00 open .. 0xFF closed
                    byte 5  gCU  motor current, about 10 mA per count

Units: a position count maps linearly onto the model's stroke (0 = fully open, 255 =
closed), the force and speed counts linearly onto the model's published ranges
(:data:`MODELS`). The real fingers' limits vary a little from unit to unit (the manual
quotes a 0.4 mm position resolution); the mapping is the nominal one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from services.gripper import protocol as gp

__all__ = ["SLAVE_ID", "REQUEST_ADDRESS", "STATUS_ADDRESS", "BLOCK_REGISTERS", "GSTA", "GOBJ",
           "GFLT", "MAJOR_FAULTS", "ModelSpec", "MODELS", "RobotiqRangeError", "Request",
           "RegisterStatus", "RobotiqStatus", "describe_fault", "model_spec"]

SLAVE_ID = 9
REQUEST_ADDRESS = 0x03E8
STATUS_ADDRESS = 0x07D0
BLOCK_REGISTERS = 8  # each block is 16 bytes; the 2F uses the first three registers

#: gSTA: what the gripper is doing about its activation.
GSTA = {0: "in reset (or automatic release)", 1: "activation in progress",
        2: "not used", 3: "activation completed"}
#: gOBJ: object detection (valid while gGTO = 1).
GOBJ = {0: "fingers in motion towards the requested position, no object detected",
        1: "fingers stopped by contact while opening, object detected",
        2: "fingers stopped by contact while closing, object detected",
        3: "fingers at the requested position, no object detected (or object lost or "
           "dropped)"}
#: gFLT: the manual's fault codes and meanings (table 4.7.2).
GFLT = {0x00: "no fault",
        0x05: "priority fault: action delayed, the activation (re-activation) must be "
              "completed before the action",
        0x07: "priority fault: the activation bit must be set before the action",
        0x08: "minor fault: maximum operating temperature exceeded (>= 85 C internally); "
              "let the gripper cool down below 80 C",
        0x09: "minor fault: no communication during at least 1 second",
        0x0A: "major fault: under minimum operating voltage",
        0x0B: "major fault: automatic release in progress",
        0x0C: "major fault: internal fault, contact Robotiq support",
        0x0D: "major fault: activation fault, check that nothing interferes with the "
              "fingers",
        0x0E: "major fault: overcurrent triggered",
        0x0F: "major fault: automatic release completed"}
#: Faults that need a reset (a rising edge of rACT) before the gripper moves again.
MAJOR_FAULTS = frozenset(range(0x0A, 0x10))


def describe_fault(code: int) -> str:
    """``"0x0E (major fault: overcurrent triggered)"``; codes not in the manual say so."""
    code = int(code)
    return f"0x{code:02X} ({GFLT.get(code, 'code not in the manual')})"


class RobotiqRangeError(ValueError):
    """A value the gripper's registers cannot carry; the message names the range."""


@dataclass(frozen=True)
class ModelSpec:
    """One model's published ranges (Robotiq's 2F-85 / 2F-140 specifications)."""

    name: str
    stroke_mm: float
    force_min_n: float
    force_max_n: float
    speed_min_mm_s: float
    speed_max_mm_s: float

    def _in_range(self, value, lo: float, hi: float, what: str, unit: str) -> float:
        try:
            v = float(value)
        except (TypeError, ValueError):
            v = math.nan
        if not lo <= v <= hi:  # also refuses NaN
            raise RobotiqRangeError(f"the {self.name}'s {what} must be a number in "
                                    f"[{lo:g}, {hi:g}] {unit}, got {value!r}")
        return v

    # --- opening (mm) <-> position count ------------------------------------------------
    def opening_to_count(self, opening_mm: float) -> int:
        """Position request for a finger opening; refuses one outside ``[0, stroke]``."""
        v = self._in_range(opening_mm, 0.0, self.stroke_mm, "opening", "mm")
        return round((self.stroke_mm - v) / self.stroke_mm * 255.0)

    def count_to_opening(self, count: int) -> float:
        return self.stroke_mm * (255 - _byte(count, "position")) / 255.0

    # --- force (N) <-> force count ------------------------------------------------------
    def force_to_count(self, force_n: float) -> int:
        """Force request for a grip force; refuses one outside the model's range."""
        v = self._in_range(force_n, self.force_min_n, self.force_max_n, "grip force", "N")
        span = self.force_max_n - self.force_min_n
        return round((v - self.force_min_n) / span * 255.0)

    def count_to_force(self, count: int) -> float:
        span = self.force_max_n - self.force_min_n
        return self.force_min_n + span * _byte(count, "force") / 255.0

    # --- speed (mm/s) <-> speed count ---------------------------------------------------
    def speed_to_count(self, speed_mm_s: float) -> int:
        v = self._in_range(speed_mm_s, self.speed_min_mm_s, self.speed_max_mm_s,
                           "finger speed", "mm/s")
        span = self.speed_max_mm_s - self.speed_min_mm_s
        return round((v - self.speed_min_mm_s) / span * 255.0)

    def count_to_speed(self, count: int) -> float:
        span = self.speed_max_mm_s - self.speed_min_mm_s
        return self.speed_min_mm_s + span * _byte(count, "speed") / 255.0


MODELS = {
    "2F-85": ModelSpec("2F-85", stroke_mm=85.0, force_min_n=20.0, force_max_n=235.0,
                       speed_min_mm_s=20.0, speed_max_mm_s=150.0),
    "2F-140": ModelSpec("2F-140", stroke_mm=140.0, force_min_n=10.0, force_max_n=125.0,
                        speed_min_mm_s=30.0, speed_max_mm_s=250.0),
}


def model_spec(name: str) -> ModelSpec:
    try:
        return MODELS[name]
    except KeyError:
        raise RobotiqRangeError(f"gripper model {name!r} is not one of "
                                f"{', '.join(MODELS)}") from None


def _byte(v: int, what: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 255:
        raise RobotiqRangeError(f"{what} count must be an integer in 0..255, got {v!r}")
    return v


def _bit(v: int, what: str) -> int:
    if v not in (0, 1) or isinstance(v, float):
        raise RobotiqRangeError(f"{what} must be 0 or 1, got {v!r}")
    return int(v)


@dataclass(frozen=True)
class Request:
    """The three request registers (robot output), field by field."""

    rACT: int = 0
    rGTO: int = 0
    rATR: int = 0
    rARD: int = 0
    rPR: int = 0
    rSP: int = 0
    rFR: int = 0

    def to_registers(self) -> list[int]:
        action = (_bit(self.rARD, "rARD") << 5 | _bit(self.rATR, "rATR") << 4
                  | _bit(self.rGTO, "rGTO") << 3 | _bit(self.rACT, "rACT"))
        return [action << 8, _byte(self.rPR, "rPR"),
                _byte(self.rSP, "rSP") << 8 | _byte(self.rFR, "rFR")]

    @classmethod
    def from_registers(cls, regs) -> Request:
        r = [int(x) & 0xFFFF for x in regs] + [0] * (3 - len(regs))
        action = r[0] >> 8
        return cls(rACT=action & 1, rGTO=action >> 3 & 1, rATR=action >> 4 & 1,
                   rARD=action >> 5 & 1, rPR=r[1] & 0xFF, rSP=r[2] >> 8, rFR=r[2] & 0xFF)


@dataclass(frozen=True)
class RegisterStatus:
    """The three status registers (robot input), field by field."""

    gACT: int = 0
    gGTO: int = 0
    gSTA: int = 0
    gOBJ: int = 0
    gFLT: int = 0
    kFLT: int = 0
    gPR: int = 0
    gPO: int = 0
    gCU: int = 0

    def to_registers(self) -> list[int]:
        status = (self.gOBJ & 3) << 6 | (self.gSTA & 3) << 4 | (self.gGTO & 1) << 3 | self.gACT & 1
        fault = (self.kFLT & 0xF) << 4 | self.gFLT & 0xF
        return [status << 8, fault << 8 | self.gPR & 0xFF, (self.gPO & 0xFF) << 8 | self.gCU & 0xFF]

    @classmethod
    def from_registers(cls, regs) -> RegisterStatus:
        if len(regs) < 3:
            raise RobotiqRangeError(f"a status is three registers, got {list(regs)!r}")
        r = [int(x) & 0xFFFF for x in regs[:3]]
        s, f = r[0] >> 8, r[1] >> 8
        return cls(gACT=s & 1, gGTO=s >> 3 & 1, gSTA=s >> 4 & 3, gOBJ=s >> 6 & 3,
                   gFLT=f & 0xF, kFLT=f >> 4, gPR=r[1] & 0xFF, gPO=r[2] >> 8, gCU=r[2] & 0xFF)

    @property
    def activated(self) -> bool:
        return self.gACT == 1 and self.gSTA == 3

    @property
    def current_ma(self) -> float:
        return 10.0 * self.gCU

    def words(self) -> str:
        """The status in the manual's words, for logs and errors."""
        text = f"gSTA={self.gSTA} ({GSTA[self.gSTA]}), gOBJ={self.gOBJ}, gGTO={self.gGTO}"
        if self.gFLT:
            text += f", gFLT={describe_fault(self.gFLT)}"
        return text


@dataclass(frozen=True)
class RobotiqStatus(gp.Status):
    """A gripper :class:`~services.gripper.protocol.Status` (what the pick sequence and
    the jog panel read) with the Robotiq registers it was made from.

    ``force_n`` is the force the gripper regulates to while it presses on an object
    (gOBJ 1 or 2: the requested force); the 2F measures no force, only its motor
    current (``registers.current_ma``).
    """

    registers: RegisterStatus = RegisterStatus()
    requested_force_n: float = 0.0

    @classmethod
    def from_registers(cls, seq: int, regs: RegisterStatus, spec: ModelSpec, *,
                       requested_force_n: float) -> RobotiqStatus:
        held = regs.gOBJ in (1, 2)
        if regs.gFLT in MAJOR_FAULTS:
            state = "FAULT"
        elif not regs.activated or regs.gGTO == 0:
            state = "STOPPED"
        elif regs.gOBJ == 0:
            state = "CLOSING" if regs.gPR > regs.gPO else "OPENING"
        elif held:
            state = "HOLDING"
        else:
            state = "OPEN" if regs.gPR == 0 else "EMPTY"
        return cls(seq, round(spec.count_to_opening(regs.gPO), 3),
                   float(requested_force_n) if held else 0.0, held, int(regs.gFLT), state,
                   regs, float(requested_force_n))
