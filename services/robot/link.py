"""The console's link to the robot controller: the line protocol over a QTcpSocket.

    [caller] --move_linear/get_pose/stop/ping--> PendingCommand --bytes--> [controller]
    [controller] --OK/DONE/ERR--> LineFramer --> decode_reply --> PendingCommand signals

The link only moves bytes and times things out; encoding is
:mod:`services.robot.protocol`, the motion check :mod:`services.robot.safety`, and the
rules it shares with the gripper's link :class:`services.device_link.DeviceLink`.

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

from services.commands import ACCEPTED, PENDING, PendingCommand
from services.device_link import FIRST_BACKOFF_S, DeviceLink
from services.geometry import Pose
from services.robot import protocol as rp
from services.robot.safety import UnsafeTarget, check_target
from services.settings import RobotSettings

__all__ = ["RobotLinkLike", "RobotLink", "NOT_CONNECTED", "LINK_LOST", "LINK_CLOSED"]

NOT_CONNECTED = "robot link not connected"
LINK_LOST = "robot link lost"
LINK_CLOSED = "robot link closed"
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


class RobotLink(DeviceLink):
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

    pose_received = QtCore.Signal(object)

    DEVICE = "robot"
    LINK_LOST = LINK_LOST
    NOT_CONNECTED = NOT_CONNECTED
    PEER = "the controller"
    TRANSPORT = "connection"
    MOTIONS = frozenset({"MOVEL"})

    def __init__(self, settings: RobotSettings, *, poll_pose_hz: float | None = 5.0,
                 parent: QtCore.QObject | None = None) -> None:
        super().__init__(settings, retired_kept=_RETIRED_KEPT, framer=rp.LineFramer(),
                         encode=rp.encode_request, encode_error=rp.RobotProtocolError, poll_hz=poll_pose_hz,
                         parent=parent)
        self._target: tuple[str, int] | None = None
        self._next_id = 1
        self._tcp_open = False  # the socket is connected (the handshake may still run)

        self._sock = self._io = QtNetwork.QTcpSocket(self)
        self._sock.connected.connect(self._on_connected)
        self._sock.disconnected.connect(self._on_socket_disconnected)
        self._sock.errorOccurred.connect(self._on_socket_error)
        self._sock.readyRead.connect(self._on_ready_read)
        self._connect_timer = QtCore.QTimer(self)
        self._connect_timer.setSingleShot(True)
        self._connect_timer.timeout.connect(self._on_connect_timeout)

    # --- connection ---------------------------------------------------------------------
    @property
    def address(self) -> tuple[str, int] | None:
        return self._target

    @property
    def sent_lines(self) -> list[bytes]:
        """The last lines written (up to 50), newest last (diagnostics)."""
        return list(self._sent)

    def connect_to(self, host: str, port: int) -> None:
        """Connect to ``host:port`` and keep reconnecting until :meth:`close`."""
        port = int(port)
        if not 0 < port < 65536:
            raise ValueError(f"robot port must be 1..65535, got {port}")
        if self._state != "disconnected":
            self._drop(f"{LINK_LOST} (reconnecting to {host}:{port})", retry=False)
        self._target = (str(host), port)
        self._want = True
        self._backoff = FIRST_BACKOFF_S
        self._attempt()

    def close(self) -> None:
        """Disconnect and stop reconnecting; pending commands fail "robot link closed"."""
        self._want = False
        self._retry_timer.stop()
        if self._state != "disconnected":
            self._drop(LINK_CLOSED, retry=False)
        self._sock.abort()

    def set_pose_polling(self, hz: float | None) -> None:
        """Ask for the pose ``hz`` times a second while connected; None or 0 stops it."""
        self._set_polling(hz)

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

    @QtCore.Slot()
    def _on_connected(self) -> None:
        """TCP is up: the handshake asks for the pose."""
        self._connect_timer.stop()
        self._tcp_open = True
        self._sock.setSocketOption(QtNetwork.QAbstractSocket.SocketOption.LowDelayOption, 1)
        self._begin_handshake()

    @QtCore.Slot()
    def _on_connect_timeout(self) -> None:
        if self._state != "connecting" or self._tcp_open:
            return
        self._sock.abort()
        self._set_state("disconnected")
        self._schedule_retry(f"no connection within {self.settings.command_timeout_s:g} s")

    @QtCore.Slot()
    def _on_socket_disconnected(self) -> None:
        self._lost(f"{LINK_LOST} (the controller closed the connection)")

    @QtCore.Slot(QtNetwork.QAbstractSocket.SocketError)
    def _on_socket_error(self, _error) -> None:
        why = self._sock.errorString()
        if self._in_use():
            self._drop(f"{LINK_LOST} ({why})", retry=True)
        elif self._state == "connecting":
            self._connect_timer.stop()
            self._set_state("disconnected")
            self._schedule_retry(f"cannot connect ({why})")

    # --- the transport and the words, for DeviceLink ------------------------------------
    def _transport_open(self) -> bool:
        return self._tcp_open

    def _close_transport(self) -> None:
        self._connect_timer.stop()
        self._tcp_open = False
        self._sock.abort()

    def _handshake_request(self) -> PendingCommand:
        cid = self._new_id()
        return self._send(PendingCommand(cid, "POSE"), rp.GetPose(cid), handshake=True)

    def _poll_request(self) -> PendingCommand:
        return self.get_pose()

    def _send_stop(self) -> PendingCommand:
        return self.stop()

    def _where(self) -> str:
        host, port = self._target or ("?", 0)
        return f"{host}:{port}"

    def _retry_words(self) -> str:
        return f"reconnecting to {self._where()}"

    def _retry_max_s(self) -> float:
        return self.settings.reconnect_max_s

    def _no_handshake_reason(self) -> str:
        return (f"{self._where()} accepted the connection, but no controller answered the "
                f"handshake's POSE within {self.settings.command_timeout_s:g} s")

    def _motion_timeout_reason(self, cmd: PendingCommand) -> str:
        return f"motion #{cmd.id} not done within {self.settings.motion_timeout_s:g} s"

    def _skipped_words(self, error: Exception) -> str:
        return f"line from the controller skipped: {error}"

    # --- commands -----------------------------------------------------------------------
    def move_linear(self, pose: Pose, speed_mm_s: float) -> PendingCommand:
        """Move the flange in a straight line to ``pose`` at ``speed_mm_s``.

        ``accepted`` on OK (motion started), ``done(Pose target)`` on DONE, ``failed``
        on ERR, timeout or link loss. An unsafe target fails at once and nothing is sent.
        """
        cid = self._new_id()
        cmd = PendingCommand(cid, "MOVEL")
        pose = self._checked_target(cmd, pose, speed_mm_s)
        if pose is None:
            return cmd
        cmd.payload = {"target": pose}
        return self._send(cmd, rp.MoveL(cid, pose, float(speed_mm_s)))

    def _checked_target(self, cmd: PendingCommand, pose, speed_mm_s: float) -> Pose | None:
        """``pose`` as a Pose if the workspace and speed limits allow it; else None, with
        ``cmd`` failed (soon) and the refusal logged: nothing is written for it."""
        s = self.settings
        try:
            check_target(pose, speed_mm_s, workspace_min=s.workspace_min_mm,
                         workspace_max=s.workspace_max_mm, max_speed=s.max_speed_mm_s)
            return pose if isinstance(pose, Pose) else Pose(*pose)
        except (UnsafeTarget, ValueError, TypeError) as exc:
            reason = f"unsafe target refused, nothing sent: {exc}"
            self.log.emit("error", f"robot: {cmd.kind} #{cmd.id} {reason}")
            cmd.fail_soon(reason)
            return None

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

    # --- replies ------------------------------------------------------------------------
    def _handle_item(self, line: bytes) -> None:
        try:
            rep = rp.decode_reply(line)
        except rp.RobotProtocolError as exc:
            self._problem(f"malformed reply from the controller: {exc}")
            return
        shown = line.decode("ascii", "backslashreplace")

        def unknown() -> str:
            if isinstance(rep, rp.Error) and rep.id == 0:
                return f"controller reported an error for no command: {_describe_error(rep)}"
            return f"reply for unknown command id {rep.id}: {shown!r}"

        cmd = self._command_for(rep.id, shown, unknown=unknown)
        if cmd is None:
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
