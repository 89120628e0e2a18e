"""Wires the pick sequence into the console.

    [PickPanel] --pick/measure(name)--> [PickController] --pick(model)--> [PickSequence]
    [PickPanel] --pick_all(name)--> [PickAll] --pick(model, nearest, slot)--> [PickSequence]
    [RunLog.next_slot] --> the place pattern's slot --> [PickPanel slot]
    [LibraryWidget] --models_changed--> [PickPanel rows]
    [PickSequence] --step_started/finished--> [PickPanel step list]
                   --measured--> [XyzReadout]   --force_sample--> [ForcePlot]
                   --finished(PickResult)--> [RunLog (SQLite)] --> [RunLogView]
                   --log--> [LogPane]
    [VisionController.detections] --scores--> [ScorePlot]
    [PickPanel Stop], [JogPanel STOP] --> PickSequence.stop (+ the console's own stop)

The sequence identifies with the console's vision worker (the same identification as
the overlays) and moves through the console's links. Built by :func:`attach_pick` at
the end of ``Console.__init__``; stopped by ``Console.shutdown``.
"""

from __future__ import annotations

import time

from PySide6 import QtCore

from services.pick.calibration_choice import CalibrationRun
from services.pick.cell_calibration import CalibrationMissing, load_cell_calibration
from services.pick.pick_all import PickAll
from services.pick.place_pattern import PlacePattern
from services.pick.results import SUCCESS
from services.pick.sequence import MEASURE_STEPS, PICK_STEPS, PickSequence
from services.run_log import RunLog, RunLogError
from services.vision.calibration import CalibrationError
from widgets.pick_panel import PickPanel
from widgets.plots import PickPlots
from widgets.run_log_view import RunLogView
from widgets.xyz_readout import XyzReadout

__all__ = ["PickController", "attach_pick"]


