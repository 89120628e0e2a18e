"""The simulated gripper microcontroller on a pseudo-terminal (:mod:`services.gripper.protocol`).

The host opens :attr:`GripperSim.port` (``/dev/pts/N``) as a serial port at 115200 8N1;
the slave side is put in raw mode so bytes pass unchanged. The simulator keeps the
slave open itself, so the host may close and reopen the port at will.

Model (all under the cell's lock):

* Fingers move at :data:`FINGER_SPEED_MM_S` between 0 and
  :data:`~services.sim.world.GRIPPER_MAX_OPENING_MM`; they close along the flange's x.
* ``CLOSE,<force>``: the fingers close; if an object is between them (see
  :meth:`GripperSim.object_between_fingers`) they stop at contact, at an opening equal
  to the object's extent along the closing axis, and the force rises with
  :data:`STIFFNESS_N_MM` per mm of squeeze at finger speed until it reaches the target:
  state ``HOLDING``, held = 1, and the object moves with the flange. With nothing
  between them they close to 0 with force 0: state ``EMPTY``. ``DONE`` follows.
* ``OPEN``: a held object is released at once (it drops straight onto the table); the
  fingers open fully; ``DONE`` follows.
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
import os
import select
import termios
import threading
import time
import tty

import numpy as np

from services.geometry import translation
from services.gripper import protocol as gp
from services.sim.world import GRIPPER_MAX_OPENING_MM, GRIPPER_TCP_MM, SceneObject

__all__ = ["GripperSim", "FINGER_SPEED_MM_S", "STIFFNESS_N_MM", "FOOTPRINT_TOLERANCE_MM"]

log = logging.getLogger("gripsight.sim.gripper")

FINGER_SPEED_MM_S = 50.0
STIFFNESS_N_MM = 3.0
FOOTPRINT_TOLERANCE_MM = 3.0
_STEP_S = 0.01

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


class GripperSim:
    """Gripper controller thread on a pseudo-terminal.

    Parameters
    ----------
    cell : services.sim.cell.Cell
        Gives ``lock`` and ``world`` (objects and the flange pose).
    """

    def __init__(self, cell) -> None:
        self._cell = cell
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave, termios.TCSANOW)
        os.set_blocking(self._master, False)
        self.port = os.ttyname(self._slave)
        self._framer = gp.SentenceFramer()
        self._quit = threading.Event()
        self._thread: threading.Thread | None = None
        self.dropped_bytes = 0
        self._muted = threading.Event()
        self.reset()

    @property
    def muted(self) -> bool:
        return self._muted.is_set()

    def set_muted(self, muted: bool) -> None:
        """Mute (as if the gripper lost power behind a live serial adapter: bytes from
        the host vanish, nothing is sent, the fingers stay where they are) or unmute."""
        if muted:
            self._muted.set()
        else:
            self._muted.clear()
        log.info("gripper %s", "muted" if muted else "answering again")

    # --- state -------------------------------------------------------------------------

    def reset(self) -> None:
        """Open, empty, no fault (called with the lock held, or before start)."""
        self.opening_mm = GRIPPER_MAX_OPENING_MM
        self.force_n = 0.0
        self.held: SceneObject | None = None
        self.fault = int(gp.Fault.NONE)
        self.state = "OPEN"
        self._target_force = 0.0
        self._contact: SceneObject | None = None
        self._motion_seq: int | None = None
        self._motion_type = ""

    def lose_object(self) -> None:
        """The held object was taken away (control port): fingers close on nothing."""
        self._end_motion(notify=False)
        self.held, self._contact = None, None
        self.opening_mm, self.force_n, self.state = 0.0, 0.0, "EMPTY"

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

    def object_between_fingers(self) -> SceneObject | None:
        """The table object the fingers would close on, if any (lock held).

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

    # --- life cycle --------------------------------------------------------------------

    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="sim-gripper", daemon=True)
        self._thread.start()
        log.info("gripper on %s", self.port)

    def stop(self) -> None:
        self._quit.set()
        if self._thread is not None:
            self._thread.join(2.0)
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def inject_to_host(self, data: bytes) -> None:
        """Write raw bytes towards the host, as line noise from the gripper would arrive."""
        self._write(bytes(data))

    def inject_to_gripper(self, data: bytes) -> None:
        """Process raw bytes as if the host had sent them."""
        self._receive(bytes(data))

    # --- I/O ---------------------------------------------------------------------------

    def _write(self, data: bytes) -> None:
        if self._muted.is_set():
            return
        try:
            n = os.write(self._master, data)
        except BlockingIOError:
            n = 0
        except OSError as exc:
            log.warning("gripper: write failed: %s", exc)
            return
        if n < len(data):
            self.dropped_bytes += len(data) - n
            log.warning("gripper: host not reading, %d bytes dropped", len(data) - n)

    def _send(self, msg) -> None:
        self._write(gp.encode(msg))

    def _loop(self) -> None:
        last = time.monotonic()
        while not self._quit.is_set():
            moving = self._motion_seq is not None
            try:
                ready, _, _ = select.select([self._master], [], [], _STEP_S if moving else 0.05)
            except (OSError, ValueError):
                break
            if ready:
                try:
                    data = os.read(self._master, 4096)
                except BlockingIOError:
                    data = b""
                except OSError as exc:
                    log.warning("gripper: read failed: %s", exc)
                    time.sleep(0.05)
                    data = b""
                if data and not self._muted.is_set():
                    self._receive(data)
            now = time.monotonic()
            if self._muted.is_set():
                last = now  # no power: the fingers do not move
                continue
            try:
                self._step(now - last)
            except Exception:  # the gripper thread must survive anything
                log.exception("gripper: model step failed")
            last = now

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
                if self.held is not None:
                    self._cell.world.release(self.held.name)
                    log.info("gripper: released %s", self.held.name)
                self.held, self._contact, self.force_n = None, None, 0.0
                self._begin(cmd.seq, "OPEN", "OPENING")
                reply = [gp.Ack(cmd.seq, "OPEN")]
            else:  # Close
                self._target_force = cmd.force_n
                self._begin(cmd.seq, "CLOSE", "CLOSING")
                if self.held is not None:
                    self._contact = self.held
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
                if self._contact is not None and self.force_n > 0 and self.held is None:
                    self._grasp(self._contact)
        self._motion_seq = None
        return out

    def _grasp(self, obj: SceneObject) -> None:
        self._cell.world.grasp(obj.name)
        self.held = obj
        log.info("gripper: holding %s at %.1f mm, %.1f N", obj.name, self.opening_mm, self.force_n)

    def _step(self, dt: float) -> None:
        if self._motion_seq is None or dt <= 0:
            return
        dt = min(dt, 0.1)
        out = []
        with self._cell.lock:
            if self._motion_seq is None:
                return
            travel = FINGER_SPEED_MM_S * dt
            if self._motion_type == "OPEN":
                self.opening_mm = min(GRIPPER_MAX_OPENING_MM, self.opening_mm + travel)
                if self.opening_mm >= GRIPPER_MAX_OPENING_MM:
                    out = self._end_motion(notify=True)
                    self.state = "OPEN"
            elif self._contact is None:
                obj = self.object_between_fingers()
                new_opening = self.opening_mm - travel
                if obj is not None:
                    extent = self.extent_along_fingers(obj, self._cell.world.T_base_flange[:3, 0])
                    if new_opening <= extent:
                        self.opening_mm, self._contact = extent, obj
                        log.info("gripper: contact with %s at %.1f mm", obj.name, extent)
                        return
                if new_opening <= 0.0:
                    self.opening_mm, self.force_n = 0.0, 0.0
                    out = self._end_motion(notify=True)
                    self.state = "EMPTY"
                else:
                    self.opening_mm = new_opening
            else:
                rate = STIFFNESS_N_MM * travel
                diff = self._target_force - self.force_n
                self.force_n += float(np.clip(diff, -rate, rate))
                if abs(self._target_force - self.force_n) < 1e-9:
                    self.force_n = self._target_force
                    if self.held is None:
                        self._grasp(self._contact)
                    out = self._end_motion(notify=True)
                    self.state = "HOLDING"
        for r in out:
            self._send(r)
