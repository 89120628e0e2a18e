"""The simulated gripper microcontroller on a pseudo-terminal (:mod:`services.gripper.protocol`).

The host opens :attr:`GripperSim.port` (``/dev/pts/N``) as a serial port at 115200 8N1;
the slave side is put in raw mode so bytes pass unchanged. The simulator keeps the
slave open itself, so the host may close and reopen the port at will.

Model (all under the cell's lock): the fingers, force and object physics of
:class:`services.sim.fingers.Fingers`, shared with the simulated Robotiq, driven so:

* ``CLOSE,<force>``: the fingers close towards 0 at :data:`FINGER_SPEED_MM_S`; on an
  object they stop at contact and press until ``<force>``: state ``HOLDING``, held = 1.
  With nothing between them they close to 0 with force 0: state ``EMPTY``. ``DONE``
  follows.
* ``OPEN``: a held object is released at once; the fingers open fully; ``DONE`` follows.
* ``STOP``: the fingers stop where they are (state ``STOPPED``); an interrupted
  ``OPEN``/``CLOSE`` gets its ``DONE`` now, so the host's wait ends; ``STA`` tells
  how it ended. Squeezed but not at target force counts as held.
* ``OPEN``/``CLOSE`` while the fingers move: ``NAK 20`` (busy). In a fault (set from the
  control port): ``NAK 30`` until the fault is cleared.
* Errors: bad checksum ``NAK 10``, malformed or line noise ``NAK 11``, unknown type
  ``NAK 12``, bad field ``NAK 13``; the seq is echoed when it can be read, else 0.
"""

from __future__ import annotations

import logging

from services.gripper import protocol as gp
from services.sim.fingers import FINGER_SPEED_MM_S, FOOTPRINT_TOLERANCE_MM, STIFFNESS_N_MM, Fingers
from services.sim.pty_device import PtyDevice
from services.sim.world import SceneObject

__all__ = ["GripperSim", "FINGER_SPEED_MM_S", "STIFFNESS_N_MM", "FOOTPRINT_TOLERANCE_MM"]

log = logging.getLogger("gripsight.sim.gripper")

_NAK_OF = {gp.ChecksumError: gp.NakCode.CHECKSUM, gp.MalformedSentence: gp.NakCode.MALFORMED,
           gp.SentenceTooLong: gp.NakCode.MALFORMED, gp.UnknownSentence: gp.NakCode.UNKNOWN,
           gp.BadField: gp.NakCode.BAD_ARGUMENT}


def _salvage_seq(sentence: bytes) -> int:
    """The sequence number of a bad sentence when it can be read, else 0."""
    body = sentence.lstrip(b"$").split(b"*", 1)[0]
    parts = body.split(b",")
    if len(parts) >= 2 and parts[1].isdigit() and len(parts[1]) <= 5 and int(parts[1]) <= gp.MAX_SEQ:
        return int(parts[1])
    return 0


def _nak_text(text: str) -> str:
    clean = "".join(c for c in text if 32 <= ord(c) < 127 and c not in "$*,")
    return clean[:48]


