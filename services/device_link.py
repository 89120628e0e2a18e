"""What the robot and gripper links share: one request/reply link to a device.

:class:`DeviceLink` keeps the rules both links follow (``docs/protocols.md``) and leaves
the transport and the wire format to its subclasses
(:class:`services.robot.link.RobotLink` over a QTcpSocket,
:class:`services.gripper.link.GripperLink` over a QSerialPort):

* ``connected`` means the device answers: when the transport opens, the link sends a
  handshake request and is "connected" only when a reply of any kind comes back; with
  no reply in time it closes the transport and tries again with back-off;
* the back-off doubles from 0.2 s up to a limit and restarts once the device answered;
* on link loss every pending command fails at once with the reason, nothing is ever
  re-sent;
* a device that goes silent with the transport open (a request's reply time passes with
  not a byte received since it was sent) is a link loss too; a motion is first stopped,
  best effort;
* a motion not done in time fails and a stop is sent, because the device may still move;
* bytes that do not decode and replies that match no command are reported on
  ``protocol_error`` and ``log``; the link stays up. A late reply for a command that has
  ended is logged at info level.

Subclasses set the transport's QIODevice (``_io``: a QTcpSocket, a QSerialPort) and
implement how it opens and closes (``_attempt``, ``_transport_open``,
``_close_transport``), the replies (``_handle_item``), the handshake, poll and stop
requests, and the words of their messages.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable

from PySide6 import QtCore

from services.commands import ACCEPTED, CommandTable, PendingCommand

__all__ = ["DeviceLink", "FIRST_BACKOFF_S"]

FIRST_BACKOFF_S = 0.2
_SENT_KEPT = 50  # last writes kept for diagnostics


class DeviceLink(QtCore.QObject):
    """The shared core of a request/reply device link (abstract).

    Signals
    -------
    connected(), disconnected(str reason), state_changed(str),
    log(str level, str message), protocol_error(str)
    """

    connected = QtCore.Signal()
    disconnected = QtCore.Signal(str)
    state_changed = QtCore.Signal(str)
    log = QtCore.Signal(str, str)
    protocol_error = QtCore.Signal(str)

    #: Log prefix, failure reasons and the words for the far end, set by each subclass.
    DEVICE = "device"
    LINK_LOST = "device link lost"
    NOT_CONNECTED = "device link not connected"
    PEER = "the device"        # "the controller", "the gripper"
    TRANSPORT = "connection"   # what stays open when the device falls silent
    #: Command kinds that move something: a timeout on them sends a stop.
    MOTIONS: frozenset[str] = frozenset()

    def __init__(self, settings, *, retired_kept: int, framer,
                 encode: Callable[[object], bytes], encode_error: type[Exception],
                 poll_hz: float | None, parent: QtCore.QObject | None = None) -> None:
        super().__init__(parent)
        self.settings = settings
        self._state = "disconnected"
        self._want = False
        self._backoff = FIRST_BACKOFF_S
        self._pending = CommandTable(retired_kept)
        self._framer = framer
        self._encode = encode
        self._encode_error = encode_error
        self._io: QtCore.QIODevice | None = None  # the transport, set by the subclass
        self._poll_cmd: PendingCommand | None = None
        self._hello: PendingCommand | None = None  # the handshake request, while it runs
        self._sent: list[bytes] = []  # last writes, newest last (diagnostics)
        self._retry_reason = ""

        self._retry_timer = QtCore.QTimer(self)
        self._retry_timer.setSingleShot(True)
        self._retry_timer.timeout.connect(self._attempt)
        self._poll_timer = QtCore.QTimer(self)
        self._poll_timer.timeout.connect(self._poll)
        self._poll_hz = 0.0
        self._set_polling(poll_hz)

    # --- to be provided by the subclass -----------------------------------------------
    def _attempt(self) -> None:
        """Open the transport (state "connecting"); call :meth:`_begin_handshake` once open."""
        raise NotImplementedError

    def _transport_open(self) -> bool:
        raise NotImplementedError

    def _close_transport(self) -> None:
        raise NotImplementedError

    def _handle_item(self, item: bytes) -> None:
        """One framed line or sentence from the device."""
        raise NotImplementedError

    def _handshake_request(self) -> PendingCommand:
        """Send the handshake's request (with ``_send(..., handshake=True)``)."""
        raise NotImplementedError

    def _poll_request(self) -> PendingCommand:
        raise NotImplementedError

    def _send_stop(self) -> PendingCommand:
        raise NotImplementedError

    def _where(self) -> str:
        """What the link is connected to, for messages (``host:port``, a port name)."""
        raise NotImplementedError

    def _retry_words(self) -> str:
        """How a retry is announced: ``"reconnecting to h:p"``, ``"re-opening"``."""
        raise NotImplementedError

    def _retry_max_s(self) -> float:
        raise NotImplementedError

    def _no_handshake_reason(self) -> str:
        raise NotImplementedError

    def _motion_timeout_reason(self, cmd: PendingCommand) -> str:
        raise NotImplementedError

    # --- state --------------------------------------------------------------------------
    @property
    def state(self) -> str:
        """``"disconnected"``, ``"connecting"`` (the transport is not open yet, or the
        device has not answered the handshake) or ``"connected"`` (the device answers)."""
        return self._state

    @property
    def pending_count(self) -> int:
        return len(self._pending)

    @property
    def retry_reason(self) -> str:
        """Why the last attempt did not end connected ("" once the device has answered):
        what the console shows beside a link that is not connected."""
        return self._retry_reason

    def _set_state(self, state: str) -> None:
        if state != self._state:
            self._state = state
            self.state_changed.emit(state)

    def _set_polling(self, hz: float | None) -> None:
        self._poll_hz = float(hz or 0.0)
        if self._poll_hz > 0:
            self._poll_timer.setInterval(max(1, round(1000.0 / self._poll_hz)))
            if self._state == "connected":
                self._poll_timer.start()
        else:
            self._poll_timer.stop()

    def _in_use(self) -> bool:
        """Connected, or open with the handshake running."""
        return self._state == "connected" or self._transport_open()

    def _schedule_retry(self, why: str) -> None:
        if not self._want:
            return
        delay = self._backoff
        self._retry_reason = why
        self._backoff = min(self._backoff * 2.0, self._retry_max_s())
        self.log.emit("warning", f"{self.DEVICE}: {why}; {self._retry_words()} in {delay:g} s")
        self._retry_timer.start(round(delay * 1000))

    # --- handshake ----------------------------------------------------------------------
    def _begin_handshake(self) -> None:
        """The transport is open: ask; the link is connected when the device answers."""
        self._pending.heard()
        hello = self._handshake_request()
        self._hello = hello
        hello.done.connect(lambda _result: self._handshake_over(hello, None))
        hello.failed.connect(lambda reason: self._handshake_over(hello, reason))

    def _handshake_over(self, hello: PendingCommand, refusal: str | None) -> None:
        """The handshake request ended: a reply of any kind means the device answers."""
        if hello is not self._hello:
            return
        self._hello = None
        if self._state != "connecting" or not self._transport_open():
            return  # ended by a loss or a close, which reported it
        self._backoff = FIRST_BACKOFF_S
        self._retry_reason = ""
        self._set_state("connected")
        if refusal is None:
            self.log.emit("info", f"{self.DEVICE}: connected to {self._where()} "
                                  "(the device answers)")
        else:
            self.log.emit("warning", f"{self.DEVICE}: connected to {self._where()}, but the "
                          f"handshake's {hello.kind} was answered with an error: {refusal}")
        self.connected.emit()
        if self._poll_hz > 0 and self._state == "connected":
            self._poll_timer.start()

    # --- loss ---------------------------------------------------------------------------
    def _drop(self, reason: str, *, retry: bool) -> None:
        """The link is gone: fail everything pending with ``reason``, report, retry."""
        was_connected = self._state == "connected"
        self._poll_timer.stop()
        self._set_state("disconnected")
        for cmd in self._pending.drain():
            cmd.mark_failed(reason)
        self._poll_cmd = None
        self._close_transport()
        if was_connected:
            self.log.emit("error" if retry else "info", f"{self.DEVICE}: {reason}")
            self.disconnected.emit(reason)
        if retry:
            self._schedule_retry(reason)

    def _lost(self, reason: str) -> None:
        if self._in_use():
            self._drop(reason, retry=True)

    # --- commands -----------------------------------------------------------------------
    def _send(self, cmd: PendingCommand, msg, *, handshake: bool = False) -> PendingCommand:
        if self._state != "connected" and not (handshake and self._transport_open()):
            cmd.fail_soon(self.NOT_CONNECTED)
            return cmd
        try:
            data = self._encode(msg)
        except self._encode_error as exc:
            cmd.fail_soon(f"cannot encode {cmd.kind}: {exc}")
            return cmd
        self._track(cmd)
        self._sent = (self._sent + [data])[-_SENT_KEPT:]
        self._io.write(data)
        self._io.flush()
        return cmd

    def _track(self, cmd: PendingCommand, timeout_s: float | None = None,
               on_timeout: Callable[[PendingCommand], object] | None = None) -> None:
        """Put ``cmd`` in flight: in the table, its reply time running (``_send`` does
        this; a command made of several requests, or sent on another channel, tracks
        itself with it). ``timeout_s`` defaults to the settings' command timeout,
        ``on_timeout`` to the shared :meth:`_timed_out`."""
        self._pending.add(cmd)
        # a weak reference: the timer belongs to the command, a strong one would be a
        # cycle through C++ that Python's collector cannot see
        ref = weakref.ref(cmd)
        if on_timeout is None:
            cmd.timer.timeout.connect(lambda: self._timed_out(ref()))
        else:
            cmd.timer.timeout.connect(lambda: (c := ref()) is not None and on_timeout(c))
        limit = self.settings.command_timeout_s if timeout_s is None else timeout_s
        cmd.timer.start(round(limit * 1000))

    def _finish(self, cmd: PendingCommand, result: object) -> None:
        self._pending.release(cmd)
        cmd.mark_done(result)

    def _fail(self, cmd: PendingCommand, reason: str) -> None:
        self._pending.release(cmd)
        cmd.mark_failed(reason)

    def _timed_out(self, cmd: PendingCommand | None) -> None:
        if cmd is None or self._pending.get(cmd.id) is not cmd:
            return
        motion = cmd.kind in self.MOTIONS
        if cmd is self._hello:
            self._drop(self._no_handshake_reason(), retry=True)
            return
        if motion and cmd.state == ACCEPTED:
            reason = self._motion_timeout_reason(cmd)
        elif self._pending.unheard_since_sent(cmd):
            # not a byte since this request went out: the device (or the wire to it) has
            # gone silent with the transport open. Say the link is lost, so nothing waits
            # on it, and connect again.
            if motion:
                self.log.emit("warning", f"{self.DEVICE}: sending STOP (best effort) after "
                                         f"{cmd.kind} #{cmd.id} got no reply")
                self._send_stop()
            self._drop(f"{self.LINK_LOST} (no reply from {self.PEER} for "
                       f"{self.settings.command_timeout_s:g} s; the {self.TRANSPORT} is open "
                       "but silent)", retry=True)
            return
        else:
            reason = (f"no reply to {cmd.kind} #{cmd.id} within "
                      f"{self.settings.command_timeout_s:g} s")
        self.log.emit("error", f"{self.DEVICE}: {reason}")
        self._fail(cmd, reason)
        if motion:
            # the device may be moving on a motion we no longer track: stop it
            self.log.emit("warning", f"{self.DEVICE}: sending STOP after {cmd.kind} "
                                     f"#{cmd.id} timed out")
            self._send_stop()

    @QtCore.Slot()
    def _poll(self) -> None:
        if self._state == "connected" and (self._poll_cmd is None or self._poll_cmd.finished):
            self._poll_cmd = self._poll_request()

    # --- replies ------------------------------------------------------------------------
    def _problem(self, message: str) -> None:
        self.protocol_error.emit(message)
        self.log.emit("warning", f"{self.DEVICE}: {message}")

    @QtCore.Slot()
    def _on_ready_read(self) -> None:
        data = bytes(self._io.readAll().data())
        if data:
            self._pending.heard()
        for item in self._framer.feed(data):
            if isinstance(item, Exception):
                self._problem(self._skipped_words(item))
            else:
                self._handle_item(item)

    def _skipped_words(self, error: Exception) -> str:
        return f"bytes from the {self.DEVICE} skipped: {error}"

    def _command_for(self, cid: int, shown: str, *, unknown: Callable[[], str]) -> \
            PendingCommand | None:
        """The pending command a reply names, or None after reporting a late reply (info)
        or one for no command we know (``unknown()`` gives the problem's words)."""
        cmd = self._pending.get(cid)
        if cmd is not None:
            return cmd
        if (late := self._pending.retired_kind(cid)) is not None:
            self.log.emit("info", f"{self.DEVICE}: late reply for {late} #{cid}, which had "
                                  f"already ended, ignored: {shown!r}")
        else:
            self._problem(unknown())
        return None
