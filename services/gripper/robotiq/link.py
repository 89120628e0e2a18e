"""The console's link to a Robotiq 2F-85 / 2F-140 over Modbus RTU (gripper kind "robotiq-2f").

    [caller] --open/close/status/stop--> PendingCommand (OPEN, CLOSE, STATUS, STOP)
        --> Modbus transactions, one at a time --RtuStream (pymodbus)--> QSerialPort
    [gripper] --RTU frames--> RtuStream --> the transaction in flight --> PendingCommand

Same signals and commands as the sentence gripper's link
(:class:`~services.gripper.link.GripperLinkLike`), so the jog panel and the pick never
ask which kind they drive; it is that link (port, back-off, silence, loss) with Modbus
RTU instead of sentences:

* the serial port is a QSerialPort on the GUI thread's event loop, and pymodbus only
  frames and checks bytes (:mod:`.rtu`): no thread and no blocking call, the same
  transport and loss rules as every other link;
* Modbus allows one request in flight: requests wait in a queue and go out one after
  the other; a reply is matched to the request in flight by its function code and
  shape. A reply whose CRC fails is counted (:attr:`crc_errors`), reported on
  ``protocol_error``, and fails the request in flight at once (a slave answers once);
  the link stays up. A Modbus exception reply fails its request, quoting the code;
* "connected" means the gripper answers **and is activated**: after the port opens,
  the link reads the status (does anyone answer?), resets (rACT = 0), activates
  (rACT = 1) and waits for gSTA = 3, reporting the progress on ``activation`` and
  ``log``; a fault during it, or no gSTA = 3 within the motion timeout, drops the link
  with the fault's meaning and it tries again with back-off;
* open and close write the three request registers (function 16 at 0x03E8) with rGTO =
  1 and the position, speed and force of the model (:mod:`.registers`); the command is
  ``accepted`` when the write is answered and ``done`` when the status (function 4 at
  0x07D0, read every :data:`WATCH_INTERVAL_MS` while the fingers move) echoes the
  request with gOBJ != 0: gOBJ 2 (stopped on an object while closing) is "held",
  gOBJ 3 "nothing held". A fault (gFLT != 0) during a motion fails it with the manual's
  meaning of the code;
* stop writes rGTO = 0.
"""

from __future__ import annotations

from collections import deque

from pymodbus.pdu import ExceptionResponse, ModbusPDU
from pymodbus.pdu.register_message import (
    ReadInputRegistersRequest,
    ReadInputRegistersResponse,
    WriteMultipleRegistersRequest,
    WriteMultipleRegistersResponse,
)
from PySide6 import QtCore

from services.commands import PENDING, PendingCommand
from services.gripper.forces import default_force_n
from services.gripper.link import GripperLink
from services.gripper.robotiq import registers as rq
from services.gripper.robotiq.rtu import CrcError, RtuError, RtuStream
from services.settings import GripperSettings

__all__ = ["RobotiqGripperLink", "WATCH_INTERVAL_MS", "MODBUS_EXCEPTIONS"]

#: How often the status is read while the fingers move or the gripper activates.
WATCH_INTERVAL_MS = 30
#: The Modbus exception codes (Modbus Application Protocol v1.1b3, section 7).
MODBUS_EXCEPTIONS = {1: "illegal function", 2: "illegal data address", 3: "illegal data value",
                     4: "server device failure", 5: "acknowledge", 6: "server device busy"}


