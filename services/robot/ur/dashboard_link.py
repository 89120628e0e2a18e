"""The link to a UR controller's Dashboard server (TCP 29999): one command at a time.

    [console button] --request(action)--> PendingCommand --"power on\\n"--> [Dashboard server]
    [Dashboard server] --"Powering on\\n"--> parse_reply --> done(reply) | failed(refusal)

The server greets first; the link is "connected" once the welcome line arrived. Commands
queue and go one at a time (the server answers in order, one line each). A command whose
reply is not the documented success fails with the controller's words quoted, so the
console's log shows exactly what the arm refused. The link reconnects with back-off; its
loss never touches the RTDE link or a motion.
"""

from __future__ import annotations

from collections import deque

from PySide6 import QtCore, QtNetwork

from services.commands import PendingCommand
from services.robot.ur import dashboard as db

__all__ = ["DashboardLink"]

_FIRST_BACKOFF_S = 0.2


class DashboardLink(QtCore.QObject):
    """Parameters: ``timeout_s`` for each reply, ``retry_max_s`` the longest back-off.

    Signals: ``state_changed(str)``, ``reply(object DashboardReply)``, ``log(str, str)``.
    """

    state_changed = QtCore.Signal(str)
    reply = QtCore.Signal(object)
    log = QtCore.Signal(str, str)

    def __init__(self, *, timeout_s: float = 5.0, retry_max_s: float = 5.0,
                 parent: QtCore.QObject | None = None) -> None:
        super().__init__(parent)
        self._timeout_s, self._retry_max_s = float(timeout_s), float(retry_max_s)
        self._target: tuple[str, int] | None = None
        self._state = "disconnected"
        self._want = False
        self._backoff = _FIRST_BACKOFF_S
        self._welcomed = False
        self._queue: deque[PendingCommand] = deque()
        self._current: PendingCommand | None = None
        self._next_id = 1
        self._lines = db.LineSplitter()
        self._sock = QtNetwork.QTcpSocket(self)
        self._sock.connected.connect(lambda: self._set_state("connecting"))
        self._sock.readyRead.connect(self._on_ready_read)
        self._sock.disconnected.connect(lambda: self._lost("the server closed the connection"))
        self._sock.errorOccurred.connect(lambda _e: self._lost(self._sock.errorString()))
        self._retry = QtCore.QTimer(self, singleShot=True)
        self._retry.timeout.connect(self._attempt)
        self._timer = QtCore.QTimer(self, singleShot=True)
        self._timer.timeout.connect(self._reply_timed_out)

    @property
    def state(self) -> str:
        """``"disconnected"``, ``"connecting"`` (no welcome yet) or ``"connected"``."""
        return self._state

    def _set_state(self, state: str) -> None:
        if state != self._state:
            self._state = state
            self.state_changed.emit(state)

    def connect_to(self, host: str, port: int) -> None:
        self._target = (str(host), int(port))
        self._want = True
        self._backoff = _FIRST_BACKOFF_S
        self._attempt()

    def close(self) -> None:
        self._want = False
        self._retry.stop()
        self._fail_all("Dashboard link closed")
        self._sock.abort()
        self._set_state("disconnected")

    @QtCore.Slot()
    def _attempt(self) -> None:
        if not self._want or self._target is None:
            return
        self._sock.abort()
        self._welcomed = False
        self._lines.clear()
        self._set_state("connecting")
        self._timer.start(round(self._timeout_s * 1000))  # for the welcome line
        self._sock.connectToHost(*self._target)

    def _where(self) -> str:
        host, port = self._target or ("?", 0)
        return f"{host}:{port}"

    def _lost(self, why: str) -> None:
        if self._state == "disconnected":
            return  # already reported (an abort signals again)
        was = self._state == "connected"
        self._timer.stop()
        self._sock.abort()
        self._set_state("disconnected")
        self._fail_all(f"Dashboard link lost ({why})")
        if self._want:
            delay = self._backoff
            self._backoff = min(self._backoff * 2.0, self._retry_max_s)
            if was or delay == _FIRST_BACKOFF_S:
                self.log.emit("warning", f"robot: Dashboard server {self._where()}: {why}; "
                                         f"reconnecting in {delay:g} s")
            self._retry.start(round(delay * 1000))

    def _fail_all(self, reason: str) -> None:
        cmds = ([self._current] if self._current is not None else []) + list(self._queue)
        self._current, self._queue = None, deque()
        for cmd in cmds:
            cmd.mark_failed(reason)

    # --- commands -----------------------------------------------------------------------
    def request(self, action: str) -> PendingCommand:
        """Send ``action`` (a key of :data:`services.robot.ur.dashboard.COMMANDS`):
        ``done(DashboardReply)`` on the documented success, ``failed`` with the reply
        quoted on a refusal, or with the reason on a loss or timeout."""
        cmd = PendingCommand(self._next_id, action)
        self._next_id += 1
        if action not in db.COMMANDS:
            cmd.fail_soon(f"no Dashboard action {action!r}")
        elif self._state != "connected":
            cmd.fail_soon(f"Dashboard server {self._where()} not connected")
        else:
            self._queue.append(cmd)
            self._pump()
        return cmd

    def _pump(self) -> None:
        if self._current is not None or not self._queue or self._state != "connected":
            return
        self._current = self._queue.popleft()
        self._timer.start(round(self._timeout_s * 1000))
        self._sock.write(db.encode_command(self._current.kind))
        self._sock.flush()

    @QtCore.Slot()
    def _reply_timed_out(self) -> None:
        if not self._welcomed:
            self._lost(f"no welcome line within {self._timeout_s:g} s")
        elif self._current is not None:
            self._lost(f"no reply to {db.COMMANDS[self._current.kind][0]!r} within "
                       f"{self._timeout_s:g} s")

    @QtCore.Slot()
    def _on_ready_read(self) -> None:
        for item in self._lines.feed(bytes(self._sock.readAll().data())):
            if isinstance(item, db.DashboardError):
                self.log.emit("warning", f"robot: Dashboard server: {item}")
                continue
            if not self._welcomed:
                self._welcomed = True
                self._timer.stop()
                self._backoff = _FIRST_BACKOFF_S
                shown = item.decode("utf-8", "replace")
                if not shown.startswith("Connected"):
                    self.log.emit("warning", f"robot: Dashboard server {self._where()} greeted "
                                             f"with {shown!r}, not {db.WELCOME!r}")
                self._set_state("connected")
                self.log.emit("info", f"robot: Dashboard server {self._where()} connected")
                self._pump()
                continue
            self._answer(item)

    def _answer(self, line: bytes) -> None:
        cmd, self._current = self._current, None
        self._timer.stop()
        if cmd is None:
            self.log.emit("warning", f"robot: Dashboard server sent a line nobody asked for: "
                                     f"{line[:80]!r}")
            return
        try:
            rep = db.parse_reply(cmd.kind, line)
        except db.DashboardError as exc:
            cmd.mark_failed(f"Dashboard reply to {db.COMMANDS[cmd.kind][0]!r}: {exc}")
        else:
            self.reply.emit(rep)
            if rep.ok:
                cmd.mark_done(rep)
            else:
                cmd.mark_failed(f"the controller refused {db.COMMANDS[cmd.kind][0]!r}: "
                                f"\u201c{rep.text}\u201d")
        self._pump()
