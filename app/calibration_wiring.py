"""Wires the calibration wizard into the console: corner finding, view plans, saving.

    [Calibration… menu] --> [CalibrationWizard]            (sim: board on the table)
    [Console.latest()] --4 Hz, newest frame, when idle--> [preview JobThread]
        --CornerResult--> [CameraPage preview, Capture enabled]
    [CameraPage] --capture/calibrate/save--> views --> [compute JobThread: Zhang] --> page
    [CameraPage "Robot views"], [HandEyePage "Run view plan"] --> [ViewPlanRun]
        --move_linear(speed)/settle/get_pose--> [RobotLink]   (the link's safety check)
        --frame captured after the pose--> [compute JobThread: corners, board pose]
        --stages--> [plan: probe/lift/orbit, ring about the board] --> calibrateHandEye
    [Save] --> OpenCV YAML (services.paths) --> [PickController.calibration] (reloaded)

The plans (``services.calibration.plan``) and their run on the robot
(``services.calibration.run``) are in their own modules; this one builds them, the two
job threads and the wizard, and connects them. Every pose goes through ``console.robot`` at the settings' speed; Cancel
(or the console's STOP) stops the robot at once.
"""

from __future__ import annotations

import functools
import time

import numpy as np
from PySide6 import QtCore, QtGui

from services import paths
from services.calibration.coverage import board_outline, coverage_hint, repeated_view
from services.calibration.plan import CameraViewsPlan, HandEyePlan
from services.calibration.run import JobThread, ViewPlanRun, same_view
from services.geometry import CameraIntrinsics
from services.pick.cell_calibration import CalibrationMissing, load_cell_calibration
from services.vision.calibration import (
    BoardSpec,
    CalibrationError,
    CameraCalibration,
    CornerResult,
    HandEyeCalibration,
    calibrate_camera,
    detect_corners,
    load_camera_calibration,
    save_camera_calibration,
    save_hand_eye,
)
from widgets.calibration_wizard import CalibrationWizard

__all__ = ["CalibrationController", "attach_calibration"]

_DUPLICATE_PX = 8.0  # a view whose corners moved less than this on average is a repeat
_STEADY_PX = 1.0  # a preview this close (RMS) to the one before is held still


