"""The one place that wires: settings, the simulated cell, links, workers and widgets.

    [robot link of robot.kind (TCP)], [gripper link of gripper.kind (serial)]
        --log, protocol_error, disconnected--> [LogPane];  --state--> [indicators, JogPanel]
        robot --pose--> [JogPanel];  gripper --status--> [JogPanel]
    [JogPanel] --jog/home--> [robot link];  --open/close--> [gripper link]
    [JogPanel STOP] --> robot.stop, gripper.stop_fingers
    [Camera source] --Frame--> [CaptureWorker (QThread)] --frame_ready, latest()--> [CameraPane]
    [teaching and identification]  app.vision_wiring.attach_vision
    [pick sequence]                app.pick_wiring.attach_pick
    [calibration wizard]           app.calibration_wiring.attach_calibration
    [Esc in any window, dialogs too (StopKey)] --> [JogPanel STOP]
    [Help → About] --> [AboutDialog: versions, devices];  window layout <--> window.ini

The sections of :class:`Console` follow this order (the camera is started by
:meth:`Console.start`). Nothing outside ``app`` constructs a device.
"""

from __future__ import annotations

import logging

from PySide6 import QtCore

from app.calibration_wiring import attach_calibration
from app.pick_wiring import attach_pick
from app.remote_wiring import attach_remote
from app.ur_wiring import attach_ur
from app.vision_wiring import attach_vision
from services.about import device_lines, versions
from services.camera.worker import start_capture, stop_capture
from services.endpoints import Endpoints, needs_sim, resolve_endpoints
from services.geometry import Pose
from services.links import make_gripper_link, make_robot_link
from services.settings import Settings, settings_path
from services.sim.process import start_sim
from widgets.about import AboutDialog
from widgets.main_window import MainWindow
from widgets.stop_key import STOP_KEY_TEXT, StopKey

log = logging.getLogger("gripsight")

__all__ = ["Console", "Endpoints", "resolve_endpoints", "start_sim", "needs_sim"]


