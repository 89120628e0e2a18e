"""Runs a calibration view plan on the robot, and the job threads that compute for it.

    [plan.next_stage] --poses--> move_linear(speed) --DONE--> settle --> get_pose
        --> first frame captured after the reply --> [compute thread: plan.measure]
        --> next pose ... --> [plan.finish] --> finished(result, "")

Every motion goes through the console's robot link (its safety check applies); a pose
the link or the controller refuses is skipped, any other failure, a STOP or
:meth:`ViewPlanRun.cancel` ends the run.
"""

from __future__ import annotations

import functools
import time

import numpy as np
from PySide6 import QtCore

from services.calibration.plan import STAY, PlanView
from services.geometry import matrix_to_pose, pose_to_matrix
from services.vision.calibration import CalibrationError, CornerResult

__all__ = ["JobThread", "ViewPlanRun", "same_view"]

# ------------------------------------------------------------------ worker and sequencing

class _JobWorker(QtCore.QObject):
    done = QtCore.Signal(int, object)
    failed = QtCore.Signal(int, str)

    @QtCore.Slot(int, object)
    def run(self, token: int, job) -> None:
        try:
            result = job()
        except CalibrationError as exc:  # the thread boundary: every failure is reported
            self.failed.emit(token, str(exc))
        except Exception as exc:  # noqa: BLE001
            self.failed.emit(token, f"{type(exc).__name__}: {exc}")
        else:
            self.done.emit(token, result)


class JobThread(QtCore.QObject):
    """Runs callables one after another in its own QThread; results come back as calls
    in the GUI thread. ``busy`` tells whether a job is waiting or running."""

    _submit = QtCore.Signal(int, object)

    def __init__(self, name: str, *, parent: QtCore.QObject | None = None) -> None:
        super().__init__(parent)
        self.thread = QtCore.QThread()
        self.thread.setObjectName(name)
        self.worker = _JobWorker()
        self.worker.moveToThread(self.thread)
        self._submit.connect(self.worker.run)
        self.worker.done.connect(self._on_done)
        self.worker.failed.connect(self._on_failed)
        self._next = 1
        self._callbacks: dict[int, tuple] = {}
        self.thread.start()

    @property
    def busy(self) -> bool:
        return bool(self._callbacks)

    def submit(self, job, on_done, on_failed) -> int:
        token, self._next = self._next, self._next + 1
        self._callbacks[token] = (on_done, on_failed)
        self._submit.emit(token, job)
        return token

    def _on_done(self, token: int, result) -> None:
        cb = self._callbacks.pop(token, None)
        if cb is not None:
            cb[0](result)

    def _on_failed(self, token: int, message: str) -> None:
        cb = self._callbacks.pop(token, None)
        if cb is not None:
            cb[1](message)

    def stop(self, timeout_s: float = 10.0) -> bool:
        """Drop pending callbacks, quit the thread (after its running job) and wait."""
        self._callbacks.clear()
        self.thread.quit()
        return bool(self.thread.wait(int(timeout_s * 1000)))


