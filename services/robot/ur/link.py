"""The console's link to a Universal Robots controller (robot kind ``"ur"``).

    RTDE 30004      --data packages (125 Hz)--> URState --> pose, modes, motion verdicts
    secondary 30002 <--one URScript program per command-- move_linear / stop
    Dashboard 29999 <--power on, brake release, unlock protective stop, popups--> the console

It offers what every robot link offers (:class:`services.robot.link.RobotLinkLike`) and
keeps the line link's rules: it is the line link's connection handling
(:class:`services.robot.link.RobotLink`: connect, back-off, close, ids) over the RTDE
socket, with RTDE packets instead of lines.

* "connected" means the controller answers RTDE: protocol version 2 accepted, controller
  version read, the output recipe set up (:data:`services.robot.ur.state.REQUIRED`, plus
  the optional outputs the controller has) and the stream started;
* a controller whose stream stops with the connection open for :data:`SILENCE_S` (or
  ten sample periods, if longer; bytes already received count) is a link loss, as is a
  closed connection;
* a motion is one program on the secondary interface that sets the TCP to the flange,
  writes its tag to output register 24, runs ``movel`` and writes the tag to register
  25. It is accepted when RTDE shows register 24 = tag, done when register 25 = tag with
  the TCP at rest within ``ur_position_tolerance_mm`` of the target. It fails with a
  named reason on a protective stop, an emergency stop, a safeguard stop, the robot
  leaving RUNNING, a program that ended without reaching the target, or a program that
  never started (an e-Series arm in local control runs nothing sent to port 30002);
* a motion is never re-sent; after a failure or a link loss a stop program is sent
  (best effort), because the arm may still be moving;
* nothing is written for a target outside the workspace, too fast, or while the
  controller reports a state in which the arm cannot move (powered off, stopped, in
  local control): the command fails at once with the reason.

The tags are ids offset by a random number chosen per link, so a register value left
by an earlier session is never taken for one of this session's motions.
"""

from __future__ import annotations

import collections
import random
import time

from PySide6 import QtCore, QtNetwork

from services.commands import PENDING, PendingCommand
from services.geometry import Pose
from services.robot import link as line_link
from services.robot.ur import rtde
from services.robot.ur import script as us
from services.robot.ur.dashboard import COMMANDS
from services.robot.ur.dashboard_link import DashboardLink
from services.robot.ur.state import (
    OPTIONAL,
    REQUIRED,
    URState,
    motion_problem,
    pose_error,
    state_from_values,
)
from services.settings import RobotSettings

__all__ = ["URRobotLink", "SILENCE_S"]

SILENCE_S = 1.5  # a loaded console or controller host can stall for a second
_ENDED_SAMPLES = 3          # stopped samples before "the program ended without DONE"
_STATE_EMIT_S = 0.1         # ur_state at most this often (and on every mode change)
_TAG_SPAN = 2**31 - 2
_TEXT_LEVELS = {0: "error", 1: "error", 2: "warning", 3: "info"}


