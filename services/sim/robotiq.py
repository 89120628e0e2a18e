"""A simulated Robotiq 2F-85: a Modbus RTU slave on a pseudo-terminal (``--gripper robotiq``).

The host opens :attr:`RobotiqSim.port` at 115200 8N1 (any speed passes a pty) and talks
to slave id 9 with the register map of :mod:`services.gripper.robotiq.registers`. The
port is a symbolic link to the current pseudo-terminal (see
:mod:`services.sim.pty_device`), so that :meth:`~PtyDevice.hang_up` can close the port
and bring it back under the same name, as a USB adapter pulled out and plugged in.

Frames are cut and checked with pymodbus's RTU framer and CRC (:mod:`.rtu`): pymodbus
is plain Python with no Qt, so it keeps the simulator Qt-free, and a frame the slave
accepts is one a real Modbus stack accepts. What a real 2F does, this one does:

* functions 3 and 4 read the status registers (0x07D0..0x07D7; 3 also reads back the
  request registers 0x03E8..0x03EF), 6 and 16 write the request registers, 23 writes
  then reads in one transaction; any other function is refused with exception 01
  (illegal function), an address outside those blocks with 02 (illegal data address),
  a count or byte count that does not fit with 03 (illegal data value);
* a frame with a bad CRC, or for another slave id, gets no reply (the Modbus rule);
  id 0 is a broadcast: writes are applied, nothing is answered;
* activation: rACT 0 resets (gSTA 0); its rising edge starts the activation, which
  opens the fingers fully (an object held is dropped) and ends with gSTA 3;
* with rGTO = 1 a change of rPR, rSP or rFR moves the fingers there with the
  requested speed and force (:class:`~services.sim.fingers.Fingers`, the physics the
  sentence gripper has too): gOBJ 0 while moving, 2 when stopped on an object while
  closing (the object is held), 3 at the requested position with nothing in the way;
  rGTO = 0 stops them; a go-to without rACT is fault 0x07;
* faults from the control port: at once, or on the next contact of a close
  (``gripper_fault fault=14 during=close``: overcurrent, the motor stops and holds
  nothing); a major fault (0x0A..0x0F) stays until the next activation;
* ``gripper_corrupt replies=N`` flips a CRC bit in the next N replies.

The simulated motor current gCU is a simple function of the squeeze force (about
10 mA per count), not a model of the real motor.
"""

from __future__ import annotations

import logging

from pymodbus.pdu import ExceptionResponse, ModbusPDU
from pymodbus.pdu.register_message import (
    ReadHoldingRegistersResponse,
    ReadInputRegistersResponse,
    ReadWriteMultipleRegistersResponse,
    WriteMultipleRegistersResponse,
    WriteSingleRegisterResponse,
)

from services.gripper.robotiq import registers as rq
from services.gripper.robotiq.rtu import RtuError, RtuStream, UndecodableFrame
from services.sim.fingers import Fingers
from services.sim.pty_device import PtyDevice
from services.sim.world import SceneObject

__all__ = ["RobotiqSim", "ACTIVATION_SETTLE_S"]

log = logging.getLogger("gripsight.sim.robotiq")

#: After the activation's opening stroke, the time it takes to end at gSTA 3.
ACTIVATION_SETTLE_S = 0.3
_ILLEGAL_FUNCTION, _ILLEGAL_ADDRESS, _ILLEGAL_VALUE = 1, 2, 3
_SUPPORTED = (3, 4, 6, 16, 23)


class _Refused(Exception):
    def __init__(self, code: int, why: str) -> None:
        super().__init__(why)
        self.code = code


