"""Wires teaching and identification into the console.

    [CameraPane] --roi_selected(x, y, w, h)--> [TeachDialog] --save--> [ModelLibrary on disk]
        --> [LibraryWidget.reload] --models_changed--> [IdentifyWorker.set_models]
    [Console.latest()] --newest frame, when idle--> [IdentifyWorker (QThread)]
        --identified(VisionResult)--> [overlays, MatchView, LibraryWidget status]
                                  --> VisionController.detections (readout, pick)
    [IdentifyWorker] --errored--> [LogPane];  [LibraryWidget] --problem--> [LogPane]
    [IdentifyWorker] --identified--> [Tracker.verify]   (accepted detections seed tracks)
    [CaptureWorker (capture thread)] --on_frame--> [Tracker.step]
    [Console.frame_shown(frame)] --Tracker.state(seq)--> [TrackOverlay]
                                                     --> tracks_changed (readout)
The pick and the 3-D position take ``identified`` results only, never a track.

Built by :func:`attach_vision` at the end of ``Console.__init__``; stopped by
``Console.shutdown``.
"""

from __future__ import annotations

import collections
import time

from PySide6 import QtCore, QtWidgets

from services.gripper.forces import default_force_n
from services.paths import library_dir
from services.vision.features import DetectorSettings
from services.vision.models import ModelLibrary, Thresholds
from services.vision.results import Identification
from services.vision.tracking import Tracker
from services.vision_worker import VisionResult, start_vision, stop_vision
from widgets.library import LibraryWidget
from widgets.overlays import (
    DetectionOverlay,
    HeatMapOverlay,
    KeypointOverlay,
    MatchView,
    TrackOverlay,
    add_toggle,
    best_detection,
)
from widgets.teach_dialog import TeachDialog

__all__ = ["VisionController", "attach_vision"]


def _status_of(ident: Identification, name: str) -> str:
    d = best_detection(ident, name)
    if d is None:
        return "not seen"
    colour = "" if d.colour_score is None else f", colour {d.colour_score:.0f}"
    if d.accepted:
        return f"seen ✓ {d.inliers} inliers{colour}"
    return f"✗ {d.reason.value} ({d.inliers} inliers{colour})"


