"""The console's link to the robot controller: the line protocol over a QTcpSocket.

    [caller] --move_linear/get_pose/stop/ping--> PendingCommand --bytes--> [controller]
    [controller] --OK/DONE/ERR--> LineFramer --> decode_reply --> PendingCommand signals

The link only moves bytes and times things out; encoding is
:mod:`services.robot.protocol`, the motion check :mod:`services.robot.safety`.

Rules it keeps (see ``docs/protocols.md``):

* "connected" means the controller answers: after the TCP connection opens, the link
  asks for the pose (the handshake) and says "connected" only when a reply comes; a
  controller that accepts the connection and stays silent leaves the link "connecting",
  with a warning, and the link tries again with back-off;
* every command has a fresh id, unique for the life of the link object (never reused,
  not even across reconnects);
* a motion target is checked before anything is written; a refused one is never sent;
* on link loss every pending command fails at once with "robot link lost", the link
  reconnects with exponential back-off, and nothing is ever re-sent;
* a controller that goes silent with the connection open (a request's reply time passes
  with not a byte received since it was sent) is a link loss too;
* a motion not done in time fails and a STOP is sent, because the arm may still move;
* replies that match no command and malformed lines are reported on ``protocol_error``
  and ``log``; the link stays up.
"""

from __future__ import annotations

import time
from typing import Any, Protocol, runtime_checkable

from PySide6 import QtCore, QtNetwork

from services.commands import ACCEPTED, PENDING, CommandTable, PendingCommand
from services.geometry import Pose
from services.robot import protocol as rp
from services.robot.safety import UnsafeTarget, check_target
from services.settings import RobotSettings

__all__ = ["RobotLinkLike", "RobotLink", "NOT_CONNECTED", "LINK_LOST", "LINK_CLOSED"]

NOT_CONNECTED = "robot link not connected"
LINK_LOST = "robot link lost"
LINK_CLOSED = "robot link closed"
_FIRST_BACKOFF_S = 0.2
_RETIRED_KEPT = 512  # ids remembered after they ended, to tell late replies from strangers


@runtime_checkable
class RobotLinkLike(Protocol):
    """What the pick sequence and the app need from a robot link."""

    connected: Any       # Signal()
    disconnected: Any    # Signal(str)
    state_changed: Any   # Signal(str)
    pose_received: Any   # Signal(object)  Pose
    log: Any             # Signal(str, str)  level, message
    protocol_error: Any  # Signal(str)

    @property
    def state(self) -> str: ...

    def connect_to(self, host: str, port: int) -> None: ...

    def close(self) -> None: ...

    def move_linear(self, pose: Pose, speed_mm_s: float) -> PendingCommand: ...

    def get_pose(self) -> PendingCommand: ...

    def stop(self) -> PendingCommand: ...

    def ping(self) -> PendingCommand: ...


def _describe_error(rep: rp.Error) -> str:
    try:
        name = rp.ErrorCode(rep.code).name
    except ValueError:
        name = "code not in the manual"
    return f"ERR {rep.id} {rep.code} ({name}) {rep.text}".rstrip()