class CalibrationController(QtCore.QObject):
    """Owns the calibration wizard, its two job threads and its view plans.

    Parameters
    ----------
    console : app.composition.Console

    Attributes
    ----------
    goal_views, min_views : int
        The camera page's progress target and minimum (12 and 6).
    camera_plan_orbits, hand_eye_orbits, hand_eye_ring : int
        Sizes of the robot view plans (tests make them smaller).

    Signals
    -------
    calibration_saved(object)
        ``(camera YAML path or None, hand-eye YAML path or None)`` after a save.
    """

    calibration_saved = QtCore.Signal(object)

    def __init__(self, console, *, parent: QtCore.QObject | None = None) -> None:
        super().__init__(parent if parent is not None else console)
        self.console = console
        c = console.settings.calibration
        self.board = BoardSpec(c.board_cols, c.board_rows, c.square_mm)
        self.camera_path = paths.intrinsics_path(c.intrinsics_file)
        self.hand_eye_path = paths.hand_eye_path(c.hand_eye_file)
        self.goal_views, self.min_views = 12, 6
        self.camera_plan_orbits, self.hand_eye_orbits, self.hand_eye_ring = 5, 4, 6
        self.settle_s = 0.25
        self.wizard: CalibrationWizard | None = None
        self.run: ViewPlanRun | None = None
        self.last_run: ViewPlanRun | None = None
        self.camera_result: CameraCalibration | None = None
        self.camera_saved = False
        self.hand_eye_result: HandEyeCalibration | None = None
        self._preview: JobThread | None = None
        self._compute: JobThread | None = None
        self._corners: list[np.ndarray] = []
        self._size: tuple[int, int] | None = None
        self.last_preview = None  # (Frame, CornerResult) of the newest preview
        self.preview_steady = False  # it agrees with the one before
        self._last_seq = -1
        self._shut = False
        self._timer = QtCore.QTimer(self)
        self._timer.setInterval(250)  # a few Hz: corner finding, not the camera rate
        self._timer.timeout.connect(self._tick)

        self.action = QtGui.QAction("&Calibration…", console.window)
        self.action.setToolTip("Camera and hand-eye calibration with the chessboard")
        self.action.triggered.connect(self.open_wizard)
        bar = console.window.menuBar()
        menu = next((a.menu() for a in bar.actions()
                     if a.menu() is not None and a.text().replace("&", "") == "Tools"), None)
        (menu or bar.addMenu("&Tools")).addAction(self.action)
        self.calibration_saved.connect(lambda _p: self._apply_to_pick())

    def log(self, level: str, message: str) -> None:
        self.console.log_pane.append(level, f"calibration: {message}")

    # --- opening and closing ------------------------------------------------------------
    @QtCore.Slot()
    def open_wizard(self) -> CalibrationWizard:
        """Open the wizard (or raise it); on the simulated cell the board is put down."""
        if self.wizard is not None:
            self.wizard.raise_()
            self.wizard.activateWindow()
            return self.wizard
        b = self.board
        wiz = CalibrationWizard(b.cols, b.rows, goal_views=self.goal_views,
                                min_views=self.min_views, parent=self.console.window)
        self.wizard = wiz
        self._preview = JobThread("calibration-preview", parent=self)
        self._compute = JobThread("calibration-compute", parent=self)
        board_text = f"{b.cols} × {b.rows} inner corners, {b.square_mm:g} mm squares"
        if self.console.sim is not None:
            try:
                self.console.sim.control("mode", mode="calibration")
                note = (f"Simulated cell: the chessboard ({board_text}) is now on the table and "
                        "the objects are put away; they come back when this wizard closes. "
                        "Jog the robot between views, or let “Robot views” pose it.")
                self.log("info", "simulated cell: chessboard on the table")
            except Exception as exc:  # noqa: BLE001  (the sim process may be gone)
                note = f"Simulated cell: could not put the chessboard down: {exc}"
                self.log("error", note)
        else:
            note = (f"Put the chessboard ({board_text}) flat on the table under the camera. "
                    "Move the board between views, or let “Robot views” pose the robot.")
        cp, hp = wiz.camera_page, wiz.hand_eye_page
        cp.set_setup_note(note)
        cp.capture_requested.connect(self.capture)
        cp.clear_requested.connect(self.clear_views)
        cp.calibrate_requested.connect(self.calibrate_camera)
        cp.save_requested.connect(self.save_camera)
        cp.robot_views_requested.connect(self.run_camera_plan)
        cp.robot_stop_requested.connect(self.cancel_run)
        hp.run_requested.connect(self.run_hand_eye_plan)
        hp.cancel_requested.connect(self.cancel_run)
        hp.save_requested.connect(self.save_hand_eye)
        wiz.closed.connect(self._on_closed)
        self.console.jog.stop_requested.connect(self._on_estop)
        self._update_views()
        self._update_intrinsics_source()
        self._timer.start()
        wiz.show()
        return wiz

    def _on_closed(self) -> None:
        self.cancel_run("the wizard was closed")
        self._timer.stop()
        try:
            self.console.jog.stop_requested.disconnect(self._on_estop)
        except (RuntimeError, TypeError):
            pass
        for jt in (self._preview, self._compute):
            if jt is not None and not jt.stop():
                self.log("error", f"{jt.thread.objectName()} did not stop in 10 s")
        self._preview = self._compute = None
        if self.console.sim is not None and not self._shut:
            try:
                self.console.sim.control("mode", mode="objects")
                self.log("info", "simulated cell: chessboard put away, objects back")
            except Exception as exc:  # noqa: BLE001
                self.log("error", f"simulated cell: could not put the objects back: {exc}")
        wiz, self.wizard = self.wizard, None
        if wiz is not None:
            wiz.deleteLater()

    def shutdown(self) -> None:
        """Cancel a running plan, close the wizard and stop its threads (idempotent)."""
        if self._shut:
            return
        self._shut = True
        if self.wizard is not None:
            self.wizard.close()
            if self.wizard is not None:  # close() did not finish it (never shown)
                self._on_closed()
        self._timer.stop()

    # --- live preview -------------------------------------------------------------------
    def _tick(self) -> None:
        if self.wizard is None or self._preview is None or self._preview.busy:
            return
        if self.run is not None:  # the plan's own views are shown meanwhile
            return
        frame = self.console.latest()
        if frame is None or frame.seq == self._last_seq:
            return
        self._last_seq = frame.seq
        self._preview.submit(functools.partial(detect_corners, frame.image, self.board),
                             lambda res, f=frame: self._on_preview(f, res),
                             lambda msg: self.log("error", f"corner finding: {msg}"))

    def _on_preview(self, frame, res: CornerResult) -> None:
        if self.wizard is None or self.run is not None:
            return
        previous = self.last_preview
        self.preview_steady = previous is not None and same_view(previous[1], res,
                                                                 tol_px=_STEADY_PX)
        self.last_preview = (frame, res)
        self.wizard.camera_page.show_preview(frame.image, res, steady=self.preview_steady)
        self.wizard.hand_eye_page.show_view(frame.image, res)

    # --- camera page --------------------------------------------------------------------
    def _update_views(self) -> None:
        if self.wizard is None:
            return
        outlines = [board_outline(c, self.board) for c in self._corners]
        self.wizard.camera_page.set_views(len(self._corners), outlines,
                                          coverage_hint(self._corners, self._size))

    def _add_view(self, corners: np.ndarray, size: tuple[int, int]) -> str:
        """Keep a view's corners; "" or why it was refused."""
        if self._size is not None and size != self._size:
            return (f"the view is {size[0]} x {size[1]} px, the views so far are "
                    f"{self._size[0]} x {self._size[1]} px")
        repeat = repeated_view(corners, self._corners, tol_px=_DUPLICATE_PX)
        if repeat is not None:
            k, shift = repeat
            return (f"this view is nearly view {k + 1} again (corners moved {shift:.1f} px "
                    "on average); move the board or the camera first")
        self._corners.append(np.array(corners, dtype=np.float32))
        self._size = size
        self._update_views()
        return ""

    @QtCore.Slot()
    def capture(self) -> bool:
        """Keep the newest previewed view if its corners were found (Capture view)."""
        page = self.wizard.camera_page if self.wizard else None
        if self.last_preview is None or not self.last_preview[1].found:
            if page:
                page.show_message("warning", "no board corners in the newest view")
            return False
        frame, res = self.last_preview
        if not self.preview_steady:
            page.show_message("warning", "the board is moving in the image: hold still")
            return False
        age = time.monotonic() - frame.timestamp
        if age > 1.5:
            page.show_message("warning", f"the previewed view is {age:.1f} s old; wait for "
                              "a fresh one")
            return False
        why = self._add_view(res.corners, res.image_size)
        if why:
            page.show_message("warning", why)
            return False
        page.show_message("", f"view {len(self._corners)} captured")
        return True

    @QtCore.Slot()
    def clear_views(self) -> None:
        self._corners, self._size = [], None
        self._update_views()
        if self.wizard:
            self.wizard.camera_page.show_message("", "views cleared")

    @QtCore.Slot()
    def calibrate_camera(self) -> None:
        """Zhang's calibration of the kept views, in the compute thread."""
        if self.wizard is None or self._compute is None or self.run is not None:
            return
        if len(self._corners) < self.min_views:
            self.wizard.camera_page.show_message(
                "warning", f"needs {self.min_views} views, {len(self._corners)} so far")
            return
        n = len(self._corners)
        self.wizard.camera_page.set_busy(True, f"calibrating from {n} views…")
        t0 = time.monotonic()
        job = functools.partial(calibrate_camera, list(self._corners), self.board, self._size,
                                fix_k3=True)
        self._compute.submit(job, lambda r: self._on_camera(r, time.monotonic() - t0),
                             self._on_camera_failed)

    def _on_camera(self, calib: CameraCalibration, elapsed_s: float) -> None:
        self.camera_result, self.camera_saved = calib, False
        i = calib.intrinsics
        self.log("info", f"camera calibrated from {calib.n_views} views in {elapsed_s:.1f} s: "
                 f"RMS {calib.rms_px:.3f} px, fx {i.fx:.2f}, fy {i.fy:.2f}, cx {i.cx:.2f}, "
                 f"cy {i.cy:.2f} px")
        if self.wizard is not None:
            page = self.wizard.camera_page
            page.set_busy(False, f"calibrated in {elapsed_s:.1f} s")
            page.show_result(calib)
            self._update_intrinsics_source()

    def _on_camera_failed(self, message: str) -> None:
        self.log("error", f"camera calibration failed: {message}")
        if self.wizard is not None:
            self.wizard.camera_page.set_busy(False)
            self.wizard.camera_page.show_message("error", f"calibration failed: {message}")

    @QtCore.Slot()
    def save_camera(self) -> str | None:
        if self.camera_result is None:
            return None
        try:
            path = save_camera_calibration(self.camera_path, self.camera_result)
        except (CalibrationError, OSError) as exc:
            self.wizard.camera_page.show_message("error", f"could not save: {exc}")
            return None
        self.camera_saved = True
        self.log("info", f"camera calibration saved to {path}")
        if self.wizard is not None:
            self.wizard.camera_page.show_saved(str(path))
            self._update_intrinsics_source()
        if self.hand_eye_path.is_file():
            self.log("warning", f"{self.hand_eye_path} was made with the previous intrinsics; "
                     "run the hand-eye page again")
        self.calibration_saved.emit((path, None))
        return str(path)

    # --- plans --------------------------------------------------------------------------
    def _workspace(self):
        r = self.console.settings.robot
        return tuple(r.workspace_min_mm), tuple(r.workspace_max_mm)

    def _start_run(self, plan, *, home: bool) -> ViewPlanRun | None:
        c = self.console
        why = ""
        if self.run is not None:
            why = "a view plan is already running"
        elif c.robot.state != "connected":
            why = "the robot is not connected"
        elif getattr(c, "pick", None) is not None and c.pick.sequence.running:
            why = "a pick is running"
        if why:
            self.log("warning", f"{plan.name} not started: {why}")
            return None
        run = ViewPlanRun(c.robot, c.latest, self._compute, plan,
                          speed_mm_s=c.settings.robot.speed_mm_s,
                          home_pose=c.settings.robot.home_pose if home else None,
                          settle_s=self.settle_s, parent=self)
        self.run = run
        c.jog.set_robot_enabled(False)
        self.log("info", f"{plan.name} started ({plan.expected_views} views planned, "
                 f"{c.settings.robot.speed_mm_s:g} mm/s)")
        run.start()
        return run

    def _run_ended(self, run: ViewPlanRun, error: str) -> None:
        self.run, self.last_run = None, run
        c = self.console
        c.jog.set_robot_enabled(c.robot.state == "connected")
        n = len(run.skipped)
        skipped = f", {n} pose{'' if n == 1 else 's'} refused and skipped" if n else ""
        if error:
            self.log("warning" if "cancel" in error or "closed" in error else "error",
                     f"{run.plan.name} ended after {run.duration_s:.1f} s: {error}")
        else:
            unsteady = (f"; {run.unsteady_frames} frames disagreed with the one before and "
                        "were not used" if run.unsteady_frames else "")
            self.log("info", f"{run.plan.name} done in {run.duration_s:.1f} s: {run.visited} "
                     f"poses, {len(run.views)} views with the board{skipped}{unsteady}")

    @QtCore.Slot()
    def run_camera_plan(self) -> ViewPlanRun | None:
        """Pose the robot for camera views (the camera page's "Robot views")."""
        if self.wizard is None:
            return None
        lo, hi = self._workspace()
        run = self._start_run(CameraViewsPlan(self.board, orbits=self.camera_plan_orbits,
                                              lo=lo, hi=hi), home=False)
        if run is None:
            self.wizard.camera_page.show_message("warning", "robot views not started (see log)")
            return None
        page = self.wizard.camera_page
        page.set_robot_running(True)
        run.progress.connect(lambda _d, _t, text: page.show_message("", text))

        def measured(image, res, view):
            page.show_preview(image, res)
            if view is not None:
                why = self._add_view(view.corners, view.image_size)
                if why:
                    self.log("info", f"robot view not kept: {why}")

        def ended(_result, error):
            self._run_ended(run, error)
            if self.wizard is not None:
                page.set_robot_running(False)
                page.show_message("warning" if error else "",
                                  error or f"robot views done in {run.duration_s:.1f} s")
        run.view_measured.connect(measured)
        run.finished.connect(ended)
        return run

    def _intrinsics(self) -> tuple[CameraIntrinsics | None, str]:
        if self.camera_result is not None:
            r = self.camera_result
            state = "saved" if self.camera_saved else "not saved yet"
            return r.intrinsics, (f"Intrinsics from page 1 (fx {r.intrinsics.fx:.1f} px, RMS "
                                  f"{r.rms_px:.3f} px, {state}).")
        try:
            cam = load_camera_calibration(self.camera_path)
        except CalibrationError as exc:
            return None, f"No intrinsics yet: calibrate the camera on page 1 ({exc})."
        return cam.intrinsics, (f"Intrinsics from {self.camera_path} (fx "
                                f"{cam.intrinsics.fx:.1f} px, RMS {cam.rms_px:.3f} px).")

    def _update_intrinsics_source(self) -> None:
        if self.wizard is None:
            return
        intr, text = self._intrinsics()
        if intr is not None and not self.board.orientable:
            intr, text = None, (f"A {self.board.cols} × {self.board.rows} board cannot be used "
                                "for hand-eye: cols + rows must be odd (e.g. 9 × 6).")
        self.wizard.hand_eye_page.set_intrinsics_source(text, usable=intr is not None)

    @QtCore.Slot(bool)
    def run_hand_eye_plan(self, go_home: bool = True) -> ViewPlanRun | None:
        """The hand-eye page's "Run view plan"."""
        if self.wizard is None:
            return None
        intr, text = self._intrinsics()
        page = self.wizard.hand_eye_page
        if intr is None:
            page.show_message("warning", text)
            return None
        lo, hi = self._workspace()
        plan = HandEyePlan(self.board, intr, orbits=self.hand_eye_orbits,
                           ring=self.hand_eye_ring, lo=lo, hi=hi)
        run = self._start_run(plan, home=go_home)
        if run is None:
            page.show_message("warning", "view plan not started (see the log)")
            return None
        self.hand_eye_result = None
        page.show_result(None)
        page.set_running(True)
        page.show_message("", "")
        run.progress.connect(page.set_progress)
        run.view_measured.connect(lambda image, res, view: page.show_view(image, res))

        def ended(result, error):
            self._run_ended(run, error)
            if self.wizard is None:
                return
            page.set_running(False)
            if error:
                page.show_message("warning" if "cancel" in error else "error", error)
                page.set_progress(run.visited, max(run.visited, plan.expected_views), "stopped")
                return
            self.hand_eye_result = result
            page.set_progress(run.visited, run.visited,
                              f"done in {run.duration_s:.1f} s ({len(run.views)} views)")
            page.show_result(result)
            t = np.asarray(result.T_flange_cam)[:3, 3]
            self.log("info", f"hand-eye: camera at ({t[0]:.2f}, {t[1]:.2f}, {t[2]:.2f}) mm on "
                     f"the flange; board spread {result.translation_spread_mm:.2f} mm / "
                     f"{result.rotation_spread_deg:.3f} deg RMS, reprojection "
                     f"{result.reprojection_rms_px:.3f} px")
        run.finished.connect(ended)
        return run

    @QtCore.Slot()
    def cancel_run(self, reason: str = "cancelled by the operator") -> None:
        if self.run is not None:
            self.run.cancel(reason)

    def _on_estop(self) -> None:
        self.cancel_run("stopped by the console's STOP")

    @QtCore.Slot()
    def save_hand_eye(self) -> str | None:
        """Save the mount (and page 1's intrinsics if not saved: they belong together)."""
        if self.hand_eye_result is None or self.wizard is None:
            return None
        written = []
        try:
            if self.camera_result is not None and not self.camera_saved:
                written.append(save_camera_calibration(self.camera_path, self.camera_result))
                self.camera_saved = True
                self.wizard.camera_page.show_saved(str(written[-1]))
            written.append(save_hand_eye(self.hand_eye_path, self.hand_eye_result))
        except (CalibrationError, OSError) as exc:
            self.wizard.hand_eye_page.show_message("error", f"could not save: {exc}")
            return None
        text = "saved " + " and ".join(str(p) for p in written)
        self.log("info", text)
        self.wizard.hand_eye_page.show_saved(text)
        self._update_intrinsics_source()
        self.calibration_saved.emit((written[0] if len(written) == 2 else None, written[-1]))
        return str(written[-1])

    # --- the rest of the console --------------------------------------------------------
    def _apply_to_pick(self) -> None:
        """Give the pick sequence the saved files (after its running cycle, if any)."""
        pick = getattr(self.console, "pick", None)
        if pick is None:
            return
        try:
            cal = load_cell_calibration(self.console.settings.calibration)
        except CalibrationMissing as exc:
            self.log("info", f"the pick keeps its calibration until both files exist ({exc})")
            return
        except CalibrationError as exc:
            self.log("error", f"the pick cannot use the saved files: {exc}")
            return
        if pick.sequence.running:
            self.log("info", "the new calibration applies after the running pick")
            pick.finished.connect(self._apply_after_pick, QtCore.Qt.ConnectionType.SingleShotConnection)
            return
        pick.calibration = pick.sequence.calibration = cal
        pick.panel.set_available("")
        self.console.log_pane.append("info", f"pick: now uses {cal.description}")

    def _apply_after_pick(self, _result) -> None:
        self._apply_to_pick()


def attach_calibration(console) -> CalibrationController:
    """Add the calibration wizard (menu Tools → Calibration…) to a console."""
    return CalibrationController(console)
