"""The pick-and-place sequence: a state machine over the robot and gripper links.

    [pick(model)] --> identify 1 --> plan views --> re-centre --> move D --> identify 2
        --> locate --> open --> approach --> descend --> grip --> lift --> transfer --> place
        --> release --> retreat --> home
    [measure(model)] --> identify 1 --> plan views --> re-centre --> move D --> identify 2
        --> locate --> return

"plan views" chooses view 2 (and, where needed, a first re-centring move) from view 1's
detection so that the object stays in the image (:mod:`services.pick.view_plan`); it
fails, before anything moves, when no plan does. "re-centre" moves only when the plan
says so, and then takes view 1 again there.

Nothing here blocks the GUI thread: every step starts a command on a link (or waits for
the vision worker's next result) and the next step starts from that command's signal.
Identification is the console's own: the :class:`~services.vision_worker.IdentifyWorker`
runs in its thread and its ``identified`` results arrive here by a queued signal; a
view uses the first result on a frame taken ``settle_s`` after the robot reported
the motion done.

Safety rules the sequence keeps:

* every flange target is checked with the link's safety check before anything of the
  step is sent, and all targets of the pick are checked before the approach;
* each motion is sent once; nothing is ever retried or re-sent;
* each step has ``settings.pick.step_timeout_s``; a failure names the step;
* a failure while the arm moves stops it; "nothing held" opens the fingers and
  retreats to the approach height; a lost link ends the cycle at once;
* :meth:`PickSequence.stop` stops the robot and, per ``settings.pick.on_stop``, keeps
  the gripper holding or opens it.
"""

from __future__ import annotations

import datetime as _dt
import math
import time
from collections.abc import Callable

import numpy as np
from PySide6 import QtCore

from services.geometry import Pose, pose_to_matrix
from services.gripper.protocol import Status
from services.pick.cell_calibration import CellCalibration
from services.pick.plan import (
    TABLE_Z_MM,
    PlanError,
    check_targets,
    choose_consistent,
    epipolar_segment,
    image_direction_on_plane,
    plan_pick,
    short_axis_image_direction,
)
from services.pick.results import (
    FAILED,
    STOPPED,
    SUCCESS,
    Measurement,
    PickResult,
    StepRecord,
    ViewRecord,
)
from services.pick.view_plan import fixed_views, plan_views
from services.robot.safety import UnsafeTarget
from services.settings import Settings
from services.vision.refine import refine_detection
from services.vision.results import Detection
from services.vision.stereo import DegenerateGeometry, locate_binocular, triangulate
from services.vision_worker import VisionResult

__all__ = ["PickSequence", "PICK_STEPS", "MEASURE_STEPS", "DEFAULT_SETTLE_S"]

PICK_STEPS = ("identify 1", "plan views", "re-centre", "move D", "identify 2", "locate", "open",
              "approach", "descend", "grip", "lift", "transfer", "place", "release", "retreat",
              "home")
MEASURE_STEPS = ("identify 1", "plan views", "re-centre", "move D", "identify 2", "locate",
                 "return")
#: A view's frame is taken at least this long after the robot reported motion done, s.
DEFAULT_SETTLE_S = 0.12
#: A reached pose farther than this from its target means the motion did not finish.
REACH_TOLERANCE_MM = 1.0
REACH_TOLERANCE_DEG = 0.5
#: The robot counts as still at view 1 if the two pose reads agree this well.
STILL_TOLERANCE_MM = 0.2
#: Viewing rays that pass farther apart than this are not one physical point.
MAX_RAY_GAP_MM = 10.0
#: Heights (base z) between which an object top is searched for in view 2, mm.
SEARCH_Z_MM = (TABLE_Z_MM - 10.0, TABLE_Z_MM + 250.0)
FORCE_POLL_MS = 50

_MOVES = {"approach": "approach", "descend": "grasp", "lift": "lift",
          "transfer": "above_place", "place": "place", "retreat": "retreat", "home": "home"}


def _now_iso() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds")


def _rotation_error_deg(a: Pose, b: Pose) -> float:
    r = pose_to_matrix(a)[:3, :3].T @ pose_to_matrix(b)[:3, :3]
    return math.degrees(math.acos(float(np.clip((np.trace(r) - 1) / 2, -1.0, 1.0))))