class URRobotLink(line_link.RobotLink):
    """Universal Robots link: RTDE for state, URScript for motion, Dashboard for power.

    Parameters
    ----------
    settings : RobotSettings
        Timeouts, limits, and the ``ur_*`` fields (ports, RTDE rate, acceleration,
        tolerance). ``connect_to(host, port)`` takes the RTDE port.
    poll_pose_hz : float or None, keyword-only
        Emit ``pose_received`` this often from the RTDE stream; None or 0: only for
        :meth:`get_pose`.

    Signals
    -------
    Those of :class:`~services.robot.link.RobotLink`, and ``ur_state(object URState)``
    (at most 10 Hz, and at once on a change of robot mode, safety mode, program state
    or remote control).
    """

    ur_state = QtCore.Signal(object)

    PEER = "the controller"
    TRANSPORT = "RTDE connection"

    def __init__(self, settings: RobotSettings, *, poll_pose_hz: float | None = 5.0,
                 parent: QtCore.QObject | None = None) -> None:
        super().__init__(settings, poll_pose_hz=None, parent=parent)
        self._framer = rtde.RTDEFramer()
        self._encode, self._encode_error = rtde.encode, rtde.RTDEError
        self._pose_hz = float(poll_pose_hz or 0.0)
        self._tag_base = random.SystemRandom().randrange(1, 2**30)
        self._setup_step: str | None = None
        self._optional_missing: set[str] = set()
        self._recipe: rtde.Recipe | None = None
        self.controller_version: tuple[int, ...] | None = None
        self.state_now: URState | None = None
        self.remote_control: bool | None = None
        self._last_data = 0.0
        self._stamps: collections.deque[float] = collections.deque(maxlen=1024)
        self._last_pose_emit = self._last_state_emit = -1e9
        self._motion: PendingCommand | None = None
        self._stops: list[PendingCommand] = []
        self._pose_waiters: list[tuple[PendingCommand, float]] = []
        self._clock_offset: float | None = None  # local monotonic - controller timestamp
        self._tcp_set = False
        self._suspect = False  # the last silence check was past the limit

        self._secondary = QtNetwork.QTcpSocket(self)
        self._secondary.connected.connect(self._on_secondary_connected)
        self._secondary.readyRead.connect(lambda: self._secondary.readAll())  # state, unused
        self._secondary.disconnected.connect(lambda: self._secondary_lost("closed"))
        self._secondary.errorOccurred.connect(
            lambda _e: self._secondary_lost(self._secondary.errorString()))
        self._secondary_retry = QtCore.QTimer(self, singleShot=True)
        self._secondary_retry.timeout.connect(self._connect_secondary)
        self._secondary_backoff = 0.2
        self.dashboard = DashboardLink(timeout_s=settings.command_timeout_s,
                                       retry_max_s=settings.reconnect_max_s, parent=self)
        self.dashboard.log.connect(self.log)
        self._watchdog = QtCore.QTimer(self, interval=100)
        self._watchdog.timeout.connect(self._check_silence)
        self._remote_poll = QtCore.QTimer(self, interval=1000)
        self._remote_poll.timeout.connect(self._ask_remote)
        self.dashboard.state_changed.connect(self._on_dashboard_state)
        self.connected.connect(self._on_up)

    # --- connection -------------------------------------------------------------------
    def connect_to(self, host: str, port: int) -> None:
        """RTDE at ``host:port``; the secondary interface and the Dashboard server at the
        settings' ports on the same host. Reconnects until :meth:`close`."""
        super().connect_to(host, port)
        self._secondary_backoff = 0.2
        self._connect_secondary()
        self.dashboard.connect_to(host, self.settings.ur_dashboard_port)

    def close(self) -> None:
        super().close()
        self._secondary_retry.stop()
        self._secondary.abort()
        self.dashboard.close()
        self._remote_poll.stop()

    def set_pose_polling(self, hz: float | None) -> None:
        self._pose_hz = float(hz or 0.0)

    @property
    def secondary_connected(self) -> bool:
        return self._secondary.state() == QtNetwork.QAbstractSocket.SocketState.ConnectedState

    @property
    def state_rate_hz(self) -> float:
        """RTDE packages received in the last second."""
        now = time.monotonic()
        return float(sum(1 for t in self._stamps if now - t <= 1.0))

    @QtCore.Slot()
    def _connect_secondary(self) -> None:
        if not self._want or self._target is None:
            return
        self._secondary.abort()
        self._tcp_set = False
        self._secondary.connectToHost(self._target[0], self.settings.ur_secondary_port)

    def _secondary_where(self) -> str:
        return f"{self._target[0] if self._target else '?'}:{self.settings.ur_secondary_port}"

    @QtCore.Slot()
    def _on_secondary_connected(self) -> None:
        self._secondary_backoff = 0.2
        self._secondary.setSocketOption(QtNetwork.QAbstractSocket.SocketOption.LowDelayOption, 1)
        self.log.emit("info", f"robot: secondary interface {self._secondary_where()} connected")

    def _secondary_lost(self, why: str) -> None:
        if self._secondary_retry.isActive() or not self._want:
            return
        self._secondary.abort()
        delay = self._secondary_backoff
        self._secondary_backoff = min(delay * 2.0, self.settings.reconnect_max_s)
        self.log.emit("warning", f"robot: secondary interface {self._secondary_where()}: {why}; "
                                 f"reconnecting in {delay:g} s")
        self._secondary_retry.start(round(delay * 1000))

    def _on_dashboard_state(self, state: str) -> None:
        if state == "connected":
            self._ask_remote()
            self._remote_poll.start()
        else:
            self._remote_poll.stop()

    @QtCore.Slot()
    def _ask_remote(self) -> None:
        cmd = self.dashboard.request("remote_control")
        cmd.done.connect(lambda rep: self._set_remote(rep.value == "true"))
        # a CB3 does not know the command: it has no local/remote control
        cmd.failed.connect(lambda why: self._set_remote(None) if "refused" in why else None)

    def _set_remote(self, remote: bool | None) -> None:
        if remote == self.remote_control:
            return
        self.remote_control = remote
        if remote is False:
            self.log.emit("warning", "robot: the controller is in local control; it runs no "
                                     "program sent by the console (switch to remote control)")
        elif remote:
            self.log.emit("info", "robot: the controller is in remote control")
        if self.state_now is not None:
            self._emit_state(self.state_now)

    # --- the handshake: V, v, O, S -----------------------------------------------------
    def _handshake_request(self) -> PendingCommand:
        self._setup_step = "version"
        self._recipe = None
        self._framer.data_size = None
        cid = self._new_id()
        return self._send(PendingCommand(cid, "RTDE setup"),
                          rtde.RequestProtocolVersion(rtde.PROTOCOL_VERSION), handshake=True)

    def _write(self, msg) -> None:
        data = rtde.encode(msg)
        self._sent = (self._sent + [data])[-50:]
        self._rtde_write(data)

    def _rtde_write(self, data: bytes) -> None:
        self._sock.write(data)
        self._sock.flush()

    def _names(self) -> tuple[str, ...]:
        return REQUIRED + tuple(n for n in OPTIONAL if n not in self._optional_missing)

    def _frequency(self) -> float:
        hz = self.settings.ur_rtde_hz
        if self.controller_version and self.controller_version[0] < 5 and hz > 125.0:
            self.log.emit("warning", f"robot: a CB3 controller streams RTDE at up to 125 Hz; "
                                     f"asking 125 Hz, not {hz:g}")
            hz = 125.0
        return hz

    def _setup(self, msg) -> None:
        step = self._setup_step
        if step == "version" and isinstance(msg, rtde.ProtocolVersionReply):
            if not msg.accepted:
                self._drop(f"the controller refused RTDE protocol version "
                           f"{rtde.PROTOCOL_VERSION}", retry=True)
                return
            self._setup_step = "controller"
            self._write(rtde.GetControllerVersion())
        elif step == "controller" and isinstance(msg, rtde.ControllerVersion):
            self.controller_version = (msg.major, msg.minor, msg.bugfix, msg.build)
            self._setup_step = "outputs"
            self._write(rtde.SetupOutputs(self._frequency(), self._names()))
        elif step == "outputs" and isinstance(msg, rtde.OutputSetup):
            names = self._names()
            if len(msg.types) != len(names):
                self._drop(f"the controller answered {len(msg.types)} output types for "
                           f"{len(names)} outputs", retry=True)
                return
            missing = [n for n, t in zip(names, msg.types, strict=True) if t == "NOT_FOUND"]
            if any(n in REQUIRED for n in missing):
                self._drop(f"the controller has no RTDE output {', '.join(missing)} (needed: "
                           f"{', '.join(REQUIRED)})", retry=True)
                return
            if missing:
                self._optional_missing.update(missing)
                self.log.emit("info", f"robot: the controller has no RTDE output "
                                      f"{', '.join(missing)}; set up without it")
                self._write(rtde.SetupOutputs(self._frequency(), self._names()))
                return
            try:
                self._recipe = rtde.Recipe(msg.recipe_id, names, msg.types)
            except rtde.RTDEError as exc:
                self._drop(f"unusable RTDE output setup: {exc}", retry=True)
                return
            self._framer.data_size = self._recipe.packet_size
            self._setup_step = "start"
            self._write(rtde.Start())
        elif step == "start" and isinstance(msg, rtde.StartReply):
            if not msg.accepted:
                self._drop("the controller refused to start the RTDE stream", retry=True)
                return
            self._setup_step = None
            self._last_data = time.monotonic()
            if self._hello is not None:
                self._finish(self._hello, None)
        else:
            self._problem(f"unexpected RTDE {type(msg).__name__} during the set-up "
                          f"(waiting for the {step} reply)")

    def _on_up(self) -> None:
        v = ".".join(map(str, self.controller_version or ()))
        self.log.emit("info", f"robot: RTDE from controller {v}: {len(self._recipe.names)} "
                              f"outputs at {self._frequency():g} Hz")
        self._suspect = False
        self._watchdog.start()

    # --- the transport and the words ---------------------------------------------------
    def _close_transport(self) -> None:
        moving = self._motion is not None
        self._motion = None
        self._stops.clear()
        self._pose_waiters.clear()
        self._watchdog.stop()
        self._setup_step = None
        self.state_now = None
        self._clock_offset = None
        self._stamps.clear()
        super()._close_transport()
        if moving and self.secondary_connected:
            self.log.emit("warning", "robot: sending a stop program (best effort): the arm's "
                                     "state can no longer be watched")
            self._secondary.write(us.stop_program(self._tag(self._new_id())))
            self._secondary.flush()

    @QtCore.Slot(QtNetwork.QAbstractSocket.SocketError)
    def _on_socket_error(self, error) -> None:
        if error == QtNetwork.QAbstractSocket.SocketError.SocketTimeoutError:
            return  # the silence check's waitForReadyRead(0) found nothing: no error
        super()._on_socket_error(error)

    def _no_handshake_reason(self) -> str:
        return (f"{self._where()} accepted the connection, but no RTDE set-up answer came "
                f"within {self.settings.command_timeout_s:g} s (step: {self._setup_step})")

    def _skipped_words(self, error: Exception) -> str:
        return f"RTDE bytes from the controller skipped: {error}"

    @QtCore.Slot()
    def _check_silence(self) -> None:
        if self._state != "connected":
            return
        limit = max(SILENCE_S, 10.0 / self._frequency())
        quiet = time.monotonic() - self._last_data
        if quiet > limit and self._sock.waitForReadyRead(0):
            quiet = time.monotonic() - self._last_data  # it was this thread that was busy
        if quiet <= limit:
            self._suspect = False
        elif self._sock.bytesAvailable() or not self._suspect:
            # bytes waiting, or the first check past the limit: this thread may have been
            # busy, not the controller silent; the event loop reads what came, then check
            self._suspect = True
        else:
            self._drop(f"{self.LINK_LOST} (no RTDE data for {quiet:.1f} s; the RTDE "
                       "connection is open but silent)", retry=True)

    # --- packets --------------------------------------------------------------------------
    def _handle_item(self, packet: bytes) -> None:
        try:
            msg = rtde.decode_controller(packet)
        except rtde.RTDEError as exc:
            self._problem(f"malformed RTDE packet from the controller: {exc}")
            return
        if isinstance(msg, rtde.TextMessage):
            self.log.emit(_TEXT_LEVELS.get(msg.level, "info"),
                          f"robot: controller message ({msg.source}): {msg.message}")
        elif self._setup_step is not None:
            self._setup(msg)
        elif isinstance(msg, rtde.DataPackage) and self._recipe is not None:
            self._on_data(msg)
        else:
            self._problem(f"unexpected RTDE {type(msg).__name__} from the controller")

    def _on_data(self, package: rtde.DataPackage) -> None:
        try:
            st = state_from_values(rtde.decode_data(self._recipe, package))
        except (rtde.RTDEError, ValueError) as exc:
            self._problem(f"bad RTDE data package: {exc}")
            return
        now = time.monotonic()
        self._last_data = now
        self._stamps.append(now)
        prev, self.state_now = self.state_now, st
        if prev is None or _modes(prev) != _modes(st) or now - self._last_state_emit >= _STATE_EMIT_S:
            if prev is not None and _modes(prev)[:3] != _modes(st)[:3]:
                self.log.emit("info" if motion_problem(st) is None else "warning",
                              f"robot: {st.robot_mode_name}, safety {st.safety_name}, "
                              f"program {st.runtime_name}")
            self._emit_state(st)
        sampled = self._sampled_at(st.timestamp, now)
        ready = [c for c, asked in self._pose_waiters if sampled >= asked]
        if ready:
            self._pose_waiters = [(c, t) for c, t in self._pose_waiters if c not in ready]
            for cmd in ready:
                self._finish(cmd, st.pose)
            self._last_pose_emit = now
            self.pose_received.emit(st.pose)
        elif self._pose_hz > 0 and now - self._last_pose_emit >= 1.0 / self._pose_hz:
            self._last_pose_emit = now
            self.pose_received.emit(st.pose)
        if not self._tcp_set and self.secondary_connected and not st.playing \
                and self._motion is None and not self._stops \
                and motion_problem(st) is None and self.remote_control is not False:
            self._tcp_set = True
            self._secondary.write(us.tcp_program())
        self._judge_motion(st)
        self._judge_stops(st)

    def _sampled_at(self, timestamp: float, received: float) -> float:
        """When (local monotonic) a package was sampled, to within the smallest latency
        seen: the offset is the least ``received - timestamp``, allowed to creep up by
        10 us a package so that the two clocks may drift apart."""
        off = received - timestamp
        if self._clock_offset is None or off < self._clock_offset:
            self._clock_offset = off
        else:
            self._clock_offset += min(off - self._clock_offset, 1e-5)
        return timestamp + self._clock_offset

    def _emit_state(self, st: URState) -> None:
        self._last_state_emit = time.monotonic()
        self.ur_state.emit(st)

    # --- motion ---------------------------------------------------------------------------
    def _tag(self, cid: int) -> int:
        return (self._tag_base + cid) % _TAG_SPAN + 1

    def _refuse(self, cmd: PendingCommand, reason: str) -> PendingCommand:
        self.log.emit("error", f"robot: {cmd.kind} #{cmd.id} {reason}")
        cmd.fail_soon(reason)
        return cmd

    def _arm_problem(self) -> str | None:
        """Why nothing may be written for a motion now."""
        if self._state != "connected" or self.state_now is None:
            return None  # _send_program says "not connected"
        if (problem := motion_problem(self.state_now)) is not None:
            return problem
        if self.remote_control is False:
            return ("the controller is in local control (switch the teach pendant to remote "
                    "control)")
        if not self.secondary_connected:
            return f"the secondary interface {self._secondary_where()} is not connected"
        return None

    def _send_program(self, cmd: PendingCommand, program: bytes) -> bool:
        if self._state != "connected":
            cmd.fail_soon(self.NOT_CONNECTED)
            return False
        self._sent = (self._sent + [program])[-50:]
        self._secondary.write(program)
        self._secondary.flush()
        return True

    def move_linear(self, pose: Pose, speed_mm_s: float) -> PendingCommand:
        """Move the flange in a straight line to ``pose`` at ``speed_mm_s`` (one program).

        ``accepted`` when RTDE shows the program started, ``done(Pose target)`` when it
        finished with the TCP at rest on the target, ``failed`` with the reason else.
        """
        cid = self._new_id()
        cmd = PendingCommand(cid, "MOVEL")
        s = self.settings
        pose = self._checked_target(cmd, pose, speed_mm_s)
        if pose is None:
            return cmd
        if self._motion is not None:
            return self._refuse(cmd, f"refused, nothing sent: motion #{self._motion.id} is "
                                     "still running")
        if (problem := self._arm_problem()) is not None:
            return self._refuse(cmd, f"refused, nothing sent: {problem}")
        tag = self._tag(cid)
        program = us.movel_program(tag, pose, float(speed_mm_s),
                                   accel_mm_s2=s.ur_acceleration_mm_s2)
        if not self._send_program(cmd, program):
            return cmd
        self._tcp_set = True  # the program sets it; a TCP program now would replace it
        cmd.payload = {"target": pose, "tag": tag, "ended": 0}
        self._track(cmd, s.command_timeout_s, self._motion_timed_out)
        self._motion = cmd
        return cmd

    def _end_motion(self, cmd: PendingCommand, reason: str, *, stop: bool) -> None:
        if self._motion is cmd:
            self._motion = None
        self.log.emit("error", f"robot: {reason}")
        self._fail(cmd, reason)
        if stop and self.secondary_connected:
            self.log.emit("warning", f"robot: sending a stop program after motion #{cmd.id}")
            self._secondary.write(us.stop_program(self._tag(self._new_id())))

    def _motion_timed_out(self, cmd: PendingCommand) -> None:
        if self._motion is not cmd or cmd.finished:
            return
        if cmd.state == PENDING:
            self._end_motion(cmd, f"motion #{cmd.id} failed: the program never started within "
                             f"{self.settings.command_timeout_s:g} s (is the controller in "
                             "remote control? an e-Series arm in local control runs no program "
                             "sent to the secondary interface)", stop=True)
        else:
            self._end_motion(cmd, f"motion #{cmd.id} not done within "
                             f"{self.settings.motion_timeout_s:g} s", stop=True)

    def _judge_motion(self, st: URState) -> None:
        cmd = self._motion
        if cmd is None:
            return
        p = cmd.payload
        if (problem := motion_problem(st)) is not None:
            self._end_motion(cmd, f"motion #{cmd.id} failed: {problem}", stop=False)
            return
        if cmd.state == PENDING:
            if st.started != p["tag"]:
                return
            cmd.mark_accepted()
            cmd.timer.start(round(self.settings.motion_timeout_s * 1000))
        d_mm, d_deg = pose_error(st.pose, p["target"])
        if st.finished == p["tag"]:
            if not st.at_rest():
                return
            if d_mm <= self.settings.ur_position_tolerance_mm and d_deg <= 0.5:
                self._motion = None
                self._finish(cmd, p["target"])
            else:
                self._end_motion(cmd, f"motion #{cmd.id} ended {d_mm:.2f} mm / {d_deg:.2f}° "
                                 "from its target", stop=False)
        elif not st.playing:
            p["ended"] += 1
            if p["ended"] >= _ENDED_SAMPLES:
                self._end_motion(cmd, f"motion #{cmd.id} failed: the program ended before the "
                                 f"motion finished (runtime state {st.runtime_name}, TCP "
                                 f"{d_mm:.1f} mm from the target; a runtime error or a stop on "
                                 "the controller)", stop=False)
        else:
            p["ended"] = 0

    def stop(self) -> PendingCommand:
        """Stop at once: a program that only decelerates replaces the running one.
        ``done`` when RTDE shows no program running and the TCP at rest."""
        cid = self._new_id()
        cmd = PendingCommand(cid, "STOP")
        if self._state == "connected" and not self.secondary_connected:
            return self._refuse(cmd, f"cannot stop: the secondary interface "
                                     f"{self._secondary_where()} is not connected")
        if not self._send_program(cmd, us.stop_program(self._tag(cid))):
            return cmd
        if self._motion is not None:
            m = self._motion
            self._end_motion(m, f"motion #{m.id} stopped by STOP #{cid}", stop=False)
        self._track(cmd, self.settings.command_timeout_s, lambda c: self._fail(
            c, f"the arm did not come to rest within {self.settings.command_timeout_s:g} s "
               f"of STOP #{c.id}"))
        self._stops.append(cmd)
        return cmd

    def _judge_stops(self, st: URState) -> None:
        if not self._stops:
            return
        if st.playing or not st.at_rest():
            return
        stops, self._stops = self._stops, []
        for cmd in stops:
            if not cmd.finished:
                self._finish(cmd, None)

    def get_pose(self) -> PendingCommand:
        """The flange pose of the first RTDE package sampled after this call (not one
        already on its way): ``done(Pose)``, and ``pose_received``."""
        cmd = PendingCommand(self._new_id(), "POSE")
        if self._state != "connected":
            cmd.fail_soon(self.NOT_CONNECTED)
            return cmd
        self._track(cmd, self.settings.command_timeout_s, lambda c: self._fail(
            c, f"no RTDE package within {self.settings.command_timeout_s:g} s"))
        self._pose_waiters.append((cmd, time.monotonic()))
        return cmd

    def ping(self) -> PendingCommand:
        """Round trip to the controller through the Dashboard server: ``done(seconds)``."""
        cmd = PendingCommand(self._new_id(), "PING")
        t0 = time.monotonic()
        q = self.dashboard.request("robot_mode")
        q.done.connect(lambda _r: cmd.mark_done(time.monotonic() - t0))
        q.failed.connect(cmd.mark_failed)
        cmd.payload = q  # keep the query alive as long as the ping
        return cmd

    # --- the Dashboard, for the console's buttons ---------------------------------------
    def dashboard_command(self, action: str) -> PendingCommand:
        """Send one Dashboard action (``power_on``, ``brake_release``,
        ``unlock_protective_stop``, ``close_safety_popup``, ``close_popup``, ...); the
        reply, or the refusal quoted, goes to the log."""
        words = COMMANDS[action][0] if action in COMMANDS else action
        cmd = self.dashboard.request(action)
        cmd.done.connect(lambda rep: self.log.emit("info", f"robot: Dashboard {words!r}: "
                                                           f"{rep.text}"))
        cmd.failed.connect(lambda why: self.log.emit("error", f"robot: Dashboard {words!r}: "
                                                              f"{why}"))
        return cmd


def _modes(st: URState) -> tuple:
    return (st.robot_mode, st.safety_mode, st.safety_status, st.playing)
