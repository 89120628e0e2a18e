"""The teach dialog: preview the box the operator dragged, name it, save it as a model.

It shows the crop with its keypoints and their count, the object's hue–saturation
histogram (paper, III-B; the background around the box taken out) and the colour
self-check: how much of the box was taken as background, the colour score the taught
box gets on its own model and what its surroundings would score, with a warning when
the box is mostly background or the object has its surroundings' colours (the colour
check could not separate it later). Save stays disabled, and the dialog says why,
while the box is empty, has too few keypoints to be identified later, or the name is
unusable; colour warnings do not block it. For a re-teach the name is fixed and the
new crop replaces the model's (its thresholds and grip force are kept).
"""

from __future__ import annotations

import atexit

import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

from services.vision.colour import DECISION_TEXT
from services.vision.features import DetectorError, DetectorSettings
from services.vision.findability import FindabilityReport, self_test
from services.vision.histogram import TAUGHT_SCORE
from services.vision.models import (
    Model,
    ModelLibrary,
    TeachPreview,
    Thresholds,
    VisionInputError,
    check_name,
    model_from_preview,
    teach,
    teach_preview,
)
from widgets.histogram_image import HistogramView, bgr_to_pixmap

__all__ = ["TeachDialog", "SelfTestThread"]


_RUNNING: set = set()  # self-test threads alive (kept referenced until they end)


@atexit.register
def _stop_running_self_tests() -> None:
    """A self-test still running when the process exits is stopped and waited for: Qt
    aborts the process when a running QThread is destroyed (a dialog dropped without
    closing left one behind, and the test run ended 'Aborted')."""
    for t in list(_RUNNING):
        t.requestInterruption()
        t.wait()
    _RUNNING.clear()