class Console(QtCore.QObject):
    """Builds and connects the console; :meth:`shutdown` stops every thread and link."""

    frame_shown = QtCore.Signal(object)   # the Frame the pane now shows (GUI thread)

    def __init__(self, settings: Settings, endpoints: Endpoints, *, sim=None,
                 settings_problems: list[str] = (), parent: QtCore.QObject | None = None):
        super().__init__(parent)
        self.settings = settings
        self.endpoints = endpoints
        self.sim = sim
        from services.gripper.forces import default_force_n, force_range_n

        self.window = MainWindow(jog_step_mm=settings.robot.jog_step_mm,
                                 force_n=default_force_n(settings.gripper),
                                 max_force_n=force_range_n(settings.gripper)[1])
        self.log_pane = self.window.log_pane
        self.pane = self.window.camera_pane
        self.jog = self.window.jog_panel
        self.frames_received = 0
        self.last_pose: Pose | None = None
        self._last_seq = -1
        self._shut = False

        # [links] robot and gripper, reached the same way for hardware and the simulator
        self.robot = make_robot_link(settings.robot, parent=self)
        self.gripper = make_gripper_link(settings.gripper, parent=self)
        for name, link in (("robot", self.robot), ("gripper", self.gripper)):
            link.log.connect(self.log_pane.append)
            link.protocol_error.connect(lambda m, n=name: self.log_pane.append(
                "warning", f"{n}: {m}"))
            link.state_changed.connect(lambda st, n=name: self._on_link_state(n, st))
        self.robot.disconnected.connect(
            lambda why: self.log_pane.append("error", f"robot: {why}"))
        self.gripper.disconnected.connect(
            lambda why: self.log_pane.append("error", f"gripper: {why}"))
        self.robot.pose_received.connect(self._on_pose)
        self.gripper.status_received.connect(self.jog.set_gripper_status)

        # [jog panel] --requests--> [links]
        self.jog.jog_requested.connect(self.jog_by)
        self.jog.home_requested.connect(self.go_home)
        self.jog.open_requested.connect(self.open_gripper)
        self.jog.close_requested.connect(self.close_gripper)
        self.jog.stop_requested.connect(self.emergency_stop)

        # [camera] capture worker thread (started by start()); each published frame's signal
        # (queued into this thread) makes the view pull the newest frame. A timer that polled
        # at twice the camera rate missed one frame of every pair a busy stream delivers
        # together.
        self._capture = None

        self.window.closing.connect(self.shutdown)
        for p in settings_problems:
            self.log_pane.append("warning", p)

        # [teaching and identification], [pick sequence], [calibration wizard]
        self.vision = attach_vision(self)
        self.pick = attach_pick(self)
        self.calibration = attach_calibration(self)
        self.remote = attach_remote(self)
        self.ur = attach_ur(self)

        # [Esc] stops like the STOP button, from any window; [About]; the window's layout
        self.stop_key = StopKey(parent=self)
        self.stop_key.pressed.connect(self.jog.stop_requested)
        self.jog.show_stop_key(STOP_KEY_TEXT)
        self.pick.panel.show_stop_key(STOP_KEY_TEXT)
        self.window.about_requested.connect(self.show_about)
        self.about_dialog: AboutDialog | None = None
        self.layout_store = QtCore.QSettings(str(settings_path().parent / "window.ini"),
                                             QtCore.QSettings.Format.IniFormat)
        self.window.restore_layout(self.layout_store)

    # --- start and stop -----------------------------------------------------------------
    def start(self) -> None:
        ep = self.endpoints
        if self.sim is not None:
            self.log_pane.append("info", f"simulated cell running (pid {self.sim.pid}); "
                                 f"robot ({self.sim.robot_kind}) {self.sim.robot_address[0]}:"
                                 f"{self.sim.robot_address[1]}, gripper ({self.sim.gripper_kind}) "
                                 f"{self.sim.gripper_port}, camera {self.sim.camera_url}")
        self.window.indicators["camera"].set_state("connecting", ep.camera)
        self.pane.set_source(ep.camera if len(ep.camera) < 48 else "…" + ep.camera[-46:])
        try:
            thread, worker = start_capture(ep.camera, max_fps=self.settings.camera.max_fps,
                                           on_frame=self.vision.track_frame)
        except Exception as exc:  # a camera that does not open: say so, stay up
            self._camera_error(str(exc))
        else:
            self._capture = (thread, worker)
            worker.opened.connect(self._camera_opened)
            worker.errored.connect(self._camera_error)
            worker.frame_ready.connect(self._pull_frame, QtCore.Qt.ConnectionType.QueuedConnection)
        if ep.robot is not None:
            self.robot.connect_to(*ep.robot)
        else:
            self.log_pane.append("warning", "no robot configured (settings: robot.port)")
        if ep.gripper:
            self.gripper.open_port(ep.gripper)
        else:
            self.log_pane.append("warning", "no gripper configured (settings: gripper.port)")

    @QtCore.Slot()
    def shutdown(self) -> None:
        if self._shut:
            return
        self._shut = True
        self.stop_key.uninstall()
        self.window.save_layout(self.layout_store)
        if self._capture is not None:
            self._capture[1].frame_ready.disconnect(self._pull_frame)
        if self.remote is not None:
            self.remote.shutdown()
        self.calibration.shutdown()
        if self.ur is not None:
            self.ur.shutdown()
        self.pick.shutdown()
        self.vision.shutdown()
        if self._capture is not None:
            stop_capture(*self._capture)
            self._capture = None
        self.robot.close()
        self.gripper.close()

    @QtCore.Slot()
    def show_about(self) -> AboutDialog:
        ep = self.endpoints
        devices = device_lines(self.settings, camera=ep.camera, robot=ep.robot,
                               gripper=ep.gripper, simulated=self.sim is not None)
        if self.about_dialog is None:
            self.about_dialog = AboutDialog(versions(), devices, parent=self.window)
        self.about_dialog.show()
        self.about_dialog.raise_()
        return self.about_dialog

    # --- camera -------------------------------------------------------------------------
    def _camera_opened(self, description: str) -> None:
        self.window.indicators["camera"].set_state("connected", description)
        self.pane.clear_message()
        self.log_pane.append("info", f"camera: {description}")

    def _camera_error(self, message: str) -> None:
        self.window.indicators["camera"].set_state("error", message)
        self.pane.show_message(f"camera: {message}")
        self.log_pane.append("error", f"camera: {message}")

    @QtCore.Slot(int)
    def _pull_frame(self, _seq: int = -1) -> None:
        """Show the newest frame (on each ``frame_ready``; the seq it carries may already
        be superseded, so the worker's latest frame is taken)."""
        if self._capture is None:
            return
        frame = self._capture[1].latest()
        if frame is None or frame.seq == self._last_seq:
            return
        self._last_seq = frame.seq
        self.frames_received += 1
        self.pane.set_frame(frame.image)
        self.latest_frame = frame
        self.frame_shown.emit(frame)

    def latest(self):
        """The newest frame the console has, or None."""
        return None if self._capture is None else self._capture[1].latest()

    # --- links --------------------------------------------------------------------------
    def _on_link_state(self, name: str, state: str) -> None:
        shown = state if state in ("connected", "connecting", "disconnected") else "error"
        detail = (f"{self.endpoints.robot[0]}:{self.endpoints.robot[1]}"
                  if name == "robot" and self.endpoints.robot else (self.endpoints.gripper or ""))
        link = self.robot if name == "robot" else self.gripper
        if state != "connected" and link.retry_reason:
            detail += f"\nlast attempt: {link.retry_reason}"
        self.window.indicators[name].set_state(shown, detail)
        on = state == "connected"
        if name == "robot":
            self.jog.set_robot_enabled(on)
        else:
            self.jog.set_gripper_enabled(on)

    def _on_pose(self, pose: Pose) -> None:
        self.last_pose = pose
        self.jog.set_pose(pose)

    def _report(self, what: str, cmd) -> None:
        cmd.failed.connect(lambda why: self.log_pane.append("error", f"{what} failed: {why}"))

    @QtCore.Slot(str, float)
    def jog_by(self, axis: str, delta_mm: float) -> None:
        if self.last_pose is None:
            self.log_pane.append("warning", "jog: the robot's pose is not known yet")
            return
        p = self.last_pose
        target = Pose(p.x + (delta_mm if axis == "x" else 0.0),
                      p.y + (delta_mm if axis == "y" else 0.0),
                      p.z + (delta_mm if axis == "z" else 0.0), p.rx, p.ry, p.rz)
        self.log_pane.append("info", f"jog {axis} {delta_mm:+.1f} mm")
        self._report(f"jog {axis}", self.robot.move_linear(target, self.settings.robot.speed_mm_s))

    @QtCore.Slot()
    def go_home(self) -> None:
        self.log_pane.append("info", "home")
        self._report("home", self.robot.move_linear(Pose(*self.settings.robot.home_pose),
                                                    self.settings.robot.speed_mm_s))

    @QtCore.Slot()
    def open_gripper(self) -> None:
        self._report("open", self.gripper.open_fingers())

    @QtCore.Slot(float)
    def close_gripper(self, force_n: float) -> None:
        self._report("close", self.gripper.close_fingers(force_n))

    @QtCore.Slot()
    def emergency_stop(self) -> None:
        self.log_pane.append("warning", "STOP pressed: stopping robot and gripper")
        if self.robot.state == "connected":
            self.robot.stop()
        if self.gripper.state == "connected":
            self.gripper.stop_fingers()