class RobotiqGripperLink(GripperLink):
    """Robotiq 2F link over a serial port (a USB/RS-485 adapter or the simulator's pty).

    Parameters
    ----------
    settings : GripperSettings
        ``model``, ``slave_id``, ``baud``, ``finger_speed_mm_s`` and the timeouts.
    poll_status_hz : float or None, keyword-only
        Read the status this often while connected (``status_received``).
    reopen_max_s : float, keyword-only
    parent : QObject, optional

    Signals
    -------
    Those of :class:`~services.gripper.link.GripperLink`, and ``activation(str)``: the
    activation's progress in words.
    """

    activation = QtCore.Signal(str)

    def __init__(self, settings: GripperSettings, *, poll_status_hz: float | None = 10.0,
                 reopen_max_s: float = 5.0, parent: QtCore.QObject | None = None) -> None:
        super().__init__(settings, poll_status_hz=poll_status_hz, reopen_max_s=reopen_max_s,
                         parent=parent)
        self.spec = rq.model_spec(settings.model)
        self.crc_errors = 0
        self._slave = int(settings.slave_id)
        self._queue: deque[tuple[PendingCommand, ModbusPDU, bool]] = deque()
        self._inflight: PendingCommand | None = None
        self._request = rq.Request()
        self._requested_force_n = 0.0
        self._last_status: rq.RegisterStatus | None = None
        self._hello_step = ""
        self._watch_timer = QtCore.QTimer(self)
        self._watch_timer.setInterval(WATCH_INTERVAL_MS)
        self._watch_timer.timeout.connect(self._watch)
        self._watched: PendingCommand | None = None  # the motion or activation being watched
        self._watch_query: PendingCommand | None = None

    def _codec(self) -> tuple:
        self._rtu = RtuStream(server=False)
        return self._rtu, self._rtu.encode, ValueError

    @property
    def last_registers(self) -> rq.RegisterStatus | None:
        """The status registers last read (None before the first)."""
        return self._last_status

    # --- Modbus transactions ------------------------------------------------------------
    def _transact(self, kind: str, pdu: ModbusPDU, *, handshake: bool = False) -> PendingCommand:
        """Queue one request; ``done(pdu)`` with the reply PDU, ``failed(reason)``."""
        cmd = PendingCommand(self._new_seq(), kind)
        cmd.payload = pdu
        pdu.dev_id = self._slave
        if self._state != "connected" and not (handshake and self._transport_open()):
            cmd.fail_soon(self.NOT_CONNECTED)
            return cmd
        self._queue.append((cmd, pdu, handshake))
        self._pump()
        return cmd

    def _pump(self) -> None:
        while self._inflight is None and self._queue:
            cmd, pdu, handshake = self._queue.popleft()
            left = self._rtu.clear()
            if left:
                self._problem(f"{len(left)} bytes of no complete frame dropped before the next "
                              f"request: {left[:40].hex(' ')}")
            self._send(cmd, pdu, handshake=handshake)
            if cmd.finished:
                continue
            self._inflight = cmd
            cmd.done.connect(lambda _r, c=cmd: self._transaction_over(c))
            cmd.failed.connect(lambda _w, c=cmd: self._transaction_over(c))

    def _transaction_over(self, cmd: PendingCommand) -> None:
        if self._inflight is cmd:
            self._inflight = None
            self._pump()

    def _read_status(self, *, handshake: bool = False) -> PendingCommand:
        return self._transact("READ", ReadInputRegistersRequest(
            address=rq.STATUS_ADDRESS, count=3), handshake=handshake)

    def _write_request(self, req: rq.Request, *, handshake: bool = False) -> PendingCommand:
        self._request = req
        return self._transact("WRITE", WriteMultipleRegistersRequest(
            address=rq.REQUEST_ADDRESS, registers=req.to_registers()), handshake=handshake)

    def _drop(self, reason: str, *, retry: bool) -> None:
        queued, self._queue = list(self._queue), deque()
        self._inflight = None
        self._watch_timer.stop()
        self._watched = self._watch_query = None
        super()._drop(reason, retry=retry)
        for cmd, _pdu, _hs in queued:
            cmd.mark_failed(reason)

    # --- replies ------------------------------------------------------------------------
    def _skipped_words(self, error: Exception) -> str:
        """Bytes that are no frame: count a CRC failure; the reply in flight is lost."""
        if isinstance(error, CrcError):
            self.crc_errors += 1
        words = f"bytes from the gripper skipped ({type(error).__name__}): {error}"
        cmd = self._inflight
        if cmd is not None and isinstance(error, RtuError):
            QtCore.QTimer.singleShot(0, self, lambda: self._fail_if_inflight(
                cmd, f"the reply to {cmd.kind} #{cmd.id} was lost: {error}"))
        return words

    def _fail_if_inflight(self, cmd: PendingCommand, reason: str) -> None:
        if self._inflight is cmd and self._pending.get(cmd.id) is cmd:
            self.log.emit("warning", f"gripper: {reason}")
            self._fail(cmd, reason)

    def _handle_item(self, pdu: ModbusPDU) -> None:
        cmd = self._inflight
        shown = str(pdu)
        if pdu.dev_id != self._slave:
            self._problem(f"reply from slave {pdu.dev_id}, not {self._slave}: {shown}")
            return
        if cmd is None or self._pending.get(cmd.id) is not cmd:
            self.log.emit("info", f"gripper: a reply with no request in flight (a late one), "
                                  f"ignored: {shown}")
            return
        want = cmd.payload
        if isinstance(pdu, ExceptionResponse):
            if pdu.function_code & 0x7F != want.function_code:
                self._problem(f"exception for function {pdu.function_code & 0x7F}, but "
                              f"{cmd.kind} #{cmd.id} is function {want.function_code}: {shown}")
                return
            code = pdu.exception_code
            reason = (f"gripper refused {cmd.kind} #{cmd.id} (function {want.function_code}) "
                      f"with Modbus exception {code:02d} "
                      f"({MODBUS_EXCEPTIONS.get(code, 'not in the Modbus specification')})")
            self.log.emit("error", f"gripper: {reason}")
            self._fail(cmd, reason)
            return
        ok = (isinstance(pdu, ReadInputRegistersResponse) and cmd.kind == "READ"
              and len(pdu.registers) == want.count) or (
            isinstance(pdu, WriteMultipleRegistersResponse) and cmd.kind == "WRITE"
            and (pdu.address, pdu.count) == (want.address, want.count))
        if not ok:
            self._problem(f"reply does not answer {cmd.kind} #{cmd.id} "
                          f"(function {want.function_code}): {shown}")
            return
        self._finish(cmd, pdu)

    def _status_of(self, seq: int, pdu) -> rq.RobotiqStatus:
        regs = rq.RegisterStatus.from_registers(pdu.registers)
        self._last_status = regs
        return rq.RobotiqStatus.from_registers(seq, regs, self.spec,
                                               requested_force_n=self._requested_force_n)

    # --- activation: the handshake ------------------------------------------------------
    def _handshake_request(self) -> PendingCommand:
        hello = PendingCommand(self._new_seq(), "ACTIVATE")
        self._hello_step = "status"
        self._track(hello)
        first = self._read_status(handshake=True)
        first.failed.connect(lambda why: self._activation_failed(hello, f"status read: {why}"))
        first.done.connect(lambda pdu: self._answered(hello, pdu))
        return hello

    def _answered(self, hello: PendingCommand, pdu) -> None:
        if hello.finished:
            return
        regs = rq.RegisterStatus.from_registers(pdu.registers)
        self._last_status = regs
        self._progress(f"the gripper answers ({regs.words()}); resetting, then activating "
                       "(the fingers move through their stroke: keep them clear)")
        hello.timer.start(round((self.settings.motion_timeout_s
                                 + self.settings.command_timeout_s) * 1000))
        self._hello_step = "reset"
        reset = self._write_request(rq.Request(), handshake=True)
        reset.failed.connect(lambda why: self._activation_failed(hello, f"reset: {why}"))
        act = self._write_request(rq.Request(rACT=1), handshake=True)
        act.failed.connect(lambda why: self._activation_failed(hello, f"rACT: {why}"))
        act.done.connect(lambda _p: self._start_watch(hello, "activation in progress"))

    def _progress(self, words: str) -> None:
        self.activation.emit(words)
        self.log.emit("info", f"gripper: {words}")

    def _activation_failed(self, hello: PendingCommand, why: str) -> None:
        if hello is self._hello and not hello.finished:
            self._drop(f"activation failed: {why}", retry=True)

    def _no_handshake_reason(self) -> str:
        if self._hello_step == "status":
            return (f"port {self._name} is open, but no gripper answered slave id "
                    f"{self._slave}'s status read within {self.settings.command_timeout_s:g} s "
                    "(is it powered, wired A/B the right way, and at this baud rate and id?)")
        last = self._last_status.words() if self._last_status else "no status"
        return (f"the activation did not complete (gSTA = 3) within "
                f"{self.settings.motion_timeout_s + self.settings.command_timeout_s:g} s "
                f"(last: {last})")

    # --- watching a motion or the activation --------------------------------------------
    def _start_watch(self, cmd: PendingCommand, step: str) -> None:
        if cmd.finished:
            return
        self._hello_step = step
        self._watched = cmd
        self._watch_timer.start()
        self._watch()

    @QtCore.Slot()
    def _watch(self) -> None:
        cmd = self._watched
        if cmd is None or cmd.finished:
            self._watch_timer.stop()
            self._watched = None
            return
        if self._watch_query is not None and not self._watch_query.finished:
            return
        q = self._read_status(handshake=cmd is self._hello)
        self._watch_query = q
        q.done.connect(lambda pdu: self._watched_status(cmd, q, pdu))

    def _watched_status(self, cmd: PendingCommand, q: PendingCommand, pdu) -> None:
        status = self._status_of(q.id, pdu)
        regs = status.registers
        if cmd.finished:
            return
        if cmd is self._hello:
            if regs.gFLT and regs.gFLT not in (0x05,):
                self._activation_failed(cmd, f"fault {rq.describe_fault(regs.gFLT)}")
            elif regs.activated:
                self._watch_timer.stop()
                self._watched = None
                self._progress("activation completed (gSTA = 3)")
                self._finish(cmd, status)
            elif f"gSTA={regs.gSTA}" not in self._hello_step:
                self._hello_step = f"activation in progress, gSTA={regs.gSTA}"
                self._progress(f"activating: {regs.words()}")
            return
        self.status_received.emit(status)
        if regs.gFLT:
            reason = (f"{cmd.kind} #{cmd.id} stopped by a gripper fault: "
                      f"gFLT {rq.describe_fault(regs.gFLT)}")
            self.log.emit("error", f"gripper: {reason}")
            self._watched = None
            self._fail(cmd, reason)
            return
        if regs.gPR != cmd.payload or regs.gOBJ == 0 or not regs.gGTO:
            return
        self._watch_timer.stop()
        self._watched = None
        words = rq.GOBJ[regs.gOBJ]
        self.log.emit("info", f"gripper: {cmd.kind} #{cmd.id} done: gOBJ={regs.gOBJ} ({words}), "
                              f"opening {status.opening_mm:.1f} mm")
        self._finish(cmd, status if cmd.kind == "CLOSE" else None)

    # --- commands -----------------------------------------------------------------------
    def _motion(self, kind: str, position: int, force_n: float) -> PendingCommand:
        cmd = PendingCommand(self._new_seq(), kind)
        if self._state != "connected":
            cmd.fail_soon(self.NOT_CONNECTED)
            return cmd
        try:
            speed = self.spec.speed_to_count(self.settings.finger_speed_mm_s)
            force = self.spec.force_to_count(force_n)
        except rq.RobotiqRangeError as exc:
            reason = f"{exc}; nothing sent"
            self.log.emit("error", f"gripper: {kind} #{cmd.id} refused: {reason}")
            cmd.fail_soon(reason)
            return cmd
        cmd.payload = position
        old = self._watched
        if old is not None and not old.finished and old is not self._hello:
            self._fail(old, f"{old.kind} #{old.id} superseded by {kind} #{cmd.id} (the "
                            "gripper goes to the newest request)")
        self._track(cmd)
        self._requested_force_n = float(force_n)
        write = self._write_request(rq.Request(rACT=1, rGTO=1, rPR=position, rSP=speed,
                                               rFR=force))
        write.done.connect(lambda _p: self._accepted(cmd))
        write.failed.connect(lambda why: self._write_failed(cmd, why))
        return cmd

    def _accepted(self, cmd: PendingCommand) -> None:
        if cmd.finished or cmd.state != PENDING:
            return
        cmd.mark_accepted()
        cmd.timer.start(round(self.settings.motion_timeout_s * 1000))
        self._start_watch(cmd, cmd.kind)

    def _write_failed(self, cmd: PendingCommand, why: str) -> None:
        if cmd.finished:
            return
        if "was lost" in why:  # the request may have been taken: the status will tell
            self.log.emit("warning", f"gripper: {cmd.kind} #{cmd.id}: {why}; watching the "
                                     "status to see whether the gripper took it")
            cmd.mark_accepted()
            cmd.timer.start(round(self.settings.motion_timeout_s * 1000))
            self._start_watch(cmd, cmd.kind)
            return
        self._fail(cmd, f"{cmd.kind} #{cmd.id}: {why}")

    def open_fingers(self) -> PendingCommand:
        """Open fully (rPR 0): ``accepted`` when the write is answered, ``done(None)``
        when the fingers are there (gOBJ 3) or stopped on something (gOBJ 1)."""
        return self._motion("OPEN", 0, default_force_n(self.settings))

    def close_fingers(self, force_n: float) -> PendingCommand:
        """Close fully (rPR 255) pressing with ``force_n`` newtons, in the model's range
        (refused with the range named, nothing sent, otherwise): ``done(Status)`` when
        the fingers stop, ``held`` from gOBJ 2."""
        return self._motion("CLOSE", 255, force_n)

    def query_status(self) -> PendingCommand:
        """Read the status registers: ``done(Status)``; also on ``status_received``."""
        cmd = PendingCommand(self._new_seq(), "STATUS")
        if self._state != "connected":
            cmd.fail_soon(self.NOT_CONNECTED)
            return cmd
        read = self._read_status()
        read.failed.connect(cmd.mark_failed)

        def got(pdu) -> None:
            status = self._status_of(cmd.id, pdu)
            if cmd.mark_done(status):
                self.status_received.emit(status)
        read.done.connect(got)
        return cmd

    def stop_fingers(self) -> PendingCommand:
        """rGTO = 0: the fingers stop where they are; ``done(None)`` when answered."""
        cmd = PendingCommand(self._new_seq(), "STOP")
        if self._state not in ("connected",):
            cmd.fail_soon(self.NOT_CONNECTED)
            return cmd
        write = self._write_request(rq.Request(rACT=1, rGTO=0, rPR=self._request.rPR,
                                               rSP=self._request.rSP, rFR=self._request.rFR))
        write.failed.connect(cmd.mark_failed)
        write.done.connect(lambda _p: self._stopped(cmd))
        return cmd

    def _stopped(self, stop: PendingCommand) -> None:
        """The fingers stopped: an OPEN or CLOSE being watched ends now, with the status
        after the stop (as the sentence gripper's DONE on STOP), so no wait is left."""
        stop.mark_done(None)
        cmd = self._watched
        if cmd is None or cmd.finished or cmd is self._hello:
            return
        self._watched = None
        self._watch_timer.stop()
        q = self.query_status()
        q.failed.connect(lambda why: self._fail(cmd, f"{cmd.kind} #{cmd.id} stopped; the "
                                                     f"status after it did not arrive: {why}"))
        q.done.connect(lambda st: self._finish(cmd, st if cmd.kind == "CLOSE" else None))
