"""The calibration wizard: camera intrinsics, then the camera's mount on the flange.

Page 1 (camera) shows the live view with the chessboard corners found in it, the views
captured so far (their outlines, the image areas they cover), the progress count, and
after "Calibrate" the RMS reprojection error, fx, fy, cx, cy and the distortion.
Page 2 (hand-eye) shows the robot's view plan running (each view with its corners, a
progress bar), then the camera's pose on the flange and the residual the operator reads:
how far the board, seen through each view, seems to move in the base frame.

The wizard only shows and asks: ``app.calibration_wiring`` finds corners in a worker
thread, moves the robot and calibrates, and calls the ``show_*`` / ``set_*`` slots.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtGui, QtWidgets

from services.geometry import matrix_to_pose
from services.vision.calibration import CameraCalibration, CornerResult, HandEyeCalibration

__all__ = ["BoardPreview", "CameraPage", "HandEyePage", "CalibrationWizard"]

_PREVIEW_SCALE = 0.5  # the preview draws a half-size copy; corners are scaled to it
_NAN2 = np.array([[np.nan, np.nan]])


def _row_brushes(rows: int, cols: int) -> list:
    """One colour per board row, as OpenCV's drawChessboardCorners does."""
    out = []
    for j in range(rows):
        c = QtGui.QColor.fromHsvF((j / max(rows, 1)) * 0.8, 0.9, 1.0)
        out += [pg.mkBrush(c)] * cols
    return out


class BoardPreview(QtWidgets.QWidget):
    """A half-size image with the detected corners and the captured views' outlines.

    Items are made once and updated (pyqtgraph's performance notes).

    Parameters
    ----------
    cols, rows : int
        The board's inner corners.
    """

    def __init__(self, cols: int, rows: int, *, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.cols, self.rows = int(cols), int(rows)
        self.view = pg.GraphicsView(background=QtGui.QColor(24, 24, 24))
        self.view_box = pg.ViewBox(lockAspect=True, invertY=True, enableMenu=False)
        self.view_box.setMouseEnabled(False, False)
        self.view.setCentralItem(self.view_box)
        self.image_item = pg.ImageItem(axisOrder="row-major")
        self.view_box.addItem(self.image_item)
        self.outlines = pg.PlotCurveItem(pen=pg.mkPen((90, 200, 255, 150), width=1),
                                         connect="finite")
        self.grid = pg.PlotCurveItem(pen=pg.mkPen((255, 255, 255, 160), width=1))
        self.corners = pg.ScatterPlotItem(size=6, pen=pg.mkPen(None))
        self.first_corner = pg.ScatterPlotItem(size=12, symbol="o", brush=pg.mkBrush(None),
                                               pen=pg.mkPen((255, 255, 255), width=2))
        for item in (self.outlines, self.grid, self.corners, self.first_corner):
            self.view_box.addItem(item, ignoreBounds=True)
        self._brushes = _row_brushes(self.rows, self.cols)
        self.view_box.setRange(QtCore.QRectF(0, 0, 320, 240), padding=0)
        self._shape: tuple[int, int] | None = None
        self.corners_shown = 0
        lay = QtWidgets.QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.view)
        self.setMinimumSize(340, 260)

    def show_view(self, image_bgr: np.ndarray, corners: np.ndarray | None) -> None:
        """Show a (H, W, 3) uint8 BGR frame and its (N, 2) corners (full-size pixels)."""
        small = cv2.resize(image_bgr, None, fx=_PREVIEW_SCALE, fy=_PREVIEW_SCALE,
                           interpolation=cv2.INTER_AREA)
        self.image_item.setImage(small[..., ::-1] if small.ndim == 3 else small,
                                 autoLevels=False, levels=(0, 255))
        if small.shape[:2] != self._shape:
            self._shape = small.shape[:2]
            self.view_box.setRange(QtCore.QRectF(0, 0, small.shape[1], small.shape[0]),
                                   padding=0)
        if corners is None or len(corners) != self.cols * self.rows:
            self.corners.setData([], [])
            self.first_corner.setData([], [])
            self.grid.setData([], [])
            self.corners_shown = 0
            return
        # OpenCV puts pixel centres at integers; the image item's pixel i spans [i, i + 1]
        p = (np.asarray(corners, dtype=float) + 0.5) * _PREVIEW_SCALE
        self.corners.setData(p[:, 0], p[:, 1], brush=self._brushes)
        self.first_corner.setData(p[:1, 0], p[:1, 1])
        self.grid.setData(p[:, 0], p[:, 1])
        self.corners_shown = len(p)

    def set_outlines(self, quads: list[np.ndarray]) -> None:
        """Outlines of the captured views: each (4, 2) outer corners, full-size pixels."""
        if not quads:
            self.outlines.setData([], [])
            return
        parts = []
        for q in quads:
            q = (np.asarray(q, dtype=float) + 0.5) * _PREVIEW_SCALE
            parts += [q, q[:1], _NAN2]
        pts = np.concatenate(parts)
        self.outlines.setData(pts[:, 0], pts[:, 1])


