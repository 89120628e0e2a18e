"""The console's link to the gripper microcontroller: NMEA-style sentences over QSerialPort.

    [caller] --open/close/status/stop--> PendingCommand --$...*HH--> [gripper]
    [gripper] --$ACK/$DONE/$STA/$NAK--> SentenceFramer --> decode_reply --> PendingCommand

115200 baud (the settings' ``baud``), 8 data bits, no parity, 1 stop bit, no flow
control. Sequence numbers run 1..65535 and wrap, skipping any still pending. Garbage,
truncated sentences and bad checksums from the device are reported on
``protocol_error`` and ``log``; the link stays up. If the port errors or disappears,
every pending command fails with "gripper link lost" and the port is re-opened with
back-off. A gripper that goes silent behind an open port (a command's reply time passes
with not a byte received since it was sent) is a lost link too. Nothing is ever re-sent.

"connected" means the gripper answers: an open port says nothing about what is behind
it (a USB adapter opens with no gripper on its cable), so after opening the port the
link asks for a status (the handshake) and says "connected" only when a reply comes. A
port with no answer behind it leaves the link "connecting", with a warning, and the port
is re-opened with back-off.
"""

from __future__ import annotations

import math
from typing import Any, Protocol, runtime_checkable

from PySide6 import QtCore, QtSerialPort

from services.commands import PENDING, PendingCommand
from services.device_link import FIRST_BACKOFF_S, DeviceLink
from services.gripper import protocol as gp
from services.settings import GripperSettings

__all__ = ["GripperLinkLike", "GripperLink", "NOT_CONNECTED", "LINK_LOST", "LINK_CLOSED"]

NOT_CONNECTED = "gripper link not connected"
LINK_LOST = "gripper link lost"
LINK_CLOSED = "gripper link closed"
_RETIRED_KEPT = 256

_SP = QtSerialPort.QSerialPort
# Errors after which the port is no use any more: close it, fail what is pending, re-open.
_FATAL = {_SP.SerialPortError.ResourceError, _SP.SerialPortError.ReadError,
          _SP.SerialPortError.WriteError, _SP.SerialPortError.DeviceNotFoundError,
          _SP.SerialPortError.PermissionError, _SP.SerialPortError.UnknownError}


@runtime_checkable
class GripperLinkLike(Protocol):
    """What the pick sequence and the app need from a gripper link."""

    connected: Any        # Signal()
    disconnected: Any     # Signal(str)
    state_changed: Any    # Signal(str)
    status_received: Any  # Signal(object)  gripper.protocol.Status
    log: Any              # Signal(str, str)
    protocol_error: Any   # Signal(str)

    @property
    def state(self) -> str: ...

    def open_port(self, name: str) -> None: ...

    def close(self) -> None: ...

    def open_fingers(self) -> PendingCommand: ...

    def close_fingers(self, force_n: float) -> PendingCommand: ...

    def query_status(self) -> PendingCommand: ...

    def stop_fingers(self) -> PendingCommand: ...


def _describe_nak(rep: gp.Nak) -> str:
    try:
        name = gp.NakCode(rep.code).name
    except ValueError:
        name = "code not in the manual"
    return f"NAK {rep.seq} {rep.code} ({name}) {rep.text}".rstrip()