def _not_verified(result) -> str:
    """Why a vision result may not be used by the pick ('' when it may): only a
    VisionResult whose detections are all identification Detections."""
    if not isinstance(result, VisionResult):
        return (f"a {type(result).__name__} is not an identification result (a tracked "
                f"position is never used to pick)")
    bad = [type(d).__name__ for d in result.identification.detections
           if not isinstance(d, Detection)]
    if bad:
        return f"it carries {bad[0]} entries, not identification detections"
    return ""


class PickSequence(QtCore.QObject):
    """Pick-and-place and two-view measurement cycles over the links.

    Parameters
    ----------
    robot : RobotLinkLike
        ``move_linear``, ``get_pose``, ``stop``, ``state``, ``disconnected``.
    gripper : GripperLinkLike
        ``open_fingers``, ``close_fingers``, ``query_status``, ``stop_fingers``.
    vision : object with ``identified`` Signal(VisionResult)
        The console's identification worker.
    settings : Settings, keyword-only
    calibration : CellCalibration or None, keyword-only
        Calibrated intrinsics and hand-eye (never a simulator's truth). A cycle does
        not start without one (set :attr:`calibration` when it is loaded).
    settle_s : float, keyword-only
        Time between "motion done" and the earliest frame a view may use, s.
    parent : QObject, optional

    Signals
    -------
    step_started(str)
        Step name.
    step_finished(str, str, str)
        Step name, outcome (``done``/``failed``/``stopped``), detail.
    view_identified(str, object)
        ``"view 1"``/``"view 2"`` and its :class:`ViewRecord`.
    measured(object)
        :class:`Measurement` after step 3.
    force_sample(float, float)
        Seconds since the grip started, gripper force in N.
    finished(object)
        :class:`PickResult`, once per cycle.
    log(str, str)
        Level, message.
    """

    step_started = QtCore.Signal(str)
    step_finished = QtCore.Signal(str, str, str)
    view_identified = QtCore.Signal(str, object)
    measured = QtCore.Signal(object)
    force_sample = QtCore.Signal(float, float)
    finished = QtCore.Signal(object)
    log = QtCore.Signal(str, str)

    def __init__(self, robot, gripper, vision, *, settings: Settings,
                 calibration: CellCalibration | None, settle_s: float = DEFAULT_SETTLE_S,
                 parent: QtCore.QObject | None = None) -> None:
        super().__init__(parent)
        if calibration is not None and not isinstance(calibration, CellCalibration):
            raise TypeError(f"calibration must be a CellCalibration, got "
                            f"{type(calibration).__name__}")
        if not (math.isfinite(settle_s) and settle_s >= 0):
            raise ValueError(f"settle_s must be >= 0 s, got {settle_s!r}")
        self.robot, self.gripper, self.vision = robot, gripper, vision
        self.settings = settings
        self.calibration = calibration
        self.settle_s = float(settle_s)
        self._token = 0
        self._running = False
        self._steps: tuple[str, ...] = ()
        self._step = ""
        self._step_index = -1
        self._step_t0 = 0.0
        self._t0 = 0.0
        self._vision_wait: Callable | None = None
        self._motion = None
        self._step_timer = QtCore.QTimer(self)
        self._step_timer.setSingleShot(True)
        self._step_timer.timeout.connect(self._on_step_timeout)
        self._force_timer = QtCore.QTimer(self)
        self._force_timer.setInterval(FORCE_POLL_MS)
        self._force_timer.timeout.connect(self._poll_force)
        self._force_query = None
        self._grip_t0 = 0.0
        vision.identified.connect(self._on_vision)
        robot.disconnected.connect(lambda why: self._on_link_lost("robot", why))
        gripper.disconnected.connect(lambda why: self._on_link_lost("gripper", why))
        self._reset_cycle()

    # --- public -------------------------------------------------------------------------
    @property
    def running(self) -> bool:
        return self._running

    @property
    def step(self) -> str:
        """The current step's name ("" when idle)."""
        return self._step if self._running else ""

    @property
    def steps(self) -> tuple[str, ...]:
        return self._steps

    @property
    def elapsed_s(self) -> float:
        """Seconds since the running cycle started (0 when idle)."""
        return time.monotonic() - self._t0 if self._running else 0.0

    def pick(self, model, *, place_mm=None, nearest: bool = False, slot: int | None = None,
             place_pattern: str = "") -> bool:
        """Start a pick-and-place of ``model`` (a taught Model). False if one is running.

        ``place_mm`` overrides ``settings.pick.place_position_mm`` (x, y, surface z).
        With ``nearest``, of several instances in view 1 the one nearest the image
        centre is taken (pick all), else the strongest. ``slot`` and ``place_pattern``
        name the place pattern's slot ``place_mm`` is; the result carries them once the
        object has been let go there.
        """
        ok = self._start("pick", PICK_STEPS, model, place_mm, nearest=nearest)
        if ok and self._running:
            self._slot, self._pattern = slot, str(place_pattern or "")
        return ok

    def measure(self, model) -> bool:
        """Steps 1-3 only (two views, 3-D position), then back to view 1's pose."""
        return self._start("measure", MEASURE_STEPS, model, None)

    def stop(self, reason: str = "stopped by the operator") -> None:
        """Abort at once: robot STOP; the gripper holds or opens per ``pick.on_stop``."""
        if not self._running:
            return
        step = self._step
        self._token += 1
        self._halt_timers()
        if self.robot.state == "connected":
            self.robot.stop()
        if self.gripper.state == "connected":
            if self.settings.pick.on_stop == "open":
                self.gripper.open_fingers()
            elif step in ("open", "grip", "release"):
                self.gripper.stop_fingers()  # keep what is held, stop moving fingers
        keep = "opening the gripper" if self.settings.pick.on_stop == "open" else \
            "the gripper keeps its hold"
        self.log.emit("warning", f"pick: {reason} during '{step}'; robot stopped, {keep}")
        self._finish(STOPPED, step, f"{step}: {reason}", outcome="stopped")

    def shutdown(self) -> None:
        """Stop a running cycle and every timer (the console is closing)."""
        if self._running:
            self.stop("stopped: the console is closing")
        self._halt_timers()

    # --- cycle bookkeeping --------------------------------------------------------------
    def _reset_cycle(self) -> None:
        self._model = None
        self._model_name = ""
        self._kind = ""
        self._place = None
        self._records: list[StepRecord] = []
        self._pose0 = self._pose1 = self._pose2 = None
        self._views = None
        self._nearest = False
        self._slot, self._pattern = None, ""
        self._released = False
        self._nothing_found = False
        self._t_settled = 0.0
        self._view1 = self._view2 = None
        self._det1 = None
        self._crop_shape = None
        self._centre_px = None
        self._short_axis_deg = None
        self._measurement = None
        self._plan = None
        self._grip_force = None
        self._held_force = None
        self._held_opening = None
        self._held = None
        self._forces: list[tuple[float, float]] = []
        self._started_at = ""

    def _start(self, kind: str, steps: tuple[str, ...], model, place_mm, *,
               nearest: bool = False) -> bool:
        if self._running:
            self.log.emit("warning", f"pick: a {self._kind} of {self._model_name!r} is running "
                          f"('{self._step}'); {kind} of {getattr(model, 'name', model)!r} "
                          "not started")
            return False
        self._reset_cycle()
        self._nearest = bool(nearest)
        self._running = True
        self._kind, self._steps = kind, steps
        self._model, self._model_name = model, str(getattr(model, "name", model))
        self._started_at = _now_iso()
        self._t0 = time.monotonic()
        self._step_index = -1
        p = self.settings.pick
        self._grip_force = float(getattr(model, "grip_force_n", None)
                                 or self.settings.gripper.default_force_n)
        try:
            place = tuple(float(v) for v in (place_mm if place_mm is not None
                                              else p.place_position_mm))
            if len(place) != 3 or not all(math.isfinite(v) for v in place):
                raise ValueError
        except (TypeError, ValueError):
            self._step, self._step_t0 = steps[0], self._t0
            self._finish(FAILED, steps[0], f"{steps[0]}: place position must be 3 finite numbers "
                         f"(x, y, z) mm, got {place_mm!r}")
            return True
        self._place = place
        if self.calibration is None:
            self._step, self._step_t0 = steps[0], self._t0
            self._finish(FAILED, steps[0], f"{steps[0]}: no camera calibration loaded "
                         "(intrinsics and hand-eye)")
            return True
        self.log.emit("info", f"pick: {kind} of {self._model_name!r} started; calibration: "
                      f"{self.calibration.description}")
        self._advance()
        return True

    def _advance(self, detail: str = "") -> None:
        """Close the current step (done) and start the next one, or finish."""
        now = time.monotonic()
        if self._step_index >= 0:
            self._records.append(StepRecord(self._step, self._step_t0 - self._t0,
                                            now - self._step_t0, "done", detail))
            self.step_finished.emit(self._step, "done", detail)
        self._token += 1
        self._halt_timers()
        self._step_index += 1
        if self._step_index >= len(self._steps):
            self._finish(SUCCESS, None, "")
            return
        self._step = self._steps[self._step_index]
        self._step_t0 = now
        self._step_timer.start(round(self.settings.pick.step_timeout_s * 1000))
        self.step_started.emit(self._step)
        getattr(self, "_do_" + self._step.replace(" ", "_").replace("-", "_"))()

    def _halt_timers(self) -> None:
        self._step_timer.stop()
        self._force_timer.stop()
        self._vision_wait = None

    def _fail(self, message: str, *, stop_robot: bool = True) -> None:
        """The current step failed: stop a moving arm, end the cycle."""
        if not self._running:
            return
        step = self._step
        self._token += 1
        self._halt_timers()
        moving = self._motion is not None and not self._motion.finished
        if stop_robot and moving and self.robot.state == "connected":
            self.robot.stop()
        self.log.emit("error", f"pick: {step}: {message}")
        self._finish(FAILED, step, f"{step}: {message}")

    def _finish(self, result: str, failed_step: str | None, error: str, *,
                outcome: str = "failed") -> None:
        now = time.monotonic()
        if result != SUCCESS and self._step:
            self._records.append(StepRecord(self._step, self._step_t0 - self._t0,
                                            now - self._step_t0, outcome, error))
            self.step_finished.emit(self._step, outcome, error)
        self._token += 1
        self._halt_timers()
        self._running = False
        res = PickResult(self._kind, self._model_name, result, self._started_at, now - self._t0,
                         failed_step, error, self._measurement, self._plan, self._grip_force
                         if self._kind == "pick" else None, self._held_force, self._held,
                         tuple(self._forces), self._place if self._kind == "pick" else None,
                         tuple(self._records), held_opening_mm=self._held_opening,
                         view_plan=self._views,
                         slot=self._slot if self._released else None,
                         place_pattern=self._pattern, nothing_found=self._nothing_found)
        if result == SUCCESS:
            self.log.emit("info", f"pick: {self._kind} of {self._model_name!r} done in "
                          f"{res.cycle_time_s:.2f} s")
        self._step = ""
        self.finished.emit(res)

    def _guard(self, fn: Callable) -> Callable:
        """Wrap a callback so it runs only while its step is current."""
        token = self._token

        def call(*args):
            if self._running and token == self._token:
                fn(*args)
        return call

    @QtCore.Slot()
    def _on_step_timeout(self) -> None:
        if self._running:
            self._fail(f"timed out after {self.settings.pick.step_timeout_s:g} s")

    def _on_link_lost(self, which: str, reason: str) -> None:
        if self._running:
            self._fail(reason if which in reason else f"{which}: {reason}")

    # --- helpers: motions, poses, frames ------------------------------------------------
    def _speed(self) -> float:
        r = self.settings.robot
        return min(r.speed_mm_s, r.max_speed_mm_s)

    def _move(self, target: Pose, then: Callable[[Pose, float], None]) -> None:
        """Send one MOVEL; on DONE read the pose back, check it, call ``then(pose, t_done)``."""
        try:
            check_targets([(self._step, target)], self._speed(), self.settings.robot)
        except UnsafeTarget as exc:
            self._fail(str(exc).split(": ", 1)[1], stop_robot=False)
            return
        cmd = self.robot.move_linear(target, self._speed())
        self._motion = cmd
        cmd.failed.connect(self._guard(lambda why: self._fail(why)))

        def done(_result):
            t_done = time.monotonic()
            self._read_pose(lambda pose: self._check_reached(target, pose, t_done, then))
        cmd.done.connect(self._guard(done))

    def _check_reached(self, target: Pose, pose: Pose, t_done: float, then) -> None:
        d, a = target.distance_to(pose), _rotation_error_deg(target, pose)
        if d > REACH_TOLERANCE_MM or a > REACH_TOLERANCE_DEG:
            self._fail(f"the robot reported the motion done {d:.1f} mm / {a:.2f} deg from "
                       f"its target {tuple(round(v, 1) for v in target.as_tuple())}")
            return
        then(pose, t_done)

    def _read_pose(self, then: Callable[[Pose], None]) -> None:
        cmd = self.robot.get_pose()
        cmd.failed.connect(self._guard(lambda why: self._fail(f"reading the pose: {why}")))
        cmd.done.connect(self._guard(then))

    def _wait_view(self, after: float, then: Callable) -> None:
        """Call ``then(result, detections)`` with the first vision result on a frame exposed
        after ``after`` (monotonic s) that includes the model."""
        token = self._token
        name = self._model_name

        def on_result(result) -> None:
            if token != self._token:
                return
            frame = result.frame
            # the time the frame was exposed, not when it arrived: a late stream's
            # frame that arrives after ``after`` may show the arm still moving
            if getattr(frame, "exposed", -math.inf) <= after:
                return
            model = result.model(name) if hasattr(result, "model") else None
            if model is None:
                self._fail(f"the vision worker is not identifying model {name!r} "
                           f"(it has {[m.name for m in getattr(result, 'models', ())]})")
                return
            self._vision_wait = None
            self._crop_shape = model.crop.shape
            self._short_axis_deg = model.short_axis_deg
            self._crop = model.crop
            self._centre_px = model.centre_px
            then(result, result.identification.for_model(name))
        self._vision_wait = on_result

    @QtCore.Slot(object)
    def _on_vision(self, result) -> None:
        if self._vision_wait is None or not self._running:
            return
        problem = _not_verified(result)
        if problem:
            # the pick and the 3-D position use fresh identifications only (SURF, colour,
            # then ECC here), never a tracked position
            self.log.emit("error", f"pick: vision result refused: {problem}")
            return
        self._vision_wait(result)

    def _refined(self, result, det):
        """The detection with its centre refined by ECC alignment (services.vision.refine).

        About 2 ms for one object, twice a cycle, so it runs here rather than being
        sent back to the vision worker. A refinement that fails keeps SURF's centre.
        """
        res = refine_detection(result.frame.image, self._crop, det, centre_px=self._centre_px)
        if not res.refined:
            self.log.emit("warning", f"pick: ECC refinement of {det.model_name!r} did not "
                          f"converge; SURF's centre kept")
        return res.detection

    def _view_record(self, pose: Pose, result, det, t_ref: float, n: int) -> ViewRecord:
        return ViewRecord(pose, int(result.frame.seq), float(result.frame.exposed - t_ref),
                          (float(det.centre[0]), float(det.centre[1])), det.angle_deg,
                          int(det.inliers), det.colour_score, n, det.detail)

    @staticmethod
    def _not_found(name: str, dets, view: str) -> str:
        if not dets:
            return f"{name!r} not found in {view}"
        best = max(dets, key=lambda d: d.inliers)
        return f"{name!r} not found in {view} (best candidate: {best.detail})"

    # --- steps --------------------------------------------------------------------------
    def _do_identify_1(self) -> None:
        s = self.settings
        home = Pose(*s.robot.home_pose)
        # The place and home targets are known now: refuse them before the robot moves.
        if self._kind == "pick":
            if self.gripper.state != "connected":
                self._fail(f"gripper link not connected ({self.gripper.state}); the robot "
                           "was not moved", stop_robot=False)
                return
            x, y, z = self._place
            probe = Pose(x, y, z + s.pick.approach_mm + s.gripper.tcp_mm, home.rx, home.ry,
                         home.rz)
            try:
                check_targets([("place", probe), ("home", home)], self._speed(), s.robot)
            except UnsafeTarget as exc:
                self._fail(str(exc).split(": ", 1)[1], stop_robot=False)
                return

        def first(pose: Pose) -> None:
            self._pose1, self._t_settled = pose, time.monotonic()
            self._wait_view(self._t_settled + self.settle_s, seen)

        def seen(result, dets) -> None:
            self._read_pose(self._guard(lambda again: still(again, result, dets)))

        def still(again: Pose, result, dets) -> None:
            moved = again.distance_to(self._pose1)
            if moved > STILL_TOLERANCE_MM or _rotation_error_deg(again, self._pose1) > 0.05:
                self._fail(f"the robot moved {moved:.1f} mm while view 1 was taken; "
                           "wait until it stands still")
                return
            ok = [d for d in dets if d.accepted]
            if not ok:
                self._nothing_found = True
                self._fail(self._not_found(self._model_name, dets, "view 1"))
                return
            if self._nearest:
                c = (result.frame.image.shape[1] - 1) / 2, (result.frame.image.shape[0] - 1) / 2
                chosen = min(ok, key=lambda d: math.hypot(d.centre[0] - c[0], d.centre[1] - c[1]))
            else:
                chosen = max(ok, key=lambda d: (d.inliers, d.colour_score or 0.0))
            det = self._refined(result, chosen)
            self._pose0 = self._pose1
            self._det1 = det
            self._view1 = self._view_record(self._pose1, result, det, self._t_settled, len(ok))
            self.view_identified.emit("view 1", self._view1)
            which = "the nearest to the image centre" if self._nearest else "the strongest"
            self._advance(f"centre ({det.centre[0]:.1f}, {det.centre[1]:.1f}) px, {det.detail}"
                          + (f"; {len(ok)} instances, {which} taken" if len(ok) > 1 else ""))
        self._read_pose(first)

    def _plan_views(self, *, allow_recentre: bool):
        """The view plan from the current view 1 (raises ViewPlanError / PlanError)."""
        s, cal = self.settings, self.calibration
        p = s.pick
        if p.view2_plan == "fixed":
            return fixed_views(self._pose1, T_flange_cam=cal.T_flange_cam,
                               baseline_mm=p.baseline_mm)
        det = self._det1
        outline = det.corners if det.corners is not None else np.asarray(det.centre)[None]
        return plan_views(outline, det.centre, self._pose1, intrinsics=cal.intrinsics,
                          T_flange_cam=cal.T_flange_cam, baseline_mm=p.baseline_mm,
                          max_object_height_mm=p.max_object_height_mm,
                          margin_px=p.view_margin_px, max_depth_sigma_mm=p.max_depth_sigma_mm,
                          robot_settings=s.robot, speed_mm_s=self._speed(),
                          allow_recentre=allow_recentre)

    def _do_plan_views(self) -> None:
        try:
            self._views = self._plan_views(allow_recentre=True)
        except (PlanError, ValueError, DegenerateGeometry) as exc:
            self._fail(f"{exc}; the robot was not moved", stop_robot=False)
            return
        self._advance(self._views.describe())

    def _do_re_centre(self) -> None:
        plan = self._views
        if plan.recentre is None:
            self._advance("not needed")
            return
        pose_from, det_from = self._pose1, self._det1

        def reached(pose: Pose, t_done: float) -> None:
            self._t_settled = t_done
            self._wait_view(t_done + self.settle_s, lambda r, d: seen(pose, r, d))

        def seen(pose: Pose, result, dets) -> None:
            self._read_pose(self._guard(lambda again: still(pose, again, result, dets)))

        def still(pose: Pose, again: Pose, result, dets) -> None:
            if again.distance_to(pose) > STILL_TOLERANCE_MM:
                self._fail("the robot moved while view 1 was taken again after re-centring")
                return
            ok = [d for d in dets if d.accepted]
            if not ok:
                self._fail(self._not_found(self._model_name, dets, "view 1 after re-centring"))
                return
            try:
                det, _dist = self._consistent(ok, det_from, pose_from, pose)
            except PlanError as exc:
                self._fail(f"after re-centring: {exc}")
                return
            det = self._refined(result, det)
            self._pose1, self._det1 = pose, det
            self._view1 = self._view_record(pose, result, det, self._t_settled, len(ok))
            self.view_identified.emit("view 1", self._view1)
            try:
                self._views = self._plan_views(allow_recentre=False)
            except (PlanError, ValueError, DegenerateGeometry) as exc:
                self._fail(f"after re-centring: {exc}")
                return
            self._advance(f"camera moved by ({plan.recentre_camera_mm[0]:.1f}, "
                          f"{plan.recentre_camera_mm[1]:.1f}) mm; view 1 again: centre "
                          f"({det.centre[0]:.1f}, {det.centre[1]:.1f}) px; "
                          f"{self._views.describe()}")
        self._move(plan.recentre, reached)

    def _consistent(self, candidates, det_from, pose_from: Pose, pose_to: Pose):
        """The candidate nearest the epipolar segment of ``det_from`` seen at ``pose_from``
        (raises PlanError when none is near)."""
        cal = self.calibration
        x = cal.T_flange_cam
        seg = epipolar_segment(det_from.centre, intrinsics=cal.intrinsics,
                               T_base_cam1=pose_to_matrix(pose_from) @ x,
                               T_base_cam2=pose_to_matrix(pose_to) @ x, z_range_mm=SEARCH_Z_MM)
        return choose_consistent(candidates, seg)

    def _do_move_D(self) -> None:  # noqa: N802 (the paper's D)
        plan = self._views
        if plan.along_camera_x:
            what = f"camera moved {plan.baseline_mm:g} mm along its x axis"
        else:
            what = (f"camera moved {plan.baseline_mm:.1f} mm at {plan.direction_deg:+.0f} deg "
                    "in the image plane")

        def reached(pose: Pose, t_done: float) -> None:
            self._pose2, self._t_settled = pose, t_done
            self._advance(what)
        self._move(plan.view2, reached)

    def _do_identify_2(self) -> None:
        t_ref = self._t_settled

        def seen(result, dets) -> None:
            ok = [d for d in dets if d.accepted]
            if not ok:
                self._fail(self._not_found(self._model_name, dets, "view 2"))
                return
            try:
                det, dist = self._consistent(ok, self._det1, self._pose1, self._pose2)
            except PlanError as exc:
                self._fail(str(exc))
                return
            det = self._refined(result, det)
            self._view2 = self._view_record(self._pose2, result, det, t_ref, len(ok))
            self.view_identified.emit("view 2", self._view2)
            self._advance(f"centre ({det.centre[0]:.1f}, {det.centre[1]:.1f}) px, {det.detail}; "
                          f"{dist:.1f} px from view 1's epipolar line"
                          + (f" ({len(ok)} instances)" if len(ok) > 1 else ""))
        self._wait_view(t_ref + self.settle_s, seen)

    def _do_locate(self) -> None:
        cal, s = self.calibration, self.settings
        x = cal.T_flange_cam
        t1, t2 = pose_to_matrix(self._pose1) @ x, pose_to_matrix(self._pose2) @ x
        c1, c2 = self._view1.centre_px, self._view2.centre_px
        try:
            tri = triangulate(c1, c2, intrinsics=cal.intrinsics, T_base_cam1=t1, T_base_cam2=t2)
        except (DegenerateGeometry, ValueError) as exc:
            self._fail(f"no 3-D position: {exc}", stop_robot=False)
            return
        bino, bino_err = None, ""
        if not self._views.along_camera_x:
            bino_err = ("the paper's eqs. (2)-(4) need a move along camera x; the planned "
                        f"baseline ran at {self._views.direction_deg:+.0f} deg")
        else:
            try:
                bino = locate_binocular(c1, c2, intrinsics=cal.intrinsics,
                                        baseline_mm=self._views.baseline_mm, T_base_cam1=t1)
            except (DegenerateGeometry, ValueError) as exc:
                bino_err = str(exc)
        short = None
        try:
            direction = short_axis_image_direction(self._det1, self._crop_shape,
                                                   short_axis_deg=self._short_axis_deg)
            short = image_direction_on_plane(c1, direction, intrinsics=cal.intrinsics,
                                             T_base_cam=t1, plane_z=tri.base_mm[2])
        except PlanError as exc:
            if self._kind == "pick":
                self._fail(f"no grasp direction: {exc}", stop_robot=False)
                return
        self._measurement = Measurement(self._model_name, self._view1, self._view2, tri, bino,
                                        bino_err, short, cal.description)
        self.measured.emit(self._measurement)
        b = tri.base_mm
        detail = (f"base ({b[0]:.1f}, {b[1]:.1f}, {b[2]:.1f}) mm +- "
                  f"({', '.join(f'{v:.1f}' for v in tri.sigma_base_mm)}), disparity "
                  f"{tri.disparity_px:.1f} px, ray gap {tri.ray_gap_mm:.2f} mm")
        if tri.ray_gap_mm > MAX_RAY_GAP_MM:
            self._fail(f"the two views disagree: their rays pass {tri.ray_gap_mm:.1f} mm apart "
                       f"(> {MAX_RAY_GAP_MM:g} mm); {detail}", stop_robot=False)
            return
        if self._kind == "pick":
            p = s.pick
            try:
                self._plan = plan_pick(b, short, home=Pose(*s.robot.home_pose),
                                       place_mm=self._place, tcp_mm=s.gripper.tcp_mm,
                                       approach_mm=p.approach_mm,
                                       grasp_depth_mm=p.grasp_depth_mm, lift_mm=p.lift_mm)
                check_targets(self._plan.targets(), self._speed(), s.robot)
            except PlanError as exc:
                self._fail(str(exc), stop_robot=False)
                return
            except UnsafeTarget as exc:
                self._fail(str(exc), stop_robot=False)
                return
            detail += (f"; height {self._plan.object_height_mm:.1f} mm, grasp turn "
                       f"{self._plan.turn_deg:+.1f} deg")
        self._advance(detail)

    def _do_open(self) -> None:
        cmd = self.gripper.open_fingers()
        cmd.failed.connect(self._guard(lambda why: self._fail(why)))
        cmd.done.connect(self._guard(lambda _r: self._advance("fingers open")))

    def _do_move(self) -> None:
        target = getattr(self._plan, _MOVES[self._step])
        self._move(target, lambda pose, _t: self._advance(
            "at (" + ", ".join(f"{v:.1f}" for v in pose.as_tuple()) + ")"))

    _do_approach = _do_descend = _do_transfer = _do_place = _do_retreat = _do_home = _do_move

    def _do_return(self) -> None:
        self._move(self._pose0, lambda pose, _t: self._advance("back at view 1"))

    def _do_grip(self) -> None:
        force = self._grip_force
        self._forces = []
        self._grip_t0 = time.monotonic()
        cmd = self.gripper.close_fingers(force)
        cmd.failed.connect(self._guard(lambda why: self._fail(why)))
        cmd.done.connect(self._guard(self._gripped))
        self._force_timer.start()

    @QtCore.Slot()
    def _poll_force(self) -> None:
        if self._force_query is not None and not self._force_query.finished:
            return
        q = self.gripper.query_status()
        self._force_query = q
        q.done.connect(self._guard(self._record_force))

    def _record_force(self, status) -> None:
        if isinstance(status, Status):
            t = time.monotonic() - self._grip_t0
            self._forces.append((t, float(status.force_n)))
            self.force_sample.emit(t, float(status.force_n))

    def _gripped(self, status) -> None:
        self._force_timer.stop()
        self._record_force(status)
        if not isinstance(status, Status):
            self._fail(f"the gripper gave no status after closing: {status!r}")
            return
        need = self.settings.gripper.min_held_force_n
        self._held, self._held_force = bool(status.held), float(status.force_n)
        self._held_opening = float(status.opening_mm)
        if status.held and status.force_n >= need:
            self._advance(f"holding at {status.force_n:.1f} N, opening {status.opening_mm:.1f} mm")
            return
        why = (f"nothing held (held={int(status.held)}, force {status.force_n:.1f} N "
               f"{'<' if status.force_n < need else '>='} {need:g} N, state {status.state})")
        self._safe_retreat(why)

    def _safe_retreat(self, why: str) -> None:
        """Nothing in the fingers: open them, go back up to the approach pose, then fail."""
        self.log.emit("error", f"pick: grip: {why}; opening and retreating")
        self._token += 1
        self._step_timer.start(round(self.settings.pick.step_timeout_s * 1000))
        opened = self.gripper.open_fingers()
        opened.failed.connect(self._guard(lambda w: self._fail(f"{why}; opening failed: {w}")))

        def up(_r) -> None:
            self._move(self._plan.approach, lambda _p, _t: self._fail(
                f"{why}; fingers opened and the arm retreated up", stop_robot=False))
        opened.done.connect(self._guard(up))

    def _do_lift(self) -> None:
        def lifted(pose: Pose, _t: float) -> None:
            q = self.gripper.query_status()
            q.failed.connect(self._guard(lambda why: self._fail(f"status after lift: {why}")))

            def check(status) -> None:
                if not (isinstance(status, Status) and status.held):
                    self._fail(f"the object was lost during the lift (status {status})")
                    return
                self._advance(f"lifted, holding at {status.force_n:.1f} N")
            q.done.connect(self._guard(check))
        self._move(self._plan.lift, lifted)

    def _do_release(self) -> None:
        cmd = self.gripper.open_fingers()
        cmd.failed.connect(self._guard(lambda why: self._fail(why)))
        def released(_r) -> None:
            self._released = True
            self._advance("released" + (f" in slot {self._slot + 1}" if self._slot is not None
                                        else ""))
        cmd.done.connect(self._guard(released))
