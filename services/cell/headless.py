"""The cell without windows: links, capture, vision and the pick sequence on one
QCoreApplication event loop.

    [camera stream] --Frame--> [capture worker] --latest()--> [vision worker]
        --identified--> [PickSequence] --commands--> [robot link] [gripper link]

The parts are built by ``app`` (:mod:`app.headless_pick`, :mod:`app.serve`) and handed
in; :class:`HeadlessCell` connects them, waits for them and stops them.
"""

from __future__ import annotations

import sys
import time

from PySide6 import QtCore

__all__ = ["HeadlessCell", "wait_until", "process_events"]


def process_events(app, seconds: float) -> None:
    """Run the event loop for ``seconds``."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        app.processEvents(QtCore.QEventLoop.ProcessEventsFlag.AllEvents, 20)
        time.sleep(0.002)


def wait_until(app, predicate, timeout_s: float) -> bool:
    """Run the event loop until ``predicate()`` or the timeout; True if it held."""
    end = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > end:
            return False
        app.processEvents(QtCore.QEventLoop.ProcessEventsFlag.AllEvents, 20)
        time.sleep(0.002)
    return True


class HeadlessCell:
    """Links, capture, vision and the pick sequence of one cell, without windows.

    Parameters
    ----------
    settings : Settings
    robot, gripper : RobotLinkLike, GripperLinkLike
        Not yet connected (:meth:`connect` reaches the devices).
    capture : (QThread, CaptureWorker)
        Started (``services.camera.worker.start_capture``).
    vision : (QThread, IdentifyWorker)
        Started on the capture worker's ``latest``.
    sequence : PickSequence
        Over ``robot``, ``gripper`` and the vision worker.
    log : callable(level, message), optional
        Every link, sequence and worker message also goes here.
    """

    def __init__(self, settings, *, robot, gripper, capture, vision, sequence,
                 log=None) -> None:
        self.app = QtCore.QCoreApplication.instance() or QtCore.QCoreApplication(sys.argv[:1])
        self.settings = settings
        self.messages: list[tuple[str, str]] = []
        self._log = log or (lambda level, msg: None)
        self.robot, self.gripper = robot, gripper
        self.capture, self.vision, self.sequence = capture, vision, sequence
        for part in (robot, gripper, sequence):
            part.log.connect(self._on_log)
        self.capture[1].errored.connect(self._on_camera_error)
        self.vision[1].errored.connect(self._on_vision_error)
        self._closed = False

    def connect(self, robot_address, gripper_port) -> None:
        """Reach the robot at ``(host, port)`` and open the gripper's serial device."""
        if robot_address is not None:
            self.robot.connect_to(*robot_address)
        if gripper_port:
            self.gripper.open_port(gripper_port)

    @property
    def calibration(self):
        return self.sequence.calibration

    def _on_log(self, level: str, message: str) -> None:
        self.messages.append((level, message))
        self._log(level, message)

    # These may run in the capture or vision thread (this class is no QObject); they
    # only append to a list and call the log function, which must be safe there.
    def _on_camera_error(self, message: str) -> None:
        self._on_log("error", f"camera: {message}")

    def _on_vision_error(self, message: str) -> None:
        self._on_log("error", f"vision: {message}")

    def camera_ok(self) -> bool:
        return self.capture[1].latest() is not None

    def wait_ready(self, timeout_s: float = 15.0) -> None:
        """Until both links are up and frames arrive; raises RuntimeError if not."""
        ok = wait_until(self.app, lambda: self.robot.state == "connected"
                        and self.gripper.state == "connected"
                        and self.camera_ok(), timeout_s)
        if not ok:
            raise RuntimeError(f"the cell did not come up in {timeout_s:g} s: robot "
                               f"{self.robot.state}, gripper {self.gripper.state}, camera "
                               f"{'frames' if self.camera_ok() else 'no frames'}")

    def frame_after(self, t: float, timeout_s: float = 5.0):
        """The first captured frame exposed after ``t`` (monotonic s)."""
        latest = self.capture[1].latest
        if not wait_until(self.app, lambda: (f := latest()) is not None and f.exposed > t,
                          timeout_s):
            raise RuntimeError(f"no camera frame within {timeout_s:g} s")
        return latest()

    def run_cycle(self, model, *, place_mm=None, kind: str = "pick", timeout_s: float | None = None,
                  slot: int | None = None, place_pattern: str = ""):
        """Run one pick (or measurement) to its end; returns the PickResult."""
        box: list = []
        self.sequence.finished.connect(box.append)
        try:
            started = (self.sequence.pick(model, place_mm=place_mm, slot=slot,
                                          place_pattern=place_pattern) if kind == "pick"
                       else self.sequence.measure(model))
            if not started:
                raise RuntimeError("a cycle is already running")
            limit = timeout_s or 20 * self.settings.pick.step_timeout_s
            if not wait_until(self.app, lambda: bool(box), limit):
                self.sequence.stop(f"the cycle did not end in {limit:g} s")
                wait_until(self.app, lambda: bool(box), 2.0)
        finally:
            self.sequence.finished.disconnect(box.append)
        return box[0]

    def close(self) -> None:
        """Stop the cycle (the robot with it), the workers and the links."""
        from services.camera.worker import stop_capture
        from services.vision_worker import stop_vision

        if self._closed:
            return
        self._closed = True
        self.sequence.shutdown()
        stop_vision(*self.vision)
        stop_capture(*self.capture)
        self.robot.close()
        self.gripper.close()
        process_events(self.app, 0.05)