class ViewPlanRun(QtCore.QObject):
    """Moves the robot through a plan's poses, stage by stage, and measures each view.

    At each pose: motion done, ``settle_s``, ``get_pose()`` (the reached pose is what
    counts), then frames captured after that reply are measured in the compute thread
    until two successive ones agree within ``steady_px`` (at most ``max_tries`` more;
    else the view is skipped). A pose the link or the controller refuses (unsafe,
    unreachable) is skipped; any other failure, a STOP or :meth:`cancel` ends the run.

    Signals
    -------
    progress(int visited, int planned, str step)
    view_measured(object image, object CornerResult, object PlanView or None)
    finished(object result or None, str error)   error "" on success
    """

    progress = QtCore.Signal(int, int, str)
    view_measured = QtCore.Signal(object, object, object)
    finished = QtCore.Signal(object, str)

    def __init__(self, robot, latest, compute: JobThread, plan, *, speed_mm_s: float,
                 home_pose=None, settle_s: float = 0.25, frame_timeout_s: float = 3.0,
                 steady_px: float = 0.5, max_tries: int = 5,
                 parent: QtCore.QObject | None = None) -> None:
        super().__init__(parent)
        self.robot, self.latest, self.compute, self.plan = robot, latest, compute, plan
        self.speed_mm_s, self.home_pose = float(speed_mm_s), home_pose
        self.settle_s, self.frame_timeout_s = float(settle_s), float(frame_timeout_s)
        self.steady_px, self.max_tries = float(steady_px), int(max_tries)
        self.views: list[PlanView] = []
        self.running = False
        self.visited = 0
        self.skipped: list[str] = []
        self.unsteady_frames = 0  # frames that disagreed with the one before (diagnostics)
        self.duration_s = 0.0
        self._token = 0
        self._queue: list = []
        self._cmd = None  # keeps the PendingCommand alive until it ends
        self._t0 = 0.0
        self._frame_after = 0.0
        self._reached: np.ndarray | None = None
        self._previous: tuple[int, CornerResult] | None = None
        self._tries = 0
        self._wait_t0 = 0.0
        self._frame_timer = QtCore.QTimer(self)
        self._frame_timer.setInterval(15)
        self._frame_timer.timeout.connect(self._poll_frame)

    def _guard(self, fn):
        token = self._token

        @functools.wraps(fn)
        def call(*a):
            if self.running and token == self._token:
                fn(*a)
        return call

    # --- start and stop -----------------------------------------------------------------
    def start(self) -> None:
        self.running, self._token, self._t0 = True, self._token + 1, time.monotonic()
        self.views, self.visited, self.skipped, self.unsteady_frames = [], 0, [], 0
        if self.home_pose is not None:
            self._report("going home first")
            self._move(pose_to_matrix(self.home_pose), self._request_stage)
        else:
            self._request_stage()

    def cancel(self, reason: str = "cancelled by the operator") -> None:
        """Stop the robot at once and end the run (no result)."""
        if not self.running:
            return
        self.robot.stop()
        self._end(None, reason)

    def _end(self, result, error: str) -> None:
        self.running = False
        self._token += 1
        self._frame_timer.stop()
        self.duration_s = time.monotonic() - self._t0
        self.finished.emit(result, error)

    def _fail(self, message: str) -> None:
        if self.running:
            self._end(None, message)

    def _report(self, step: str) -> None:
        total = max(self.plan.expected_views, self.visited + len(self._queue))
        self.progress.emit(self.visited, total, step)

    # --- stages -------------------------------------------------------------------------
    def _request_stage(self) -> None:
        self.compute.submit(functools.partial(self.plan.next_stage, list(self.views)),
                            self._guard(self._on_stage), self._guard(self._fail))

    def _on_stage(self, poses) -> None:
        if poses:
            self._queue = list(poses)
            self._visit_next()
            return
        self._report(f"calibrating from {len(self.views)} views…")
        self.compute.submit(functools.partial(self.plan.finish, list(self.views)),
                            self._guard(lambda r: self._end(r, "")), self._guard(self._fail))

    def _visit_next(self) -> None:
        if not self._queue:
            self._request_stage()
            return
        target = self._queue.pop(0)
        self.visited += 1
        if target is STAY:
            self._report(f"view {self.visited}: from where the robot is")
            self._read_pose()
        else:
            p = matrix_to_pose(target)
            self._report(f"view {self.visited}: moving to ({p.x:.0f}, {p.y:.0f}, {p.z:.0f}) mm, "
                         f"({p.rx:.0f}, {p.ry:.0f}, {p.rz:.0f}) deg")
            self._move(target, self._read_pose)

    # --- one view -----------------------------------------------------------------------
    def _move(self, target: np.ndarray, then) -> None:
        cmd = self.robot.move_linear(matrix_to_pose(target), self.speed_mm_s)
        self._cmd = cmd
        settle = self._guard(lambda: QtCore.QTimer.singleShot(
            round(self.settle_s * 1000), self, self._guard(then)))
        cmd.done.connect(lambda _r: settle())
        cmd.failed.connect(self._guard(self._move_failed))

    def _move_failed(self, why: str) -> None:
        if "unsafe target refused" in why or "(UNREACHABLE)" in why:
            self.skipped.append(why)
            self._visit_next()
        else:
            self._fail(f"motion failed: {why}")

    def _read_pose(self) -> None:
        cmd = self.robot.get_pose()
        self._cmd = cmd
        cmd.done.connect(self._guard(self._on_pose))
        cmd.failed.connect(self._guard(lambda why: self._fail(f"reading the robot's pose "
                                                              f"failed: {why}")))

    def _on_pose(self, pose) -> None:
        self._reached = pose_to_matrix(pose)
        self._frame_after = time.monotonic()
        self._previous, self._tries = None, 0
        self._wait_frame()

    def _wait_frame(self) -> None:
        self._wait_t0 = time.monotonic()
        self._frame_timer.start()

    def _poll_frame(self) -> None:
        frame = self.latest()
        if frame is not None and frame.timestamp > self._frame_after and (
                self._previous is None or frame.seq > self._previous[0]):
            self._frame_timer.stop()
            self.compute.submit(functools.partial(self.plan.measure, frame.image, self._reached),
                                self._guard(lambda r: self._on_measured(frame, r)),
                                self._guard(self._fail))
        elif time.monotonic() - self._wait_t0 > self.frame_timeout_s:
            self._frame_timer.stop()
            self._fail(f"no camera frame within {self.frame_timeout_s:g} s after the robot "
                       "stopped")

    def _on_measured(self, frame, measured) -> None:
        # A frame's timestamp is when it was read, not when it was exposed: a stream that
        # fell behind can hand over a frame from during the motion. Only a view that two
        # successive frames agree on is kept.
        res, view = measured
        previous, self._previous = self._previous, (frame.seq, res)
        if previous is None or not same_view(previous[1], res, tol_px=self.steady_px):
            self._tries += 1
            self.unsteady_frames += previous is not None
            if self._tries <= self.max_tries:
                self._wait_frame()
                return
            self.skipped.append(f"view {self.visited}: the image did not hold still over "
                                f"{self.max_tries + 1} frames")
            view = None
        if view is not None:
            self.views.append(view)
        self.view_measured.emit(frame.image, res, view)
        self._visit_next()


def same_view(a: CornerResult, b: CornerResult, *, tol_px: float) -> bool:
    """Whether two detections show the board at the same place (within ``tol_px`` RMS),
    or both show none."""
    if not (a.found and b.found):
        return not a.found and not b.found
    d = np.asarray(a.corners, dtype=float) - np.asarray(b.corners, dtype=float)
    return bool(np.sqrt(np.mean(np.sum(d ** 2, axis=1))) <= tol_px)