class GripperLink(DeviceLink):
    """Gripper link over a serial port (a real RS-232 device or the simulator's pty).

    Parameters
    ----------
    settings : GripperSettings
        Baud rate and timeouts.
    poll_status_hz : float or None, keyword-only
        Ask for a status this often while connected (``status_received``); None or 0
        disables polling.
    reopen_max_s : float, keyword-only
        Longest wait between attempts to re-open a lost port.
    parent : QObject, optional

    Signals
    -------
    connected(), disconnected(str reason), state_changed(str),
    status_received(object Status), log(str level, str message), protocol_error(str)
    """

    status_received = QtCore.Signal(object)

    DEVICE = "gripper"
    LINK_LOST = LINK_LOST
    NOT_CONNECTED = NOT_CONNECTED
    PEER = "the gripper"
    TRANSPORT = "port"
    MOTIONS = frozenset({"OPEN", "CLOSE"})

    def __init__(self, settings: GripperSettings, *, poll_status_hz: float | None = 10.0,
                 reopen_max_s: float = 5.0, parent: QtCore.QObject | None = None) -> None:
        framer, encode, encode_error = self._codec()
        super().__init__(settings, retired_kept=_RETIRED_KEPT, framer=framer, encode=encode,
                         encode_error=encode_error, poll_hz=poll_status_hz, parent=parent)
        self.reopen_max_s = float(reopen_max_s)
        self._name: str | None = None
        self._next_seq = 1

        self._port = self._io = _SP(self)
        self._port.readyRead.connect(self._on_ready_read)
        self._port.errorOccurred.connect(self._on_port_error)

    def _codec(self) -> tuple:
        """(framer, encode, encode error type) of the wire format: the sentences here;
        another protocol over the same serial port overrides it."""
        return gp.SentenceFramer(), gp.encode, gp.GripperProtocolError

    # --- port ---------------------------------------------------------------------------
    @property
    def port_name(self) -> str | None:
        return self._name

    @property
    def sent_sentences(self) -> list[bytes]:
        """The last sentences written (up to 50), newest last (diagnostics)."""
        return list(self._sent)

    def open_port(self, name: str) -> None:
        """Open serial device ``name`` and keep re-opening it until :meth:`close`."""
        if not name:
            raise ValueError("gripper serial port name is empty")
        if self._state != "disconnected":
            self._drop(f"{LINK_LOST} (switching to {name})", retry=False)
        self._name = str(name)
        self._want = True
        self._backoff = FIRST_BACKOFF_S
        self._attempt()

    def close(self) -> None:
        """Close the port and stop re-opening; pending commands fail "gripper link closed"."""
        self._want = False
        self._retry_timer.stop()
        if self._state != "disconnected":
            self._drop(LINK_CLOSED, retry=False)
        if self._port.isOpen():
            self._port.close()

    def set_status_polling(self, hz: float | None) -> None:
        """Ask for a status ``hz`` times a second while connected; None or 0 stops it."""
        self._set_polling(hz)

    @QtCore.Slot()
    def _attempt(self) -> None:
        if not self._want or self._name is None:
            return
        if self._port.isOpen():
            self._port.close()
        self._framer.clear()
        self._set_state("connecting")
        p = self._port
        p.setPortName(self._name)
        p.setBaudRate(int(self.settings.baud))
        p.setDataBits(_SP.DataBits.Data8)
        p.setParity(_SP.Parity.NoParity)
        p.setStopBits(_SP.StopBits.OneStop)
        p.setFlowControl(_SP.FlowControl.NoFlowControl)
        if not p.open(QtCore.QIODevice.OpenModeFlag.ReadWrite):
            why = p.errorString()
            self._set_state("disconnected")
            self._schedule_retry(f"cannot open {self._name} ({why})")
            return
        p.clear()  # drop whatever a previous session left in the buffers
        self.log.emit("info", f"gripper: port {self._name} open "
                      f"({self.settings.baud} 8N1, no flow control); asking for a status")
        self._begin_handshake()

    @QtCore.Slot(_SP.SerialPortError)
    def _on_port_error(self, error) -> None:
        if error == _SP.SerialPortError.NoError or not self._in_use():
            return
        why = self._port.errorString()
        if error in _FATAL:
            # leave the error handler before closing the port under Qt's feet
            QtCore.QTimer.singleShot(0, self, lambda: self._lost(f"{LINK_LOST} ({why})"))
        else:
            self.log.emit("warning", f"gripper: serial port error ({why})")

    # --- the transport and the words, for DeviceLink ------------------------------------
    def _transport_open(self) -> bool:
        return self._port.isOpen()

    def _close_transport(self) -> None:
        if self._port.isOpen():
            self._port.close()

    def _handshake_request(self) -> PendingCommand:
        seq = self._new_seq()
        return self._send(PendingCommand(seq, "STATUS"), gp.QueryStatus(seq), handshake=True)

    def _poll_request(self) -> PendingCommand:
        return self.query_status()

    def _send_stop(self) -> PendingCommand:
        return self.stop_fingers()

    def _where(self) -> str:
        return str(self._name)

    def _retry_words(self) -> str:
        return "re-opening"

    def _retry_max_s(self) -> float:
        return self.reopen_max_s

    def _no_handshake_reason(self) -> str:
        return (f"port {self._name} is open, but no gripper answered the handshake's STATUS "
                f"within {self.settings.command_timeout_s:g} s (is it powered and connected?)")

    def _motion_timeout_reason(self, cmd: PendingCommand) -> str:
        return (f"{cmd.kind} #{cmd.id}: fingers not done within "
                f"{self.settings.motion_timeout_s:g} s")

    # --- commands -----------------------------------------------------------------------
    def open_fingers(self) -> PendingCommand:
        """Open fully: ``accepted`` on ACK, ``done(None)`` on DONE."""
        seq = self._new_seq()
        return self._send(PendingCommand(seq, "OPEN"), gp.Open(seq))

    def close_fingers(self, force_n: float) -> PendingCommand:
        """Close until the fingers press with ``force_n`` newtons, in (0, 40].

        ``accepted`` on ACK; on DONE the link asks for a status and finishes with it:
        ``done(Status)`` (``held`` tells whether something is between the fingers).
        A force out of range fails at once and nothing is sent.
        """
        seq = self._new_seq()
        cmd = PendingCommand(seq, "CLOSE")
        try:
            f = float(force_n)
        except (TypeError, ValueError):
            f = math.nan
        if not (math.isfinite(f) and 0.0 < f <= gp.MAX_FORCE_N):
            reason = (f"close force must be in (0, {gp.MAX_FORCE_N:g}] N, got {force_n!r}; "
                      "nothing sent")
            self.log.emit("error", f"gripper: CLOSE #{seq} refused: {reason}")
            cmd.fail_soon(reason)
            return cmd
        return self._send(cmd, gp.Close(seq, f))

    def query_status(self) -> PendingCommand:
        """Ask for a status: ``done(Status)``; every status also goes to ``status_received``."""
        seq = self._new_seq()
        return self._send(PendingCommand(seq, "STATUS"), gp.QueryStatus(seq))

    def stop_fingers(self) -> PendingCommand:
        """Stop the fingers where they are: ``done(None)`` on ACK."""
        seq = self._new_seq()
        return self._send(PendingCommand(seq, "STOP"), gp.StopFingers(seq))

    def _new_seq(self) -> int:
        for _ in range(gp.MAX_SEQ):
            seq = self._next_seq
            self._next_seq = seq % gp.MAX_SEQ + 1
            if seq not in self._pending:
                return seq
        raise RuntimeError("all 65535 gripper sequence numbers are pending")

    # --- replies ------------------------------------------------------------------------
    def _handle_item(self, sentence: bytes) -> None:
        try:
            rep = gp.decode_reply(sentence)
        except gp.GripperProtocolError as exc:
            self._problem(f"bad sentence from the gripper: {exc}")
            return
        shown = sentence.decode("ascii", "backslashreplace")
        cmd = self._command_for(
            rep.seq, shown,
            unknown=lambda: f"reply for unknown sequence number {rep.seq}: {shown!r}")
        if cmd is None:
            return
        if isinstance(rep, gp.Nak):
            reason = f"gripper refused {cmd.kind} #{cmd.id}: {_describe_nak(rep)}"
            self.log.emit("error", f"gripper: {reason}")
            self._fail(cmd, reason)
            return
        if isinstance(rep, gp.Status):
            if cmd.kind != "STATUS":
                self._problem(f"status for {cmd.kind} #{cmd.id}, which asked for none: {shown!r}")
                return
            self._finish(cmd, rep)
            self.status_received.emit(rep)
            return
        if rep.command != cmd.kind:
            self._problem(f"{type(rep).__name__.upper()} names {rep.command} but #{cmd.id} "
                          f"is {cmd.kind}: {shown!r}")
            return
        if isinstance(rep, gp.Ack):
            if cmd.state != PENDING:
                self._problem(f"second ACK for {cmd.kind} #{cmd.id}: {shown!r}")
            elif cmd.kind in ("OPEN", "CLOSE"):
                cmd.mark_accepted()
                cmd.timer.start(round(self.settings.motion_timeout_s * 1000))
            else:  # STOP: done when acknowledged
                cmd.mark_accepted()
                self._finish(cmd, None)
            return
        # MotionDone
        if cmd.kind == "OPEN":
            cmd.mark_accepted()
            self._finish(cmd, None)
        elif cmd.kind == "CLOSE":
            cmd.mark_accepted()
            self._pending.release(cmd)
            self._finish_close_with_status(cmd)
        else:
            self._problem(f"DONE for {cmd.kind} #{cmd.id}, which is not a motion: {shown!r}")

    def _finish_close_with_status(self, close: PendingCommand) -> None:
        query = self.query_status()
        query.done.connect(close.mark_done)
        query.failed.connect(lambda why: close.mark_failed(
            f"CLOSE #{close.id} finished, but the status after it did not arrive: {why}"))
        close.timer.stop()