class RobotLink(QtCore.QObject):
    """Robot controller link over TCP.

    Parameters
    ----------
    settings : RobotSettings
        Timeouts, back-off limit, speed cap and workspace box.
    poll_pose_hz : float or None, keyword-only
        Ask for the pose this often while connected (``pose_received`` feeds the
        console's display); None or 0 disables polling.
    parent : QObject, optional

    Signals
    -------
    connected(), disconnected(str reason), state_changed(str),
    pose_received(object Pose), log(str level, str message), protocol_error(str)
    """

    connected = QtCore.Signal()
    disconnected = QtCore.Signal(str)
    state_changed = QtCore.Signal(str)
    pose_received = QtCore.Signal(object)
    log = QtCore.Signal(str, str)
    protocol_error = QtCore.Signal(str)

    def __init__(self, settings: RobotSettings, *, poll_pose_hz: float | None = 5.0,
                 parent: QtCore.QObject | None = None) -> None:
        super().__init__(parent)
        self.settings = settings
        self._state = "disconnected"
        self._target: tuple[str, int] | None = None
        self._want = False
        self._backoff = _FIRST_BACKOFF_S
        self._next_id = 1
        self._pending = CommandTable(_RETIRED_KEPT)
        self._framer = rp.LineFramer()
        self._poll_cmd: PendingCommand | None = None
        self._hello: PendingCommand | None = None  # the handshake's POSE, while it runs
        self._tcp_open = False  # the socket is connected (the handshake may still run)
        self.sent_lines: list[bytes] = []  # last lines written, newest last (diagnostics)

        self._sock = QtNetwork.QTcpSocket(self)
        self._sock.connected.connect(self._on_connected)
        self._sock.disconnected.connect(self._on_socket_disconnected)
        self._sock.errorOccurred.connect(self._on_socket_error)
        self._sock.readyRead.connect(self._on_ready_read)

        self._reconnect_timer = QtCore.QTimer(self)
        self._reconnect_timer.setSingleShot(True)
        self._reconnect_timer.timeout.connect(self._attempt)
        self._connect_timer = QtCore.QTimer(self)
        self._connect_timer.setSingleShot(True)
        self._connect_timer.timeout.connect(self._on_connect_timeout)
        self._poll_timer = QtCore.QTimer(self)
        self._poll_timer.timeout.connect(self._poll)
        self._poll_hz = 0.0
        self.set_pose_polling(poll_pose_hz)

    # --- connection ---------------------------------------------------------------------
    @property
    def state(self) -> str:
        """``"disconnected"``, ``"connecting"`` (no TCP connection yet, or the controller
        has not answered the handshake) or ``"connected"`` (the controller answers)."""
        return self._state

    @property
    def address(self) -> tuple[str, int] | None:
        return self._target

    @property
    def pending_count(self) -> int:
        return len(self._pending)

    def connect_to(self, host: str, port: int) -> None:
        """Connect to ``host:port`` and keep reconnecting until :meth:`close`."""
        port = int(port)
        if not 0 < port < 65536:
            raise ValueError(f"robot port must be 1..65535, got {port}")
        if self._state != "disconnected":
            self._drop(f"{LINK_LOST} (reconnecting to {host}:{port})", reconnect=False)
        self._target = (str(host), port)
        self._want = True
        self._backoff = _FIRST_BACKOFF_S
        self._attempt()

    def close(self) -> None:
        """Disconnect and stop reconnecting; pending commands fail "robot link closed"."""
        self._want = False
        self._reconnect_timer.stop()
        if self._state != "disconnected":
            self._drop(LINK_CLOSED, reconnect=False)
        self._sock.abort()

    def _set_state(self, state: str) -> None:
        if state != self._state:
            self._state = state
            self.state_changed.emit(state)

    @QtCore.Slot()
    def _attempt(self) -> None:
        if not self._want or self._target is None:
            return
        self._sock.abort()
        self._tcp_open = False
        self._framer.clear()
        self._set_state("connecting")
        host, port = self._target
        self._connect_timer.start(round(self.settings.command_timeout_s * 1000))
        self._sock.connectToHost(host, port)

    def _schedule_reconnect(self, why: str) -> None:
        if not self._want:
            return
        delay = self._backoff
        self._backoff = min(self._backoff * 2.0, self.settings.reconnect_max_s)
        host, port = self._target or ("?", 0)
        self.log.emit("warning", f"robot: {why}; reconnecting to {host}:{port} in {delay:g} s")
        self._reconnect_timer.start(round(delay * 1000))

    @QtCore.Slot()
    def _on_connected(self) -> None:
        """TCP is up: ask for the pose; the link is connected when the controller answers."""
        self._connect_timer.stop()
        self._tcp_open = True
        self._pending.heard()
        self._sock.setSocketOption(QtNetwork.QAbstractSocket.SocketOption.LowDelayOption, 1)
        cid = self._new_id()
        hello = self._send(PendingCommand(cid, "POSE"), rp.GetPose(cid), handshake=True)
        self._hello = hello
        hello.done.connect(lambda _pose: self._handshake_over(hello, None))
        hello.failed.connect(lambda reason: self._handshake_over(hello, reason))

    def _handshake_over(self, hello: PendingCommand, refusal: str | None) -> None:
        """The handshake's POSE ended: a reply of any kind means the controller answers."""
        if hello is not self._hello:
            return
        self._hello = None
        if self._state != "connecting" or not self._tcp_open:
            return  # ended by a loss or a close, which reported it
        host, port = self._target or ("?", 0)
        self._backoff = _FIRST_BACKOFF_S
        self._set_state("connected")
        if refusal is None:
            self.log.emit("info", f"robot: connected to {host}:{port}")
        else:
            self.log.emit("warning", f"robot: connected to {host}:{port}, but the controller "
                          f"answered the handshake's POSE with an error: {refusal}")
        self.connected.emit()
        if self._poll_hz and self._state == "connected":
            self._poll_timer.start()

    def set_pose_polling(self, hz: float | None) -> None:
        """Ask for the pose ``hz`` times a second while connected; None or 0 stops it."""
        self._poll_hz = float(hz or 0.0)
        if self._poll_hz > 0:
            self._poll_timer.setInterval(max(1, round(1000.0 / self._poll_hz)))
            if self._state == "connected":
                self._poll_timer.start()
        else:
            self._poll_timer.stop()

    @QtCore.Slot()
    def _on_connect_timeout(self) -> None:
        if self._state != "connecting":
            return
        self._sock.abort()
        self._set_state("disconnected")
        self._schedule_reconnect(f"no connection within {self.settings.command_timeout_s:g} s")

    @QtCore.Slot()
    def _on_socket_disconnected(self) -> None:
        if self._state == "connected" or self._tcp_open:
            self._drop(f"{LINK_LOST} (the controller closed the connection)", reconnect=True)

    @QtCore.Slot(QtNetwork.QAbstractSocket.SocketError)
    def _on_socket_error(self, _error) -> None:
        why = self._sock.errorString()
        if self._state == "connected" or self._tcp_open:
            self._drop(f"{LINK_LOST} ({why})", reconnect=True)
        elif self._state == "connecting":
            self._connect_timer.stop()
            self._set_state("disconnected")
            self._schedule_reconnect(f"cannot connect ({why})")

    def _drop(self, reason: str, *, reconnect: bool) -> None:
        """The connection is gone: fail everything pending with ``reason``, report, retry."""
        was_connected = self._state == "connected"
        self._connect_timer.stop()
        self._poll_timer.stop()
        self._tcp_open = False
        self._set_state("disconnected")
        for cmd in self._pending.drain():
            cmd.mark_failed(reason)
        self._poll_cmd = None
        if was_connected:
            self.log.emit("error" if reconnect else "info", f"robot: {reason}")
            self.disconnected.emit(reason)
        if reconnect:
            self._sock.abort()
            self._schedule_reconnect(reason)

    # --- commands -----------------------------------------------------------------------
    def move_linear(self, pose: Pose, speed_mm_s: float) -> PendingCommand:
        """Move the flange in a straight line to ``pose`` at ``speed_mm_s``.

        ``accepted`` on OK (motion started), ``done(Pose target)`` on DONE, ``failed``
        on ERR, timeout or link loss. An unsafe target fails at once and nothing is sent.
        """
        cid = self._new_id()
        cmd = PendingCommand(cid, "MOVEL")
        s = self.settings
        try:
            check_target(pose, speed_mm_s, workspace_min=s.workspace_min_mm,
                         workspace_max=s.workspace_max_mm, max_speed=s.max_speed_mm_s)
            if not isinstance(pose, Pose):
                pose = Pose(*pose)
        except (UnsafeTarget, ValueError, TypeError) as exc:
            reason = f"unsafe target refused, nothing sent: {exc}"
            self.log.emit("error", f"robot: MOVEL #{cid} {reason}")
            cmd.fail_soon(reason)
            return cmd
        return self._send(cmd, rp.MoveL(cid, pose, float(speed_mm_s)), target=pose)

    def get_pose(self) -> PendingCommand:
        """Read the flange pose: ``done(Pose)``; every pose also goes to ``pose_received``."""
        cid = self._new_id()
        return self._send(PendingCommand(cid, "POSE"), rp.GetPose(cid))

    def stop(self) -> PendingCommand:
        """Stop at once; the running motion ends with the controller's ERR ... STOPPED."""
        cid = self._new_id()
        return self._send(PendingCommand(cid, "STOP"), rp.Stop(cid))

    def ping(self) -> PendingCommand:
        """Liveness check: ``done(float round-trip seconds)``."""
        cid = self._new_id()
        return self._send(PendingCommand(cid, "PING"), rp.Ping(cid))

    def _new_id(self) -> int:
        cid = self._next_id
        if cid > rp.MAX_ID:  # 2**31 commands: not reachable at 5 Hz in 13 years
            raise RuntimeError("robot link ran out of command ids; make a new link")
        self._next_id += 1
        return cid

    def _send(self, cmd: PendingCommand, req: rp.Request, *,
              target: Pose | None = None, handshake: bool = False) -> PendingCommand:
        if self._state != "connected" and not (handshake and self._tcp_open):
            cmd.fail_soon(NOT_CONNECTED)
            return cmd
        try:
            line = rp.encode_request(req)
        except rp.RobotProtocolError as exc:
            cmd.fail_soon(f"cannot encode {cmd.kind}: {exc}")
            return cmd
        self._pending.add(cmd)
        cid = cmd.id
        cmd.timer.timeout.connect(lambda: self._timed_out(cid))
        cmd.timer.start(round(self.settings.command_timeout_s * 1000))
        cmd.payload = {"target": target}
        self.sent_lines = (self.sent_lines + [line])[-50:]
        self._sock.write(line)
        self._sock.flush()
        return cmd

    def _finish(self, cmd: PendingCommand, result: object) -> None:
        self._pending.release(cmd)
        cmd.mark_done(result)

    def _fail(self, cmd: PendingCommand, reason: str) -> None:
        self._pending.release(cmd)
        cmd.mark_failed(reason)

    def _timed_out(self, cid: int) -> None:
        cmd = self._pending.get(cid)
        if cmd is None:
            return
        s = self.settings
        if cmd is self._hello:
            host, port = self._target or ("?", 0)
            self._drop(f"{host}:{port} accepted the connection, but no controller answered "
                       f"the handshake's POSE within {s.command_timeout_s:g} s",
                       reconnect=True)
            return
        if cmd.kind == "MOVEL" and cmd.state == ACCEPTED:
            reason = f"motion #{cid} not done within {s.motion_timeout_s:g} s"
        elif self._pending.unheard_since_sent(cmd):
            # not a byte since this request went out: the controller (or the network to
            # it) has gone silent without closing the connection. Say the link is lost,
            # so nothing waits on it, and connect again.
            if cmd.kind == "MOVEL":
                self.log.emit("warning", f"robot: sending STOP (best effort) after motion "
                                         f"#{cid} got no reply")
                self.stop()
            self._drop(f"{LINK_LOST} (no reply from the controller for "
                       f"{s.command_timeout_s:g} s; the connection is open but silent)",
                       reconnect=True)
            return
        else:
            reason = f"no reply to {cmd.kind} #{cid} within {s.command_timeout_s:g} s"
        self.log.emit("error", f"robot: {reason}")
        self._fail(cmd, reason)
        if cmd.kind == "MOVEL":
            # the arm may be moving on a motion we no longer track: stop it
            self.log.emit("warning", f"robot: sending STOP after motion #{cid} timed out")
            self.stop()

    @QtCore.Slot()
    def _poll(self) -> None:
        if self._state != "connected":
            return
        if self._poll_cmd is None or self._poll_cmd.finished:
            self._poll_cmd = self.get_pose()

    # --- replies ------------------------------------------------------------------------
    def _problem(self, message: str) -> None:
        self.protocol_error.emit(message)
        self.log.emit("warning", f"robot: {message}")

    @QtCore.Slot()
    def _on_ready_read(self) -> None:
        data = bytes(self._sock.readAll().data())
        if data:
            self._pending.heard()
        for item in self._framer.feed(data):
            if isinstance(item, rp.RobotProtocolError):
                self._problem(f"line from the controller skipped: {item}")
            else:
                self._handle_line(item)

    def _handle_line(self, line: bytes) -> None:
        try:
            rep = rp.decode_reply(line)
        except rp.RobotProtocolError as exc:
            self._problem(f"malformed reply from the controller: {exc}")
            return
        shown = line.decode("ascii", "backslashreplace")
        cmd = self._pending.get(rep.id)
        if cmd is None:
            if (late := self._pending.retired_kind(rep.id)) is not None:
                self.log.emit("info", f"robot: late reply for {late} "
                              f"#{rep.id}, which had already ended, ignored: {shown!r}")
            elif isinstance(rep, rp.Error) and rep.id == 0:
                self._problem(f"controller reported an error for no command: "
                              f"{_describe_error(rep)}")
            else:
                self._problem(f"reply for unknown command id {rep.id}: {shown!r}")
            return
        if isinstance(rep, rp.Error):
            reason = f"controller refused {cmd.kind} #{cmd.id}: {_describe_error(rep)}"
            if cmd.kind == "MOVEL" and cmd.state == ACCEPTED:
                reason = f"motion #{cmd.id} ended without DONE: {_describe_error(rep)}"
            self.log.emit("error", f"robot: {reason}")
            self._fail(cmd, reason)
        elif isinstance(rep, rp.Ok):
            self._handle_ok(cmd, rep, shown)
        elif cmd.kind == "MOVEL":  # Done
            if cmd.state == PENDING:
                cmd.mark_accepted()
            self._finish(cmd, cmd.payload["target"])
        else:
            self._problem(f"DONE for {cmd.kind} #{cmd.id}, which is not a motion: {shown!r}")

    def _handle_ok(self, cmd: PendingCommand, rep: rp.Ok, shown: str) -> None:
        if cmd.kind == "MOVEL":
            if cmd.state != PENDING:
                self._problem(f"second OK for motion #{cmd.id}: {shown!r}")
                return
            cmd.mark_accepted()
            cmd.timer.start(round(self.settings.motion_timeout_s * 1000))
        elif cmd.kind == "POSE":
            try:
                if len(rep.values) != 6:
                    raise ValueError(f"{len(rep.values)} values, expected 6")
                pose = Pose(*rep.values)
            except ValueError as exc:
                reason = f"bad POSE reply ({exc}): {shown!r}"
                self._problem(reason)
                self._fail(cmd, reason)
                return
            self._finish(cmd, pose)
            self.pose_received.emit(pose)
        elif cmd.kind == "PING":
            self._finish(cmd, time.monotonic() - cmd.sent_at)
        else:  # STOP
            self._finish(cmd, None)