class SelfTestThread(QtCore.QThread):
    """Runs the findability self-test (services.vision.findability) off the GUI thread."""

    progressed = QtCore.Signal(int, int)
    reported = QtCore.Signal(object)  # FindabilityReport
    failed = QtCore.Signal(str)

    def __init__(self, model: Model, image: np.ndarray, roi, detector: DetectorSettings,
                 parent: QtCore.QObject | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("findability self-test")
        self._args = (model, image, roi, detector)

    def run(self) -> None:
        model, image, roi, detector = self._args
        try:
            report = self_test(model, image, roi, detector=detector,
                               progress=lambda i, n: self.progressed.emit(i, n),
                               cancelled=self.isInterruptionRequested)
        except Exception as exc:  # shown in the dialog, never kills the console
            self.failed.emit(f"{type(exc).__name__}: {exc}")
            return
        if not self.isInterruptionRequested():
            self.reported.emit(report)

_CROP_VIEW_PX = 300


class TeachDialog(QtWidgets.QDialog):
    """Preview and save one taught (or re-taught) model.

    Parameters
    ----------
    image : (H, W, 3) uint8
        The BGR frame the box was drawn on (copied).
    roi : (x, y, w, h)
        The box, image pixels.
    library : ModelLibrary
        Where Save writes.
    detector : DetectorSettings, keyword-only
    thresholds : Thresholds, keyword-only
        For a new model (a re-taught one keeps its own); default :class:`Thresholds`.
    grip_force_n : float, keyword-only
        For a new model.
    reteach : Model, optional
        The model whose crop this box replaces.
    parent : QWidget, optional
    """

    saved = QtCore.Signal(object)  # the stored Model

    def __init__(self, image: np.ndarray, roi, library: ModelLibrary, *,
                 detector: DetectorSettings, thresholds: Thresholds | None = None,
                 grip_force_n: float = 8.0, reteach: Model | None = None,
                 parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.image = np.array(image, copy=True)
        self.roi = tuple(roi)
        self.library = library
        self.detector = detector
        self.reteach = reteach
        self.thresholds = (reteach.thresholds if reteach is not None
                           else thresholds or Thresholds())
        self.grip_force_n = reteach.grip_force_n if reteach is not None else grip_force_n
        self.model: Model | None = None
        self.preview: TeachPreview | None = None
        self.setWindowTitle(f"Re-teach “{reteach.name}”" if reteach else "Teach an object")
        self.setObjectName("teach_dialog")

        self.crop_label = QtWidgets.QLabel()
        self.crop_label.setObjectName("teach_crop")
        self.crop_label.setMinimumSize(160, 160)
        self.crop_label.setAlignment(QtCore.Qt.AlignmentFlag.AlignCenter)
        self.crop_label.setStyleSheet("background:#181818;")
        self.count_label = QtWidgets.QLabel()
        self.count_label.setObjectName("teach_keypoints")
        self.histogram = HistogramView()
        self.colour_label = QtWidgets.QLabel()
        self.colour_label.setObjectName("teach_colour")
        self.colour_label.setWordWrap(True)
        self.colour_label.setToolTip(
            f"Colour scores are relative to the model's own: the taught box scores "
            f"{TAUGHT_SCORE:.0f}, a region with half its colour agreement "
            f"{TAUGHT_SCORE / 2:.0f}. The background is estimated from a ring around the "
            "box and taken out of the colour model.")
        self.grasp_label = QtWidgets.QLabel()
        self.grasp_label.setObjectName("teach_grasp")
        self.grasp_label.setWordWrap(True)
        self.grasp_label.setToolTip("The magenta line on the crop: the direction the two "
                                    "fingers close along when this object is picked")
        self.colour_warning = QtWidgets.QLabel()
        self.colour_warning.setObjectName("teach_colour_warning")
        self.colour_warning.setWordWrap(True)
        self.colour_warning.setStyleSheet("color:#e0a030;")
        self.colour_warning.hide()
        self.method_label = QtWidgets.QLabel()
        self.method_label.setObjectName("teach_method")
        self.method_label.setWordWrap(True)
        self.findability_label = QtWidgets.QLabel()
        self.findability_label.setObjectName("teach_findability")
        self.findability_label.setWordWrap(True)
        self.findability_label.setToolTip(
            "The new model is identified in test views made from this frame: the object "
            "turned, at 0.6-1.5x its size, under exposure 0.7 and 1.3, an 8 % white-balance "
            "shift and a 1.5 px blur.")
        self.findability_progress = QtWidgets.QProgressBar()
        self.findability_progress.setObjectName("teach_findability_progress")
        self.findability_progress.hide()
        self.report: FindabilityReport | None = None
        self._self_test: SelfTestThread | None = None
        self.name_edit = QtWidgets.QLineEdit()
        self.name_edit.setObjectName("teach_name")
        self.name_edit.setPlaceholderText("object name, e.g. yellow clip")
        if reteach is not None:
            self.name_edit.setText(reteach.name)
            self.name_edit.setReadOnly(True)
        self.message = QtWidgets.QLabel()
        self.message.setObjectName("teach_message")
        self.message.setWordWrap(True)
        self.buttons = QtWidgets.QDialogButtonBox(
            QtWidgets.QDialogButtonBox.StandardButton.Save
            | QtWidgets.QDialogButtonBox.StandardButton.Cancel)
        self.save_button = self.buttons.button(QtWidgets.QDialogButtonBox.StandardButton.Save)
        self.save_button.setObjectName("teach_save")
        self.buttons.accepted.connect(self.save)
        self.buttons.rejected.connect(self.reject)

        pictures = QtWidgets.QHBoxLayout()
        left = QtWidgets.QVBoxLayout()
        left.addWidget(self.crop_label, 1)
        left.addWidget(self.count_label)
        pictures.addLayout(left, 1)
        pictures.addWidget(self.histogram, 0, QtCore.Qt.AlignmentFlag.AlignTop)
        form = QtWidgets.QFormLayout()
        form.addRow("Name", self.name_edit)
        info = QtWidgets.QLabel(
            f"box {self.roi[2]}×{self.roi[3]} px at ({self.roi[0]}, {self.roi[1]}) · "
            f"{detector.name} · min inliers {self.thresholds.min_inliers}, "
            f"min colour {self.thresholds.min_colour_score:.0f}, grip {self.grip_force_n:.1f} N")
        info.setWordWrap(True)
        lay = QtWidgets.QVBoxLayout(self)
        lay.addLayout(pictures, 1)
        lay.addWidget(info)
        lay.addWidget(self.colour_label)
        lay.addWidget(self.grasp_label)
        lay.addWidget(self.colour_warning)
        lay.addWidget(self.method_label)
        lay.addWidget(self.findability_label)
        lay.addWidget(self.findability_progress)
        lay.addLayout(form)
        lay.addWidget(self.message)
        lay.addWidget(self.buttons)
        self.name_edit.textChanged.connect(self._update_save)
        self._existing = set()
        self._make_preview()
        self._update_save()

    # --- preview ------------------------------------------------------------------------
    def _make_preview(self) -> None:
        self._existing = {m.name for m in self.library.load()[0]}
        try:
            self.preview = teach_preview(self.image, self.roi, detector=self.detector,
                                         thresholds=self.thresholds)
        except (VisionInputError, DetectorError, ValueError) as exc:
            self.preview = None
            self.count_label.setText("no preview")
            self.histogram.set_image(None)
            self.crop_label.setText("—")
            self.colour_label.setText("")
            self.grasp_label.setText("")
            self.colour_warning.hide()
            self._problem = f"Cannot teach this box: {exc}"
            return
        p = self.preview
        n = len(p.keypoints)
        self.count_label.setText(f"{n} keypoints (at least {p.min_keypoints} needed)")
        self.crop_label.setPixmap(self._crop_with_keypoints(p))
        self.histogram.set_image(p.histogram_image)
        self.colour_label.setText(self._colour_text(p))
        self.grasp_label.setText(self._grasp_text(p))
        warnings = p.colour_problems()
        self.colour_warning.setText("\n".join(warnings))
        self.colour_warning.setVisible(bool(warnings))
        self._problem = "" if p.method is not None else (
            f"Too few keypoints: {n} found, at least {p.min_keypoints} are needed "
            f"(2 × min inliers {self.thresholds.min_inliers}), and the box's colour gives "
            "no clear outline of one object. Drag a larger or more textured box, or a box "
            "around the whole object.")
        self.method_label.setText(self._method_text(p))
        if p.method is not None:
            self._start_self_test(p)

    @staticmethod
    def _method_text(p: TeachPreview) -> str:
        if p.method == "features":
            how = f"Identified by features ({len(p.keypoints)} keypoints ≥ {p.min_keypoints})."
        elif p.method == "shape":
            how = (f"Texture-poor: {len(p.keypoints)} keypoints < {p.min_keypoints}, so it is "
                   "identified by its colour region and outline shape (turned and scaled "
                   "to fit).")
        else:
            how = "Neither enough keypoints nor a clear outline: it cannot be identified."
        return f"{how} The {DECISION_TEXT}; the heat map shows the paper's 16 × 16 " \
               "back projection."

    # --- findability self-test -----------------------------------------------------------
    def _start_self_test(self, p: TeachPreview) -> None:
        try:
            model = model_from_preview(p, name="self-test", thresholds=self.thresholds,
                                       grip_force_n=self.grip_force_n)
        except VisionInputError as exc:
            self.findability_label.setText(f"Findability self-test not run: {exc}")
            return
        self.findability_label.setText("Findability self-test: running…")
        self.findability_progress.setValue(0)
        self.findability_progress.show()
        # not the dialog's child: a dialog dropped without closing must not take a running
        # thread with it (Qt aborts); the thread lets itself go when it ends
        t = SelfTestThread(model, self.image, self.roi, self.detector)
        _RUNNING.add(t)
        t.finished.connect(lambda: _RUNNING.discard(t))
        t.progressed.connect(self._on_self_test_progress)
        t.reported.connect(self._on_self_test_report)
        t.failed.connect(self._on_self_test_failed)
        self._self_test = t
        t.start()

    @QtCore.Slot(int, int)
    def _on_self_test_progress(self, done: int, total: int) -> None:
        self.findability_progress.setMaximum(total)
        self.findability_progress.setValue(done)
        self.findability_label.setText(f"Findability self-test: {done} of {total} test views…")

    @QtCore.Slot(object)
    def _on_self_test_report(self, report: FindabilityReport) -> None:
        self.report = report
        self.findability_progress.hide()
        text = report.summary()
        self.findability_label.setText(f"Findability: {text[0].upper()}{text[1:]}.")
        ok = report.found == report.total
        self.findability_label.setStyleSheet("" if ok else "color:#e0a030;")

    @QtCore.Slot(str)
    def _on_self_test_failed(self, message: str) -> None:
        self.findability_progress.hide()
        self.findability_label.setText(f"Findability self-test failed: {message}")

    def _stop_self_test(self) -> None:
        t = self._self_test
        if t is not None:
            t.requestInterruption()
            t.wait()
            self._self_test = None

    def done(self, result: int) -> None:  # accept and reject end here
        self._stop_self_test()
        super().done(result)

    def closeEvent(self, event: QtGui.QCloseEvent) -> None:  # noqa: N802 (Qt's name)
        self._stop_self_test()
        super().closeEvent(event)

    @staticmethod
    def _colour_text(p: TeachPreview) -> str:
        c = p.colour
        if c.background_share is None:
            where = "no room for a background ring around the box: the whole box is the " \
                    "object's colour"
        elif c.background_like:
            where = "the box has its surroundings' colours: the whole box is kept"
        else:
            where = (f"background {100 * c.background_share:.0f} % of the box (what matches "
                     f"the {c.ring_px} px ring around it), taken out of the colour model")
        around = "no surroundings to score" if c.ring_score is None else \
            f"its surroundings score {c.ring_score:.0f}"
        return (f"Colour self-check: {around} against the object's colour (the taught box "
                f"{TAUGHT_SCORE:.0f}, min colour {p.min_colour_score:.0f}); {where}.")

    @staticmethod
    def _grasp_text(p: TeachPreview) -> str:
        if p.axis is not None:
            return (f"Grip: the fingers close across the object's short side "
                    f"({p.axis.short_px:.0f} of {p.axis.long_px:.0f} px), found from its "
                    "outline in the box (magenta line).")
        h, w = p.crop.shape[:2]
        side = "width" if w <= h else "height"
        return ("Grip: no outline of the whole object was found in this box, so the fingers "
                f"will close along the box's shorter side (its {side}, magenta line). That "
                "is right only if the box is square to the object: to have the outline "
                "used, drag the box around the whole object with some table around it.")

    def _crop_with_keypoints(self, p: TeachPreview) -> QtGui.QPixmap:
        h, w = p.crop.shape[:2]
        scale = max(1.0, min(_CROP_VIEW_PX / w, _CROP_VIEW_PX / h)) if max(w, h) < \
            _CROP_VIEW_PX else _CROP_VIEW_PX / max(w, h)
        pix = bgr_to_pixmap(p.crop).scaled(
            max(1, round(w * scale)), max(1, round(h * scale)),
            QtCore.Qt.AspectRatioMode.IgnoreAspectRatio,
            QtCore.Qt.TransformationMode.SmoothTransformation)
        painter = QtGui.QPainter(pix)
        painter.setRenderHint(QtGui.QPainter.RenderHint.Antialiasing)
        pen = QtGui.QPen(QtGui.QColor(0, 255, 120), 1.5)
        painter.setPen(pen)
        for (x, y), size in zip(p.keypoints.points, p.keypoints.sizes, strict=True):
            # pixel centres at integers: pixel (x, y) spans [x - 0.5, x + 0.5]
            c = QtCore.QPointF((x + 0.5) * scale, (y + 0.5) * scale)
            r = max(2.0, min(0.5 * float(size) * scale, 12.0))
            painter.drawEllipse(c, r, r)
        # the grasp: the line the fingers close along, through the object's centre
        if p.axis is not None:
            a, half = np.radians(p.axis.short_axis_deg), 0.5 * p.axis.short_px + 6
            cx, cy = p.axis.centre_px
        else:
            a, half = (0.0, 0.5 * w) if w <= h else (np.pi / 2, 0.5 * h)
            cx, cy = 0.5 * w, 0.5 * h
        dx, dy = half * np.cos(a), half * np.sin(a)
        painter.setPen(QtGui.QPen(QtGui.QColor(255, 0, 255), 2.5))
        painter.drawLine(QtCore.QPointF((cx - dx) * scale, (cy - dy) * scale),
                         QtCore.QPointF((cx + dx) * scale, (cy + dy) * scale))
        painter.end()
        return pix

    # --- save ---------------------------------------------------------------------------
    def _name_problem(self) -> str:
        if self.reteach is not None:
            return ""
        text = self.name_edit.text()
        if not text.strip():
            return "Name the object to save it."
        try:
            name = check_name(text)
        except VisionInputError as exc:
            return str(exc)
        if name in self._existing:
            return f"A model named “{name}” exists: choose another name, or re-teach it " \
                   "from the library."
        return ""

    def _update_save(self) -> None:
        problem = self._problem or self._name_problem()
        self.save_button.setEnabled(not problem)
        self.message.setText(problem)
        self.message.setStyleSheet("color:#e0a030;" if problem else "")

    @QtCore.Slot()
    def save(self) -> None:
        """Teach the model from the box and store it; the dialog closes on success."""
        if not self.save_button.isEnabled():
            return
        try:
            if self.reteach is not None:
                model = teach(self.image, self.roi, name=self.reteach.name,
                              detector=self.detector, thresholds=self.thresholds,
                              grip_force_n=self.grip_force_n)
                self.library.add(model, replace=True)
            else:
                model = teach(self.image, self.roi, name=self.name_edit.text(),
                              detector=self.detector, thresholds=self.thresholds,
                              grip_force_n=self.grip_force_n)
                self.library.add(model)
        except (VisionInputError, DetectorError, OSError) as exc:
            self.message.setText(f"Not saved: {exc}")
            self.message.setStyleSheet("color:#ff5a50;")
            return
        self.model = model
        self.saved.emit(model)
        self.accept()