class VisionController(QtCore.QObject):
    """Owns the model library, the vision worker, the teach dialog and the overlays.

    Parameters
    ----------
    console : app.composition.Console
    """

    detections = QtCore.Signal(object)   # VisionResult of every identified frame
    models_changed = QtCore.Signal(object)
    tracks_changed = QtCore.Signal(object)   # TrackedFrame of every shown frame

    def __init__(self, console, *, parent: QtCore.QObject | None = None) -> None:
        super().__init__(parent if parent is not None else console)
        self.console = console
        settings = console.settings
        window, pane = console.window, console.pane
        self.detector = DetectorSettings.from_settings(settings.vision)
        self.thresholds = Thresholds.from_settings(settings.vision)
        self.grip_force_n = default_force_n(settings.gripper)
        self.library = ModelLibrary(library_dir(settings.vision.library_dir))
        self.latest_result: VisionResult | None = None
        self.results_received = 0
        self.teach_dialog: TeachDialog | None = None
        self.reteach_name: str | None = None
        self._shut = False

        # [library panel] and [match view]
        self.library_widget = LibraryWidget(self.library)
        window.add_side_panel(self.library_widget, stretch=1)
        self.match_view = MatchView()
        window.add_bottom_tab(self.match_view, "Matches")

        # [overlays] on the pane, each toggled from the pane's bar and the View menu
        self.keypoints = KeypointOverlay(pane.view_box)
        self.outlines = DetectionOverlay(pane.view_box)
        self.tracks = TrackOverlay(pane.view_box)
        # the capture thread steps it (Console.start hands track_frame to the worker)
        self.tracker = Tracker()
        self._track_error = ""     # set in the capture thread, reported in this one
        self._track_error_said = ""
        #: (frame timestamp, time its overlay was drawn), monotonic s, newest last
        self.overlay_log: collections.deque = collections.deque(maxlen=2000)
        self.heat_map = HeatMapOverlay(pane.view_box)
        bar, menu = pane.overlay_bar, window.view_menu
        self.toggles = {
            "keypoints": add_toggle(bar, menu, "Keypoints", checked=True,
                                    tooltip="The frame's keypoints as small circles"),
            "outlines": add_toggle(bar, menu, "Outlines", checked=True,
                                   tooltip="Outline, centre and angle of each object on "
                                           "every frame: solid green verified by the "
                                           "newest identification, dashed amber followed "
                                           "by optical flow only; red: rejected "
                                           "candidates"),
            "heat_map": add_toggle(bar, menu, "Heat map", checked=False,
                                   tooltip="Back projection of the selected model's "
                                           "hue–saturation histogram"),
            "matches": add_toggle(bar, menu, "Matches", checked=True,
                                  tooltip="Model crop beside the frame with match lines "
                                          "(the Matches tab)"),
        }
        self.toggles["keypoints"].toggled.connect(self.keypoints.set_visible)
        self.toggles["outlines"].toggled.connect(self.outlines.set_visible)
        self.toggles["outlines"].toggled.connect(self.tracks.set_visible)
        self.toggles["heat_map"].toggled.connect(self._heat_toggled)
        self.toggles["matches"].toggled.connect(self._matches_toggled)
        self.rate_label = QtWidgets.QLabel("vision: –")
        self.rate_label.setObjectName("vision_rate")
        self.rate_label.setToolTip("Identifications per second and the time of the last one")
        window.statusBar().addPermanentWidget(self.rate_label)

        # [vision worker] on the console's newest frame
        # in a child process (no GIL shared with the GUI), capped so the pane keeps rate
        self.thread, self.worker = start_vision(console.latest, detector=self.detector,
                                                isolate=True,
                                                max_rate_hz=console.settings.vision.max_rate_hz)
        self.worker.identified.connect(self._on_result)
        # a bound method of this GUI-thread QObject, not a lambda: PySide runs a plain
        # callable connected to a worker's signal in the worker's thread
        self.worker.errored.connect(self._on_vision_error)
        self.worker.rate_changed.connect(self._on_rate)
        console.frame_shown.connect(self._on_frame_shown)

        # [teaching] pane drag -> dialog -> library -> worker
        pane.roi_selected.connect(self.open_teach_dialog)
        pane.teach_mode_changed.connect(self._teach_mode_changed)
        lw = self.library_widget
        lw.problem.connect(console.log_pane.append)
        lw.models_changed.connect(self._on_models)
        lw.teach_requested.connect(self._teach_new)
        lw.reteach_requested.connect(self._reteach)
        lw.selection_changed.connect(self.match_view.set_model)
        lw.selection_changed.connect(self.heat_map.set_model)
        lw.reload()
        n = len(lw.models)
        console.log_pane.append("info", f"model library {self.library.root}: {n} model"
                                f"{'' if n == 1 else 's'} ({self.detector.name})")

    # --- models and teaching ------------------------------------------------------------
    def _on_models(self, models) -> None:
        self.worker.set_models(models)
        self.tracker.clear()
        self.models_changed.emit(models)

    def _teach_new(self) -> None:
        self.reteach_name = None
        self.console.pane.set_teach_mode(True)
        self.console.log_pane.append("info", "teach: drag a box around the object")

    def _reteach(self, name: str) -> None:
        self.reteach_name = name
        self.console.pane.set_teach_mode(True)
        self.console.log_pane.append("info", f"re-teach “{name}”: drag a box around it")

    def _teach_mode_changed(self, on: bool) -> None:
        if not on:  # leaving teach mode ends a pending re-teach
            self.reteach_name = None

    @QtCore.Slot(object)
    def open_teach_dialog(self, roi) -> TeachDialog | None:
        """Open the teach dialog on the shown frame for a box the operator dragged."""
        image = self.console.pane.last_frame
        if image is None or image.ndim != 3:
            self.console.log_pane.append("warning", "teach: no colour frame to teach from yet")
            return None
        if self.teach_dialog is not None:
            self.teach_dialog.close()
        reteach = None
        if self.reteach_name:
            reteach = next((m for m in self.library_widget.models
                            if m.name == self.reteach_name), None)
        dlg = TeachDialog(image, roi, self.library, detector=self.detector,
                          thresholds=self.thresholds, grip_force_n=self.grip_force_n,
                          reteach=reteach, parent=self.console.window)
        dlg.saved.connect(self._on_saved)
        dlg.finished.connect(lambda _r, d=dlg: self._dialog_closed(d))
        self.teach_dialog = dlg
        dlg.open()
        return dlg

    def _on_saved(self, model) -> None:
        verb = "re-taught" if self.reteach_name else "taught"
        self.console.log_pane.append(
            "info", f"{verb} “{model.name}”: {model.n_keypoints} keypoints, box "
            f"{model.roi[2]}×{model.roi[3]} at ({model.roi[0]}, {model.roi[1]})")
        self.reteach_name = None
        self.library_widget.reload(select=model.name)
        self.console.pane.set_teach_mode(False)

    def _dialog_closed(self, dlg: TeachDialog) -> None:
        if self.teach_dialog is dlg:
            self.teach_dialog = None
        dlg.deleteLater()
        self.console.pane.view_box.show_band(None)

    # --- results ------------------------------------------------------------------------
    @QtCore.Slot(object)
    def _on_result(self, result: VisionResult) -> None:
        if self._shut:
            return
        self.latest_result = result
        self.results_received += 1
        ident = result.identification
        self.tracker.verify(result)
        if self.toggles["keypoints"].isChecked():
            self.keypoints.update(ident)
        if self.toggles["outlines"].isChecked():
            self.outlines.update(ident, accepted=False)   # accepted: tracks, every frame
        if self.toggles["heat_map"].isChecked():
            self.heat_map.update(ident)
        if self.toggles["matches"].isChecked():
            self.match_view.update_result(result)
        for m in result.models:
            self.library_widget.set_status(m.name, _status_of(ident, m.name))
        self.rate_label.setText(f"vision: {self.worker.rate_hz:.1f} Hz · "
                                f"{result.elapsed_ms:.0f} ms")
        self.detections.emit(result)

    def track_frame(self, frame) -> None:
        """Step the tracker on a captured frame (the capture thread's hook). A failure
        is kept for the log (said once) instead of reaching the camera's error path."""
        try:
            self.tracker.step(frame)
        except Exception as exc:
            self._track_error = f"{type(exc).__name__}: {exc}"
            self.tracker.clear()
        else:
            self._track_error = ""

    @QtCore.Slot(object)
    def _on_frame_shown(self, frame) -> None:
        if self._shut:
            return
        err = self._track_error
        if err != self._track_error_said:
            self._track_error_said = err
            if err:
                self.console.log_pane.append("error", f"tracking stopped on frame "
                                             f"{frame.seq}: {err}; overlays wait for the "
                                             f"next identification")
        tracked = self.tracker.state(frame.seq)
        if tracked is None:
            return
        if self.toggles["outlines"].isChecked():
            self.tracks.update(tracked)
        self.overlay_log.append((frame.timestamp, time.monotonic()))
        for end in tracked.ended:
            self.console.log_pane.append("info", f"tracking: {end.model_name} lost on frame "
                                         f"{end.seq}: {end.reason}")
        self.tracks_changed.emit(tracked)

    @QtCore.Slot(str)
    def _on_vision_error(self, message: str) -> None:
        self.console.log_pane.append("error", f"vision: {message}")

    def _on_rate(self, hz: float) -> None:
        last = self.latest_result.elapsed_ms if self.latest_result is not None else 0.0
        self.rate_label.setText(f"vision: {hz:.1f} Hz · {last:.0f} ms")

    def _heat_toggled(self, on: bool) -> None:
        self.worker.set_back_projections(on)
        self.heat_map.set_visible(on)

    def _matches_toggled(self, on: bool) -> None:
        tabs = self.console.window.bottom_tabs
        i = tabs.indexOf(self.match_view)
        tabs.setTabVisible(i, on)
        if on:
            tabs.setCurrentIndex(i)

    # --- stop ---------------------------------------------------------------------------
    def shutdown(self) -> None:
        """Stop the vision worker and close the teach dialog (idempotent)."""
        if self._shut:
            return
        self._shut = True
        if self.teach_dialog is not None:
            self.teach_dialog.close()
        if not stop_vision(self.thread, self.worker):
            self.console.log_pane.append("error", "vision: the worker did not stop in 5 s")


def attach_vision(console) -> VisionController:
    """Build teaching and identification into a console (see the module diagram)."""
    return VisionController(console)