class GripperSim(PtyDevice):
    """Gripper controller thread on a pseudo-terminal.

    Parameters
    ----------
    cell : services.sim.cell.Cell
        Gives ``lock`` and ``world`` (objects and the flange pose).
    """

    def __init__(self, cell) -> None:
        super().__init__("gripper")
        self._cell = cell
        self._framer = gp.SentenceFramer()
        self.fingers = Fingers(cell)
        self.reset()

    # --- state -------------------------------------------------------------------------

    def reset(self) -> None:
        """Open, empty, no fault (called with the lock held, or before start)."""
        self.fingers.reset()
        self.fault = int(gp.Fault.NONE)
        self.state = "OPEN"
        self._motion_seq: int | None = None
        self._motion_type = ""

    @property
    def opening_mm(self) -> float:
        return self.fingers.opening_mm

    @property
    def force_n(self) -> float:
        return self.fingers.force_n

    @property
    def held(self) -> SceneObject | None:
        return self.fingers.held

    def lose_object(self) -> None:
        """The held object was taken away (control port): fingers close on nothing."""
        self._end_motion(notify=False)
        self.fingers.lose_object()
        self.state = "EMPTY"

    def status(self) -> dict:
        return {"opening_mm": round(self.opening_mm, 3), "force_n": round(self.force_n, 3),
                "held": self.held is not None, "held_object": self.held.name if self.held else None,
                "state": self.state, "fault": self.fault}

    def set_fault(self, fault: int) -> None:
        """Enter a fault (1..3) or clear it (0); lock held."""
        fault = int(fault)
        if fault not in [int(f) for f in gp.Fault]:
            raise ValueError(f"fault must be one of {[int(f) for f in gp.Fault]}, got {fault}")
        self.fault = fault
        if fault:
            for r in self._end_motion(notify=True):
                self._send(r)  # non-blocking write: safe under the lock
            self.state = "FAULT"
        elif self.state == "FAULT":
            self.state = "STOPPED"

    # --- I/O ---------------------------------------------------------------------------

    def _moving(self) -> bool:
        return self._motion_seq is not None

    def _send(self, msg) -> None:
        self._write(gp.encode(msg))

    def _receive(self, data: bytes) -> None:
        for item in self._framer.feed(data):
            try:
                if isinstance(item, gp.GripperProtocolError):
                    self._refuse(item)
                else:
                    self._handle(item)
            except Exception as exc:
                log.exception("gripper: internal error on %r", item)
                self._send(gp.Nak(0, gp.NakCode.MALFORMED, _nak_text(f"internal {exc}")))

    def _refuse(self, exc: gp.GripperProtocolError) -> None:
        code = _NAK_OF.get(type(exc), gp.NakCode.MALFORMED)
        seq = _salvage_seq(exc.sentence) if exc.sentence.startswith(b"$") else 0
        log.warning("gripper: NAK %d seq %d: %s", int(code), seq, exc)
        self._send(gp.Nak(seq, code, _nak_text(str(exc).split(":")[0])))

    def _handle(self, sentence: bytes) -> None:
        try:
            cmd = gp.decode_command(sentence)
        except gp.GripperProtocolError as exc:
            self._refuse(exc)
            return
        log.info("gripper: %r", cmd)
        with self._cell.lock:
            if isinstance(cmd, gp.QueryStatus):
                reply = [gp.Status(cmd.seq, self.opening_mm, self.force_n, self.held is not None,
                                   self.fault, self.state)]
            elif isinstance(cmd, gp.StopFingers):
                reply = [gp.Ack(cmd.seq, "STOP")] + self._end_motion(notify=True, stop=True)
            elif self.fault:
                reply = [gp.Nak(cmd.seq, gp.NakCode.FAULT, f"fault {self.fault}; clear it first")]
            elif self._motion_seq is not None:
                reply = [gp.Nak(cmd.seq, gp.NakCode.BUSY,
                                f"{self._motion_type} {self._motion_seq} running; STOP first")]
            elif isinstance(cmd, gp.Open):
                self.fingers.release()
                self.fingers.begin(self.fingers.stroke_mm, speed_mm_s=FINGER_SPEED_MM_S)
                self._begin(cmd.seq, "OPEN", "OPENING")
                reply = [gp.Ack(cmd.seq, "OPEN")]
            else:  # Close
                self.fingers.begin(0.0, speed_mm_s=FINGER_SPEED_MM_S, force_n=cmd.force_n)
                self._begin(cmd.seq, "CLOSE", "CLOSING")
                reply = [gp.Ack(cmd.seq, "CLOSE")]
        for r in reply:
            self._send(r)

    # --- the finger model --------------------------------------------------------------

    def _begin(self, seq: int, kind: str, state: str) -> None:
        self._motion_seq, self._motion_type, self.state = seq, kind, state

    def _end_motion(self, *, notify: bool, stop: bool = False) -> list:
        """Finish the running motion; returns the DONE to send (lock held)."""
        out = []
        if self._motion_seq is not None:
            if notify:
                out.append(gp.MotionDone(self._motion_seq, self._motion_type))
            if stop:
                self.state = "STOPPED"
                self.fingers.stop()
            else:
                self.fingers.moving = False
        self._motion_seq = None
        return out

    def _step(self, dt: float) -> None:
        if self._motion_seq is None or dt <= 0:
            return
        out = []
        with self._cell.lock:
            if self._motion_seq is None:
                return
            ended = self.fingers.step(dt)
            if ended is not None:
                out = self._end_motion(notify=True)
                if self._motion_type == "OPEN":
                    self.state = "OPEN"
                else:
                    self.state = "HOLDING" if ended == "gripped" else "EMPTY"
        for r in out:
            self._send(r)