class PickController(QtCore.QObject):
    """Owns the pick sequence, its panel, the XYZ readout, the plots and the run log.

    Parameters
    ----------
    console : app.composition.Console
        With ``vision`` (the :class:`app.vision_wiring.VisionController`) attached.

    Signals
    -------
    finished(object)
        Each cycle's PickResult, after it is logged.
    """

    finished = QtCore.Signal(object)

    def __init__(self, console, *, parent: QtCore.QObject | None = None) -> None:
        super().__init__(parent if parent is not None else console)
        self.console = console
        settings = console.settings
        self.settings = settings
        self.vision = console.vision
        window = console.window
        self.log = console.log_pane.append
        self.run_log = RunLog()
        self.last_result = None
        self._queued: tuple | None = None
        self._cal_run: CalibrationRun | None = None
        self._t_vision0 = time.monotonic()
        self._shut = False

        # [widgets]
        self.readout = XyzReadout()
        self.panel = PickPanel(steps=PICK_STEPS)
        window.add_side_panel(self.readout)
        window.add_side_panel(self.panel)
        self.plots = PickPlots(min_held_force_n=settings.gripper.min_held_force_n)
        window.add_bottom_tab(self.plots, "Pick plots")
        self.run_log_view = RunLogView(self.run_log)
        window.add_bottom_tab(self.run_log_view, "Run log")
        self.run_log_view.refresh()

        # [calibration] from the YAMLs; on the simulated cell made before the first pick
        self.calibration = None
        try:
            self.calibration = load_cell_calibration(settings.calibration)
            self.log("info", f"pick: calibration used: {self.calibration.description}")
        except CalibrationMissing as exc:
            if console.sim is not None:
                self.log("info", "pick: no calibration files yet; the simulated camera will "
                         "be calibrated (headless) before the first pick")
            else:
                self.log("warning", f"pick: {exc}")
                self.panel.set_available("no camera calibration: calibrate first")
        except CalibrationError as exc:
            self.log("error", f"pick: {exc}")
            self.panel.set_available(f"calibration unreadable: {exc}")

        # [sequence] over the console's links and vision worker
        self.sequence = PickSequence(console.robot, console.gripper, self.vision.worker,
                                     settings=settings, calibration=self.calibration,
                                     parent=self)
        seq = self.sequence
        seq.step_started.connect(self.panel.step_started)
        seq.step_finished.connect(self.panel.step_finished)
        seq.step_started.connect(self._on_step)
        seq.measured.connect(self.readout.show_measurement)
        seq.measured.connect(self._on_measured)
        seq.force_sample.connect(self.plots.force.add_sample)
        seq.finished.connect(self._on_finished)
        seq.log.connect(self.log)

        self.pick_all_run: PickAll | None = None
        self.panel.pick_requested.connect(self.pick)
        self.panel.pick_all_requested.connect(self.pick_all)
        self.panel.reset_slots_requested.connect(self.reset_slots)
        self.panel.measure_requested.connect(self.measure)
        self.panel.stop_requested.connect(self.stop)
        console.jog.stop_requested.connect(self.stop)  # the E-stop aborts a running pick
        lw = self.vision.library_widget
        lw.models_changed.connect(lambda models: self.panel.set_models(m.name for m in models))
        self.panel.set_models(m.name for m in lw.models)
        self.vision.detections.connect(self._on_detections)
        # the readout's image position follows every frame; its 3-D rows come from the
        # sequence's verified measurements only
        self.vision.tracks_changed.connect(self.readout.show_image_positions)

        self._tick = QtCore.QTimer(self)
        self._tick.setInterval(100)
        self._tick.timeout.connect(self._on_tick)
        self._cal_timer = QtCore.QTimer(self)
        self._cal_timer.setInterval(100)
        self._cal_timer.timeout.connect(self._poll_calibration)

    # --- requests -----------------------------------------------------------------------
    def _model(self, name: str):
        return next((m for m in self.vision.library_widget.models if m.name == name), None)

    @QtCore.Slot(str)
    def pick(self, name: str, *, place_mm=None) -> bool:
        """Pick and place model ``name`` (the panel's Pick button)."""
        return self._begin("pick", name, place_mm)

    @QtCore.Slot(str)
    def pick_all(self, name: str) -> bool:
        """Pick every instance of model ``name`` into the place pattern (Pick all)."""
        return self._begin("pick all", name, None)

    def pattern(self) -> PlacePattern:
        return PlacePattern.from_settings(self.settings.pick)

    @QtCore.Slot()
    def reset_slots(self) -> None:
        """The operator emptied the place pattern: start again at its first slot."""
        p = self.pattern()
        try:
            self.run_log.reset_slots(p.key)
        except RunLogError as exc:
            self.log("error", f"run log: {exc}")
            return
        self.panel.set_slot(f"next: {p.slot_name(0)}")
        self.log("info", f"pick: slots of the {p.describe()} reset; the next object goes to "
                 f"{p.slot_name(0)}")

    @QtCore.Slot(str)
    def measure(self, name: str) -> bool:
        """Steps 1-3 for model ``name``, then back (the panel's Measure button)."""
        return self._begin("measure", name, None)

    def _begin(self, kind: str, name: str, place_mm) -> bool:
        if self.sequence.running or self._queued is not None or (
                self.pick_all_run is not None and self.pick_all_run.running):
            self.log("warning", f"pick: busy; {kind} of {name!r} not started")
            return False
        model = self._model(name)
        if model is None:
            self.log("error", f"pick: no model named {name!r} in the library")
            return False
        worker = self.vision.worker
        if name not in [m.name for m in worker.models()]:
            worker.set_models((*worker.models(), model))
        if self.calibration is None:
            if self.console.sim is None:
                self.panel.show_result("error", "no camera calibration: calibrate first")
                self.log("error", "pick: no camera calibration files; calibrate first")
                return False
            self._queued = (kind, name, place_mm)
            self.panel.set_running(True)
            self.panel.show_result("info", "calibrating the simulated camera (once)…")
            if self._cal_run is None:
                self._cal_run = CalibrationRun(self.settings, simulated=True, log=self.log)
            self._cal_timer.start()
            return True
        return self._run(kind, model, place_mm)

    def _run(self, kind: str, model, place_mm) -> bool:
        if kind == "pick all":
            return self._run_all(model)
        slot, pattern_key = None, ""
        if kind == "pick" and place_mm is None:
            p = self.pattern()
            try:
                slot = self.run_log.next_slot(p.key) if p.n_slots is not None else 0
            except RunLogError as exc:
                self.log("error", f"run log: {exc}")
                return False
            if p.n_slots is not None and slot >= p.n_slots:
                msg = (f"the place pattern is full ({p.describe()}); reset the slots once "
                       "it has been emptied")
                self.panel.show_result("error", msg)
                self.log("error", f"pick: {msg}")
                return False
            place_mm, pattern_key = p.position(slot), p.key
            self.panel.set_slot(p.slot_name(slot))
        steps = PICK_STEPS if kind == "pick" else MEASURE_STEPS
        self.panel.cycle_started(kind, model.name, steps)
        if kind == "pick":
            self.plots.force.start_grip()
        self.console.jog.set_robot_enabled(False)
        self.console.jog.set_gripper_enabled(False)
        ok = (self.sequence.pick(model, place_mm=place_mm, slot=slot,
                                 place_pattern=pattern_key) if kind == "pick"
              else self.sequence.measure(model))
        if self.sequence.running:
            self._tick.start()
        return ok

    def _run_all(self, model) -> bool:
        if self.pick_all_run is not None:
            self.pick_all_run.deleteLater()
        run = PickAll(self.sequence, pattern=self.pattern(), run_log=self.run_log,
                      vision=self.vision.worker, parent=self)
        self.pick_all_run = run

        def started(n: int, slot: int, slot_name: str) -> None:
            self.panel.cycle_started("pick", model.name, PICK_STEPS)
            self.panel.set_slot(f"{slot_name} (object {n})")
            self.plots.force.start_grip()
            self._tick.start()

        def ended(outcome) -> None:
            self.panel.set_running(False)
            self.panel.show_result("info" if outcome.success else "error",
                                   f"pick all: {outcome.message}")
            self.log("info" if outcome.success else "error", f"pick all: {outcome.message}")
            self._enable_jog()
        run.cycle_started.connect(started)
        run.finished.connect(ended)
        self.console.jog.set_robot_enabled(False)
        self.console.jog.set_gripper_enabled(False)
        return run.start(model)

    def _enable_jog(self) -> None:
        c = self.console
        c.jog.set_robot_enabled(c.robot.state == "connected")
        c.jog.set_gripper_enabled(c.gripper.state == "connected")

    @QtCore.Slot()
    def stop(self) -> None:
        """Abort: a queued start is dropped, a running cycle stopped."""
        if self.pick_all_run is not None and self.pick_all_run.running:
            self.pick_all_run.stop()
        if self._queued is not None:
            self._queued = None
            self.panel.set_running(False)
            self.panel.show_result("warning", "stopped before the cycle started")
        self.sequence.stop()

    # --- progress -----------------------------------------------------------------------
    def _poll_calibration(self) -> None:
        run = self._cal_run
        if run is None:
            self._cal_timer.stop()
            return
        for level, msg in run.messages():
            self.log(level, msg)
        if not run.done.is_set():
            return
        self._cal_timer.stop()
        for level, msg in run.messages():
            self.log(level, msg)
        self._cal_run = None
        run.join(1.0)
        queued, self._queued = self._queued, None
        if run.result is None:
            self.panel.set_running(False)
            self.panel.show_result("error", f"calibration failed: {run.error}")
            self.log("error", f"pick: calibration failed: {run.error}")
            return
        self.calibration = self.sequence.calibration = run.result
        if queued is not None:
            kind, name, place = queued
            model = self._model(name)
            self.panel.set_running(False)
            if model is not None:
                self._run(kind, model, place)

    def _on_tick(self) -> None:
        if self.sequence.running:
            self.panel.set_cycle_time(self.sequence.elapsed_s)
        else:
            self._tick.stop()

    def _on_step(self, name: str) -> None:
        self.panel.show_result("info", f"{name}…")

    def _on_measured(self, m) -> None:
        b = m.triangulation.base_mm
        self.log("info", f"pick: {m.model} at base ({b[0]:.1f}, {b[1]:.1f}, {b[2]:.1f}) mm, "
                 f"camera Z {m.triangulation.camera_mm[2]:.1f} mm, disparity "
                 f"{m.triangulation.disparity_px:.1f} px")

    def _on_detections(self, result) -> None:
        """Scores of the first model's strongest accepted detection, over time."""
        ident = result.identification
        accepted = [d for d in ident.detections if d.accepted]
        if not accepted:
            return
        best = max(accepted, key=lambda d: d.inliers)
        self.plots.scores.add_scores(getattr(result.frame, "timestamp", time.monotonic())
                                     - self._t_vision0, best.inliers, best.colour_score)

    def _on_finished(self, res) -> None:
        self._tick.stop()
        self.last_result = res
        self.panel.set_running(False)
        self.panel.set_cycle_time(res.cycle_time_s)
        if res.result == SUCCESS:
            text = f"{res.kind} of {res.model} done in {res.cycle_time_s:.1f} s"
            if res.measurement is not None:
                b = res.measurement.triangulation.base_mm
                text += f"; object at ({b[0]:.1f}, {b[1]:.1f}, {b[2]:.1f}) mm"
            self.panel.show_result("info", text)
        else:
            self.panel.show_result("error" if res.result == "failed" else "warning",
                                   f"{res.result}: {res.error}")
        if self.pick_all_run is not None and self.pick_all_run.running:
            self.panel.set_running(True)  # the next object follows
        else:
            self._enable_jog()
        try:
            self.run_log.append(res.to_row())
        except RunLogError as exc:
            self.log("error", f"run log: {exc}")
        self.run_log_view.refresh()
        self.finished.emit(res)

    # --- stop ---------------------------------------------------------------------------
    def shutdown(self) -> None:
        """Stop the cycle and the timers, and wait for a running calibration."""
        if self._shut:
            return
        self._shut = True
        self._queued = None
        self._tick.stop()
        self._cal_timer.stop()
        if self.pick_all_run is not None and self.pick_all_run.running:
            self.pick_all_run.stop("stopped: the console is closing")
        self.sequence.shutdown()
        if self._cal_run is not None:
            self._cal_run.join(60.0)
            self._cal_run = None


def attach_pick(console) -> PickController:
    """Build the pick panel, readout, plots and run log into a console."""
    return PickController(console)