class RobotiqSim(PtyDevice):
    """Robotiq 2F-85 slave thread on a pseudo-terminal.

    Parameters
    ----------
    cell : services.sim.cell.Cell
        Gives ``lock`` and ``world``.
    model : str
        The simulated model; its stroke must fit the world's fingers (the 2F-85).
    slave_id : int
    """

    def __init__(self, cell, *, model: str = "2F-85", slave_id: int = rq.SLAVE_ID) -> None:
        super().__init__("robotiq", stable_name="ttyRobotiq")
        self._cell = cell
        self.spec = rq.model_spec(model)
        self.slave_id = int(slave_id)
        self._rtu = RtuStream(server=True)
        self.fingers = Fingers(cell, stroke_mm=self.spec.stroke_mm)
        self.frames_refused = 0   # bad CRC or noise from the host
        self._request_regs = [0] * rq.BLOCK_REGISTERS
        self.gACT = self.gSTA = self.gGTO = self.gOBJ = self.gFLT = 0
        self._activation_left = 0.0
        self._armed: tuple[int, str] | None = None
        self._corrupt = 0
        self.reset()
        self.gACT = self.gSTA = 0  # a gripper powers up in reset

    # --- state (lock held, or before start) ---------------------------------------------
    def reset(self) -> None:
        """Open, empty, no fault, nothing armed; the activation is kept (a new scene)."""
        self.fingers.reset()
        req = self.request
        self._request_regs[:3] = rq.Request(rACT=req.rACT, rGTO=req.rGTO, rSP=req.rSP,
                                            rFR=req.rFR).to_registers()
        self.gFLT = 0
        self.gOBJ = 3 if self.gSTA == 3 else 0
        self._activation_left = 0.0
        self._armed = None
        self._corrupt = 0

    @property
    def request(self) -> rq.Request:
        return rq.Request.from_registers(self._request_regs[:3])

    @property
    def held(self) -> SceneObject | None:
        return self.fingers.held

    def lose_object(self) -> None:
        """The held object was taken away: the fingers close on to the requested position
        with nothing between them (gOBJ 3, "object lost or dropped")."""
        self.fingers.lose_object()
        if self.gSTA == 3:
            self.gOBJ = 3

    def registers(self) -> rq.RegisterStatus:
        f = self.fingers
        current = 0
        if f.moving:
            current = 10
        if f.contact is not None:
            current += round(60 * f.force_n / self.spec.force_max_n)
        return rq.RegisterStatus(gACT=self.gACT, gGTO=self.gGTO, gSTA=self.gSTA, gOBJ=self.gOBJ,
                                 gFLT=self.gFLT, gPR=self.request.rPR,
                                 gPO=self.spec.opening_to_count(min(f.opening_mm, f.stroke_mm)),
                                 gCU=min(current, 255))

    def status(self) -> dict:
        regs = self.registers()
        st = rq.RobotiqStatus.from_registers(0, regs, self.spec, requested_force_n=self.fingers.force_n)
        return {"opening_mm": round(self.fingers.opening_mm, 3),
                "force_n": round(self.fingers.force_n, 3), "held": self.held is not None,
                "held_object": self.held.name if self.held else None, "state": st.state,
                "fault": self.gFLT, "model": self.spec.name,
                "registers": {k: getattr(regs, k) for k in ("gACT", "gGTO", "gSTA", "gOBJ",
                                                            "gFLT", "gPR", "gPO", "gCU")},
                "frames_refused": self.frames_refused}

    def set_fault(self, fault: int, *, during: str | None = None) -> None:
        """Enter gFLT ``fault`` now, or arm it for the next contact of a close
        (``during="close"``); 0 clears the fault and what is armed. Lock held."""
        fault = int(fault)
        if fault not in rq.GFLT:
            raise ValueError(f"fault must be one of the manual's gFLT codes "
                             f"{[f'0x{c:02X}' for c in rq.GFLT]}, got {fault}")
        if during not in (None, "close"):
            raise ValueError(f"'during' must be 'close' (or absent: now), got {during!r}")
        if fault == 0:
            self.gFLT, self._armed = 0, None
        elif during is None:
            self._fault(fault)
        else:
            self._armed = (fault, during)
            log.info("robotiq: fault %s armed for the next close", rq.describe_fault(fault))

    def corrupt_replies(self, n: int) -> None:
        """Flip a CRC bit in each of the next ``n`` replies."""
        n = int(n)
        if not 0 <= n <= 1000:
            raise ValueError(f"replies must be in 0..1000, got {n}")
        self._corrupt = n

    def _fault(self, fault: int) -> None:
        self.gFLT = fault
        if fault in rq.MAJOR_FAULTS:
            self.fingers.stop(grasp=False)
            self._activation_left = 0.0
        log.info("robotiq: fault %s", rq.describe_fault(fault))

    # --- requests --------------------------------------------------------------------------
    def _apply(self, prev: rq.Request) -> None:
        """The request registers were written (lock held)."""
        req = self.request
        if req.rACT == 0:
            if prev.rACT == 1 or self.gSTA:
                log.info("robotiq: reset")
            self.fingers.stop()
            self.gACT = self.gSTA = self.gGTO = self.gOBJ = 0
            self._activation_left = 0.0
            if self.gFLT not in rq.MAJOR_FAULTS:
                self.gFLT = 0
            if req.rGTO:
                self._fault(0x07)
            return
        if prev.rACT == 0:  # rising edge: activate
            log.info("robotiq: activation")
            self.gACT, self.gSTA, self.gOBJ, self.gGTO = 1, 1, 0, 0
            self.gFLT = 0
            self.fingers.release()
            self.fingers.begin(self.spec.stroke_mm, speed_mm_s=self.spec.speed_max_mm_s)
            self._activation_left = ACTIVATION_SETTLE_S
            return
        if self.gSTA != 3:
            return  # the activation finishes first; its end applies rGTO
        self._go(prev)

    def _go(self, prev: rq.Request | None) -> None:
        req = self.request
        if not req.rGTO:
            if self.gGTO:
                self.fingers.stop()
            self.gGTO = 0
            return
        changed = prev is None or not prev.rGTO or (prev.rPR, prev.rSP, prev.rFR) != (
            req.rPR, req.rSP, req.rFR)
        self.gGTO = 1
        if not changed or self.gFLT in rq.MAJOR_FAULTS:
            return
        self.fingers.begin(self.spec.count_to_opening(req.rPR),
                           speed_mm_s=self.spec.count_to_speed(req.rSP),
                           force_n=self.spec.count_to_force(req.rFR))
        self.gOBJ = 0

    # --- Modbus ----------------------------------------------------------------------------
    def _moving(self) -> bool:
        return self.fingers.moving or self._activation_left > 0

    def _receive(self, data: bytes) -> None:
        for item in self._rtu.feed(data):
            if isinstance(item, UndecodableFrame):
                if item.dev_id == self.slave_id:
                    code = _ILLEGAL_VALUE if item.function_code in _SUPPORTED else _ILLEGAL_FUNCTION
                    log.warning("robotiq: %s; exception %d", item, code)
                    self._reply(ExceptionResponse(item.function_code, code))
            elif isinstance(item, RtuError):
                self.frames_refused += 1
                log.warning("robotiq: %s (no reply, as Modbus wants)", item)
            else:
                try:
                    self._handle(item)
                except Exception:  # the gripper thread must survive anything
                    log.exception("robotiq: internal error on %s", item)

    def _handle(self, pdu: ModbusPDU) -> None:
        if pdu.dev_id not in (self.slave_id, 0):
            return  # another slave on the bus
        fc = pdu.function_code
        try:
            with self._cell.lock:
                reply = self._execute(pdu)
        except _Refused as exc:
            log.warning("robotiq: function %d refused with exception %d: %s", fc, exc.code, exc)
            reply = ExceptionResponse(fc, exc.code)
        if pdu.dev_id != 0:
            self._reply(reply)

    def _execute(self, pdu: ModbusPDU) -> ModbusPDU:
        fc = pdu.function_code
        if fc in (3, 4):
            return (ReadHoldingRegistersResponse if fc == 3 else ReadInputRegistersResponse)(
                registers=self._read_registers(pdu.address, pdu.count, holding=fc == 3))
        if fc == 6:
            self._write_registers(pdu.address, list(pdu.registers))
            return WriteSingleRegisterResponse(address=pdu.address, registers=list(pdu.registers))
        if fc == 16:
            if pdu.byte_count != 2 * pdu.count or len(pdu.registers) != pdu.count \
                    or not 1 <= pdu.count <= 123:
                raise _Refused(_ILLEGAL_VALUE, f"count {pdu.count} with byte count "
                                               f"{pdu.byte_count} and {len(pdu.registers)} values")
            self._write_registers(pdu.address, list(pdu.registers))
            return WriteMultipleRegistersResponse(address=pdu.address, count=pdu.count)
        if fc == 23:
            if pdu.write_byte_count != 2 * pdu.write_count or \
                    len(pdu.write_registers) != pdu.write_count:
                raise _Refused(_ILLEGAL_VALUE, f"write count {pdu.write_count} with byte "
                                               f"count {pdu.write_byte_count}")
            self._check(pdu.read_address, pdu.read_count, rq.STATUS_ADDRESS, "read")
            self._write_registers(pdu.write_address, list(pdu.write_registers))  # write first (FC23)
            return ReadWriteMultipleRegistersResponse(
                registers=self._read_registers(pdu.read_address, pdu.read_count, holding=True))
        raise _Refused(_ILLEGAL_FUNCTION, f"function {fc} is not one the 2F supports "
                                          f"({', '.join(map(str, _SUPPORTED))})")

    @staticmethod
    def _check(address: int, count: int, base: int, what: str) -> None:
        if not (base <= address and address + count <= base + rq.BLOCK_REGISTERS):
            raise _Refused(_ILLEGAL_ADDRESS, f"{what} of {count} registers at 0x{address:04X} "
                                             f"leaves 0x{base:04X}..0x{base + 7:04X}")

    def _read_registers(self, address: int, count: int, *, holding: bool) -> list[int]:
        if holding and address < rq.STATUS_ADDRESS:
            self._check(address, count, rq.REQUEST_ADDRESS, "read")
            return self._request_regs[address - rq.REQUEST_ADDRESS:][:count]
        self._check(address, count, rq.STATUS_ADDRESS, "read")
        regs = self.registers().to_registers() + [0] * (rq.BLOCK_REGISTERS - 3)
        return regs[address - rq.STATUS_ADDRESS:][:count]

    def _write_registers(self, address: int, values: list[int]) -> None:
        self._check(address, len(values), rq.REQUEST_ADDRESS, "write")
        prev = self.request
        i = address - rq.REQUEST_ADDRESS
        self._request_regs[i:i + len(values)] = values
        log.info("robotiq: request %s", self.request)
        self._apply(prev)

    def _reply(self, pdu: ModbusPDU) -> None:
        pdu.dev_id = self.slave_id
        frame = bytearray(self._rtu.encode(pdu))
        if self._corrupt > 0:
            self._corrupt -= 1
            frame[-1] ^= 0x01
            log.info("robotiq: reply's CRC corrupted (control port), %d more", self._corrupt)
        self._write(bytes(frame))

    # --- time ------------------------------------------------------------------------------
    def _step(self, dt: float) -> None:
        if dt <= 0 or not self._moving():
            return
        with self._cell.lock:
            f = self.fingers
            if self._activation_left > 0:
                if f.moving:
                    f.step(dt)
                    return
                self._activation_left -= dt
                if self._activation_left <= 0:
                    self._activation_left = 0.0
                    self.gSTA, self.gOBJ = 3, 3
                    log.info("robotiq: activation completed")
                    self._go(None)
                return
            if self._armed and self._armed[1] == "close" and f.closing and f.contact is not None:
                fault, self._armed = self._armed[0], None
                self._fault(fault)
                return
            ended = f.step(dt)
            if ended == "gripped":
                self.gOBJ = 2
            elif ended == "reached":
                self.gOBJ = 3