def _value_label(name: str) -> QtWidgets.QLabel:
    lab = QtWidgets.QLabel("–")
    lab.setObjectName(name)
    lab.setTextInteractionFlags(QtCore.Qt.TextInteractionFlag.TextSelectableByMouse)
    return lab


def _note(text: str = "", name: str = "") -> QtWidgets.QLabel:
    lab = QtWidgets.QLabel(text)
    lab.setWordWrap(True)
    if name:
        lab.setObjectName(name)
    return lab


def _set_level(label: QtWidgets.QLabel, level: str, text: str) -> None:
    colour = {"error": "#d04040", "warning": "#c08000", "ok": "#2f9e44"}.get(level, "")
    label.setStyleSheet(f"color: {colour};" if colour else "")
    label.setText(text)


class CameraPage(QtWidgets.QWizardPage):
    """Page 1: collect chessboard views, calibrate the intrinsics, save the YAML.

    Parameters
    ----------
    cols, rows : int
        Inner corners of the board.
    goal_views, min_views : int
        The progress count's target and the least views "Calibrate" accepts.

    Signals
    -------
    capture_requested(), clear_requested(), calibrate_requested(), save_requested(),
    robot_views_requested(), robot_stop_requested()
    """

    capture_requested = QtCore.Signal()
    robot_views_requested = QtCore.Signal()
    robot_stop_requested = QtCore.Signal()
    clear_requested = QtCore.Signal()
    calibrate_requested = QtCore.Signal()
    save_requested = QtCore.Signal()

    def __init__(self, cols: int, rows: int, *, goal_views: int = 12, min_views: int = 6,
                 parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.setTitle("Camera: intrinsics and distortion")
        self.setSubTitle(f"Show the {cols} × {rows} chessboard at different places and "
                         "tilts; capture a view whenever its corners are drawn.")
        self.goal_views, self.min_views = int(goal_views), int(min_views)
        self.views = 0
        self._found = False
        self._busy = False
        self._has_result = False
        self._robot_running = False

        self.setup_note = _note(name="setup_note")
        self.preview = BoardPreview(cols, rows)
        self.detect_status = _note("waiting for the camera…", "detect_status")
        self.progress = QtWidgets.QProgressBar()
        self.progress.setObjectName("views_progress")
        self.progress.setRange(0, self.goal_views)
        self.progress.setFormat(f"%v / {self.goal_views} views (minimum {self.min_views})")
        self.coverage = _note("", "coverage_hint")
        self.capture_button = QtWidgets.QPushButton("Capture view")
        self.capture_button.setToolTip("Keep this view (only when its corners are found)")
        self.robot_button = QtWidgets.QPushButton("Robot views")
        self.robot_button.setToolTip("Let the robot pose the camera over the board (start "
                                     "with the whole board in view) and keep each view")
        self.clear_button = QtWidgets.QPushButton("Clear views")
        self.calibrate_button = QtWidgets.QPushButton("Calibrate")
        self.save_button = QtWidgets.QPushButton("Save")
        self.busy_bar = QtWidgets.QProgressBar()
        self.busy_bar.setRange(0, 0)  # busy: no known end
        self.busy_bar.setTextVisible(False)
        self.busy_bar.setMaximumHeight(10)
        self.busy_bar.hide()
        self.message = _note("", "camera_message")

        self.result = {k: _value_label(k) for k in ("rms", "fx", "fy", "cx", "cy", "dist",
                                                    "worst_view")}
        form = QtWidgets.QFormLayout()
        for key, text in (("rms", "RMS reprojection"), ("fx", "fx"), ("fy", "fy"),
                          ("cx", "cx"), ("cy", "cy"), ("dist", "k1 k2 p1 p2 k3"),
                          ("worst_view", "Worst view")):
            form.addRow(text, self.result[key])
        self.saved_path = _note("", "camera_saved_path")
        result_box = QtWidgets.QGroupBox("Result")
        rl = QtWidgets.QVBoxLayout(result_box)
        rl.addLayout(form)
        rl.addWidget(self.saved_path)

        buttons = QtWidgets.QHBoxLayout()
        for b in (self.capture_button, self.robot_button, self.clear_button,
                  self.calibrate_button, self.save_button):
            buttons.addWidget(b)
        right = QtWidgets.QVBoxLayout()
        right.addWidget(self.progress)
        right.addWidget(self.coverage)
        right.addLayout(buttons)
        right.addWidget(self.busy_bar)
        right.addWidget(self.message)
        right.addWidget(result_box)
        right.addStretch(1)
        left = QtWidgets.QVBoxLayout()
        left.addWidget(self.preview, 1)
        left.addWidget(self.detect_status)
        body = QtWidgets.QHBoxLayout()
        body.addLayout(left, 3)
        body.addLayout(right, 2)
        lay = QtWidgets.QVBoxLayout(self)
        lay.addWidget(self.setup_note)
        lay.addLayout(body, 1)

        self.capture_button.clicked.connect(self.capture_requested)
        self.clear_button.clicked.connect(self.clear_requested)
        self.robot_button.clicked.connect(self._robot_clicked)
        self.calibrate_button.clicked.connect(self.calibrate_requested)
        self.save_button.clicked.connect(self.save_requested)
        self._update_buttons()

    def _robot_clicked(self) -> None:
        if self._robot_running:
            self.robot_stop_requested.emit()
        else:
            self.robot_views_requested.emit()

    def _update_buttons(self) -> None:
        idle = not self._busy and not self._robot_running
        self.capture_button.setEnabled(idle and self._found)
        self.robot_button.setEnabled(not self._busy)
        self.robot_button.setText("Stop robot" if self._robot_running else "Robot views")
        self.clear_button.setEnabled(idle and self.views > 0)
        self.calibrate_button.setEnabled(idle and self.views >= self.min_views)
        self.calibrate_button.setToolTip(
            "" if self.views >= self.min_views else
            f"needs at least {self.min_views} views ({self.views} so far)")
        self.save_button.setEnabled(idle and self._has_result)

    # --- shown by the wiring ------------------------------------------------------------
    def set_setup_note(self, text: str) -> None:
        self.setup_note.setText(text)

    def show_preview(self, image_bgr: np.ndarray, res: CornerResult, *,
                     steady: bool = True) -> None:
        """The newest frame with its corners (or the reason none were found).

        Capture is offered only for a board that is found and ``steady`` (it did not
        move since the previous preview).
        """
        self.preview.show_view(image_bgr, res.corners if res.found else None)
        self._found = bool(res.found and steady)
        if res.found and steady:
            _set_level(self.detect_status, "ok", f"board found: {res.message}")
        elif res.found:
            _set_level(self.detect_status, "warning",
                       f"board found ({res.message}) but moving: hold still to capture")
        else:
            _set_level(self.detect_status, "warning", res.message or "no board in view")
        self._update_buttons()

    def set_views(self, n: int, outlines: list[np.ndarray], hint: str) -> None:
        """Progress: ``n`` views kept, their outlines, and what the coverage lacks."""
        self.views = int(n)
        self.progress.setValue(min(self.views, self.goal_views))
        self.progress.setFormat(f"{self.views} / {self.goal_views} views "
                                f"(minimum {self.min_views})")
        self.preview.set_outlines(outlines)
        self.coverage.setText(hint)
        self._update_buttons()

    def set_busy(self, busy: bool, text: str = "") -> None:
        self._busy = bool(busy)
        self.busy_bar.setVisible(self._busy)
        if text:
            _set_level(self.message, "", text)
        self._update_buttons()

    def set_robot_running(self, running: bool) -> None:
        """While the robot poses the camera, only "Stop robot" is offered."""
        self._robot_running = bool(running)
        self._update_buttons()

    def show_message(self, level: str, text: str) -> None:
        _set_level(self.message, level, text)

    def show_result(self, calib: CameraCalibration | None) -> None:
        """The calibration's figures, or dashes (None)."""
        self._has_result = calib is not None
        if calib is None:
            for lab in self.result.values():
                lab.setText("–")
            self.saved_path.setText("")
        else:
            i = calib.intrinsics
            self.result["rms"].setText(f"{calib.rms_px:.3f} px over {calib.n_views} views")
            for key in ("fx", "fy", "cx", "cy"):
                self.result[key].setText(f"{getattr(i, key):.2f} px")
            self.result["dist"].setText(" ".join(f"{v:+.4f}" for v in i.dist))
            if calib.per_view_rms_px:
                k = int(np.argmax(calib.per_view_rms_px))
                self.result["worst_view"].setText(
                    f"view {k + 1}: {calib.per_view_rms_px[k]:.3f} px")
            self.saved_path.setText("not saved yet")
        self._update_buttons()

    def show_saved(self, path: str) -> None:
        _set_level(self.saved_path, "ok", f"saved {path}")


class HandEyePage(QtWidgets.QWizardPage):
    """Page 2: run the robot's view plan over the board, calibrate the mount, save it.

    Signals
    -------
    run_requested(bool go_home_first), cancel_requested(), save_requested()
    """

    run_requested = QtCore.Signal(bool)
    cancel_requested = QtCore.Signal()
    save_requested = QtCore.Signal()

    def __init__(self, cols: int, rows: int, *, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.setTitle("Hand-eye: the camera's pose on the flange (eye-in-hand)")
        self.setSubTitle("The robot views the board from several poses; each view's board "
                         "pose and the robot's pose give the camera's mount.")
        self._running = False
        self._can_run = False
        self._has_result = False
        self.intrinsics_note = _note("", "intrinsics_source")
        self.preview = BoardPreview(cols, rows)
        self.go_home = QtWidgets.QCheckBox("Go home first (the board must be in view there)")
        self.go_home.setChecked(True)
        self.run_button = QtWidgets.QPushButton("Run view plan")
        self.cancel_button = QtWidgets.QPushButton("Cancel plan")
        self.cancel_button.setToolTip("Stop the robot at once and abandon the plan")
        self.save_button = QtWidgets.QPushButton("Save")
        self.progress = QtWidgets.QProgressBar()
        self.progress.setObjectName("plan_progress")
        self.progress.setRange(0, 1)
        self.progress.setValue(0)
        self.progress.setFormat("%v / %m views")
        self.step = _note("", "plan_step")
        self.message = _note("", "hand_eye_message")

        self.result = {k: _value_label(k) for k in (
            "views", "mount_t", "mount_r", "spread_t", "spread_r", "reprojection", "verdict")}
        form = QtWidgets.QFormLayout()
        for key, text in (("views", "Views used"), ("mount_t", "Camera on flange x y z"),
                          ("mount_r", "… rx ry rz"), ("spread_t", "Board spread (translation)"),
                          ("spread_r", "Board spread (rotation)"),
                          ("reprojection", "Corner reprojection"), ("verdict", "Check")):
            form.addRow(text, self.result[key])
        self.result["verdict"].setWordWrap(True)
        self.saved_path = _note("", "hand_eye_saved_path")
        box = QtWidgets.QGroupBox("Result")
        bl = QtWidgets.QVBoxLayout(box)
        bl.addLayout(form)
        bl.addWidget(self.saved_path)

        buttons = QtWidgets.QHBoxLayout()
        for b in (self.run_button, self.cancel_button, self.save_button):
            buttons.addWidget(b)
        right = QtWidgets.QVBoxLayout()
        right.addWidget(self.intrinsics_note)
        right.addWidget(self.go_home)
        right.addLayout(buttons)
        right.addWidget(self.progress)
        right.addWidget(self.step)
        right.addWidget(self.message)
        right.addWidget(box)
        right.addStretch(1)
        body = QtWidgets.QHBoxLayout()
        body.addWidget(self.preview, 3)
        body.addLayout(right, 2)
        lay = QtWidgets.QVBoxLayout(self)
        lay.addLayout(body, 1)

        self.run_button.clicked.connect(lambda: self.run_requested.emit(self.go_home.isChecked()))
        self.cancel_button.clicked.connect(self.cancel_requested)
        self.save_button.clicked.connect(self.save_requested)
        self._update_buttons()

    def _update_buttons(self) -> None:
        self.run_button.setEnabled(self._can_run and not self._running)
        self.cancel_button.setEnabled(self._running)
        self.save_button.setEnabled(self._has_result and not self._running)
        self.go_home.setEnabled(not self._running)

    # --- shown by the wiring ------------------------------------------------------------
    def set_intrinsics_source(self, text: str, *, usable: bool) -> None:
        """Which intrinsics the plan will use; without any the plan cannot run."""
        self._can_run = bool(usable)
        _set_level(self.intrinsics_note, "" if usable else "warning", text)
        self._update_buttons()

    def set_running(self, running: bool) -> None:
        self._running = bool(running)
        self._update_buttons()

    def set_progress(self, done: int, total: int, text: str) -> None:
        """``done`` of ``total`` plan views visited, and what happens now."""
        self.progress.setRange(0, max(1, int(total)))
        self.progress.setValue(int(done))
        self.step.setText(text)

    def show_view(self, image_bgr: np.ndarray, res: CornerResult) -> None:
        self.preview.show_view(image_bgr, res.corners if res.found else None)

    def show_message(self, level: str, text: str) -> None:
        _set_level(self.message, level, text)

    def show_result(self, calib: HandEyeCalibration | None, *, good_mm: float = 2.0,
                    good_deg: float = 0.5) -> None:
        """The mount found and its residual; the check compares the board's spread with
        ``good_mm`` / ``good_deg`` (said in the text)."""
        self._has_result = calib is not None
        if calib is None:
            for lab in self.result.values():
                lab.setText("–")
            self.saved_path.setText("")
            self._update_buttons()
            return
        p = matrix_to_pose(np.asarray(calib.T_flange_cam))
        r = self.result
        r["views"].setText(f"{calib.n_views} ({calib.method})")
        r["mount_t"].setText(f"{p.x:.2f}  {p.y:.2f}  {p.z:.2f} mm")
        r["mount_r"].setText(f"{p.rx:.2f}  {p.ry:.2f}  {p.rz:.2f} deg")
        r["spread_t"].setText(f"{calib.translation_spread_mm:.2f} mm RMS, "
                              f"max {calib.translation_max_mm:.2f} mm")
        r["spread_r"].setText(f"{calib.rotation_spread_deg:.3f} deg RMS, "
                              f"max {calib.rotation_max_deg:.3f} deg")
        rp = calib.reprojection_rms_px
        r["reprojection"].setText("–" if math.isnan(rp) else f"{rp:.3f} px")
        good = calib.translation_max_mm <= good_mm and calib.rotation_max_deg <= good_deg
        _set_level(r["verdict"], "ok" if good else "warning",
                   ("consistent: " if good else "check: ")
                   + f"the board seems to move by at most {calib.translation_max_mm:.2f} mm "
                   f"and {calib.rotation_max_deg:.2f} deg between views (it lies still; "
                   f"aim for under {good_mm:g} mm and {good_deg:g} deg)")
        self.saved_path.setText("not saved yet")
        self._update_buttons()

    def show_saved(self, text: str) -> None:
        _set_level(self.saved_path, "ok", text)


class CalibrationWizard(QtWidgets.QWizard):
    """The two calibration pages in one modeless wizard.

    Parameters
    ----------
    cols, rows : int
        The board's inner corners (settings.calibration).
    goal_views, min_views : int
        Page 1's progress target and minimum.

    Signals
    -------
    closed()
        The wizard was closed (Finish, Cancel or the window's close button).
    """

    closed = QtCore.Signal()

    def __init__(self, cols: int, rows: int, *, goal_views: int = 12, min_views: int = 6,
                 parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.setWindowTitle("Calibration")
        self.setWizardStyle(QtWidgets.QWizard.WizardStyle.ClassicStyle)
        self.setOption(QtWidgets.QWizard.WizardOption.NoBackButtonOnStartPage, True)
        self.setButtonText(QtWidgets.QWizard.WizardButton.FinishButton, "Close")
        self.setButtonText(QtWidgets.QWizard.WizardButton.CancelButton, "Close")
        self.setOption(QtWidgets.QWizard.WizardOption.NoCancelButtonOnLastPage, True)
        self.camera_page = CameraPage(cols, rows, goal_views=goal_views, min_views=min_views)
        self.hand_eye_page = HandEyePage(cols, rows)
        self.addPage(self.camera_page)
        self.addPage(self.hand_eye_page)
        self.resize(1000, 640)
        self.finished.connect(lambda _r: self.closed.emit())
