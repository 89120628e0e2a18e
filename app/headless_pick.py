"""``gripsight pick MODEL --sim``: full pick-and-place cycles on the simulated cell, headless.

The same parts as the console, without windows: a QCoreApplication event loop, the
robot and gripper links, the capture worker on the simulated camera's stream, the
vision worker (the console's identification) and :class:`PickSequence`.

Ground truth is used in two places only, both outside the pick:

* teaching, when MODEL is not in the library yet: the simulator says where the object
  is, so that the box around it can be drawn (as an operator would); the box is
  projected with the *calibrated* camera. The output says so.
* the report after each cycle: the object's true position before the pick and where it
  lies afterwards give the "true position" and the "place error".

Identification, the 3-D position and every motion use only the camera, the calibration
files and what the robot and gripper report.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from services.settings import GRIPPER_KINDS, ROBOT_KINDS

__all__ = ["add_arguments", "run", "HeadlessCell", "CycleReport", "teach_from_sim",
           "run_cycles", "PLACE_TOLERANCE_MM"]

#: A cycle counts as a success when the object ends this close to the place position.
PLACE_TOLERANCE_MM = 5.0


def _process(app, seconds: float) -> None:
    from PySide6 import QtCore

    end = time.monotonic() + seconds
    while time.monotonic() < end:
        app.processEvents(QtCore.QEventLoop.ProcessEventsFlag.AllEvents, 20)
        time.sleep(0.002)


def wait_until(app, predicate, timeout_s: float) -> bool:
    """Run the event loop until ``predicate()`` or the timeout; True if it held."""
    from PySide6 import QtCore

    end = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > end:
            return False
        app.processEvents(QtCore.QEventLoop.ProcessEventsFlag.AllEvents, 20)
        time.sleep(0.002)
    return True


class HeadlessCell:
    """Links, capture, vision and the pick sequence on a running simulated cell.

    Parameters
    ----------
    settings : Settings
    sim : SimProcess
    calibration : CellCalibration
    models : sequence of Model
        What the vision worker identifies.
    """

    def __init__(self, settings, sim, calibration, models, *, log=None) -> None:
        from PySide6 import QtCore

        from app.vision_wiring import detector_from_settings
        from services.camera.worker import start_capture
        from services.links import make_gripper_link, make_robot_link
        from services.pick.sequence import PickSequence
        from services.vision_worker import start_vision

        self.app = QtCore.QCoreApplication.instance() or QtCore.QCoreApplication(sys.argv[:1])
        self.settings, self.sim = settings, sim
        self.messages: list[tuple[str, str]] = []
        self._log = log or (lambda level, msg: None)
        self.robot = make_robot_link(settings.robot, poll_pose_hz=None)
        self.gripper = make_gripper_link(settings.gripper, poll_status_hz=None)
        for link in (self.robot, self.gripper):
            link.log.connect(self._on_log)
        self.capture = start_capture(sim.camera_url, max_fps=settings.camera.max_fps)
        self.capture[1].errored.connect(self._on_camera_error)
        self.vision = start_vision(self.capture[1].latest,
                                   detector=detector_from_settings(settings.vision),
                                   models=models)
        self.vision[1].errored.connect(self._on_vision_error)
        self.sequence = PickSequence(self.robot, self.gripper, self.vision[1], settings=settings,
                                     calibration=calibration)
        self.sequence.log.connect(self._on_log)
        self.robot.connect_to(*sim.robot_address)
        self.gripper.open_port(sim.gripper_port)
        self._closed = False

    def _on_log(self, level: str, message: str) -> None:
        self.messages.append((level, message))
        self._log(level, message)

    # These may run in the capture or vision thread (this class is no QObject); they
    # only append to a list and print, which is safe there.
    def _on_camera_error(self, message: str) -> None:
        self._on_log("error", f"camera: {message}")

    def _on_vision_error(self, message: str) -> None:
        self._on_log("error", f"vision: {message}")

    def wait_ready(self, timeout_s: float = 15.0) -> None:
        """Until both links are up and frames arrive; raises RuntimeError if not."""
        ok = wait_until(self.app, lambda: self.robot.state == "connected"
                        and self.gripper.state == "connected"
                        and self.capture[1].latest() is not None, timeout_s)
        if not ok:
            raise RuntimeError(f"the simulated cell did not come up in {timeout_s:g} s: robot "
                               f"{self.robot.state}, gripper {self.gripper.state}, camera "
                               f"{'frames' if self.capture[1].latest() else 'no frames'}")

    def frame_after(self, t: float, timeout_s: float = 5.0):
        """The first captured frame with a timestamp after ``t`` (monotonic s)."""
        latest = self.capture[1].latest
        if not wait_until(self.app, lambda: (f := latest()) is not None and f.timestamp > t,
                          timeout_s):
            raise RuntimeError(f"no camera frame within {timeout_s:g} s")
        return latest()

    def run_cycle(self, model, *, place_mm=None, kind: str = "pick", timeout_s: float | None = None):
        """Run one pick (or measurement) to its end; returns the PickResult."""
        box: list = []
        self.sequence.finished.connect(box.append)
        try:
            started = (self.sequence.pick(model, place_mm=place_mm) if kind == "pick"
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
        _process(self.app, 0.05)


# --------------------------------------------------------------------------- teaching

def place_for_teaching(cell: HeadlessCell, calibration, name: str, *,
                       turn_deg: float = 0.0):
    """Clear the simulated scene but for ``name`` and lay it in the middle of the view.

    The object's short side lies along the image x axis, turned ``turn_deg`` from it.
    Uses the simulator's ground truth (teaching and tests only). Returns
    ``(frame, corners_px)``: a frame taken after the move, and the object's top face
    projected with the *calibrated* camera, (4, 2) pixels in the order
    (-w/2, -l/2), (w/2, -l/2), (w/2, l/2), (-w/2, l/2) of the object's frame, so that
    corners 0->1 run along its short side.
    """
    import cv2

    from services.geometry import Pose, invert, pose_to_matrix

    sim = cell.sim
    truth = sim.truth()
    objs = {o["name"]: o for o in truth["objects"]}
    if name not in objs:
        raise LookupError(f"no model {name!r} in the library and no object {name!r} in the "
                          f"simulated cell to teach it from (objects: {sorted(objs)})")
    obj = objs[name]
    for other in objs:
        if other != name:
            sim.control("remove", name=other)
    t_base_cam = pose_to_matrix(Pose(*truth["flange"])) @ calibration.T_flange_cam
    r = t_base_cam[:3, :3]
    # the table point under the image centre: put the object there
    n = np.linalg.solve(calibration.intrinsics.matrix, [calibration.intrinsics.cx,
                                                       calibration.intrinsics.cy, 1.0])
    d = r @ n
    centre = t_base_cam[:3, 3] + (-t_base_cam[2, 3] / d[2]) * d
    yaw = math.degrees(math.atan2(r[1, 0], r[0, 0])) + float(turn_deg)  # short side along image x
    sim.control("place", name=name, x=float(centre[0]), y=float(centre[1]), yaw_deg=yaw)
    frame = cell.frame_after(time.monotonic() + 0.3)
    c, si = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    hw, hl, h = obj["width_mm"] / 2, obj["length_mm"] / 2, obj["height_mm"]
    corners = np.array([[centre[0] + c * a - si * b, centre[1] + si * a + c * b, h]
                        for a, b in ((-hw, -hl), (hw, -hl), (hw, hl), (-hw, hl))])
    t_cam_base = invert(t_base_cam)
    pc = corners @ t_cam_base[:3, :3].T + t_cam_base[:3, 3]
    px, _ = cv2.projectPoints(pc.reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                              calibration.intrinsics.matrix, calibration.intrinsics.dist_coeffs)
    return frame, px.reshape(-1, 2)


def teach_from_sim(cell: HeadlessCell, calibration, name: str, *, turn_deg: float = 0.0,
                   margin: float | None = None):
    """Teach ``name`` from the live simulated camera; returns (Model, message).

    The object is laid in the middle of the view by :func:`place_for_teaching` (the
    simulator's ground truth says where it is: teaching only); its top face is projected
    with the *calibrated* camera and the box, shrunk by 3 px, is taught like an
    operator's box. With ``margin`` (a fraction, e.g. 0.25) the box is instead the top
    face's bounding box grown by that fraction: a loose box, as an operator draws one
    around a turned object.
    """
    from app.vision_wiring import detector_from_settings
    from services.vision.models import Thresholds, teach

    s = cell.settings
    frame, px = place_for_teaching(cell, calibration, name, turn_deg=turn_deg)
    roi = loose_box(px, margin)
    model = teach(frame.image, roi, name=name, detector=detector_from_settings(s.vision),
                  thresholds=Thresholds.from_settings(s.vision),
                  grip_force_n=s.gripper.default_force_n)
    msg = (f"taught {name!r} from the simulated camera: box {roi[2]}x{roi[3]} at "
           f"({roi[0]}, {roi[1]}), {model.n_keypoints} keypoints; the box was found from the "
           "simulator's ground truth (teaching only; identification and picking never use it)")
    return model, msg


def loose_box(corners_px, margin: float | None) -> tuple[int, int, int, int]:
    """The teaching box (x, y, w, h) around projected corners: their bounding box shrunk
    by 3 px (``margin`` None, a tight box), or grown by the fraction ``margin``."""
    px = np.asarray(corners_px, dtype=np.float64)
    if margin is None:
        x0, y0 = np.ceil(px.min(0)).astype(int) + 3
        x1, y1 = np.floor(px.max(0)).astype(int) - 3
    else:
        lo, hi = px.min(0), px.max(0)
        grow = (hi - lo) * float(margin) / 2.0
        x0, y0 = np.floor(lo - grow).astype(int)
        x1, y1 = np.ceil(hi + grow).astype(int)
    return int(x0), int(y0), int(x1 - x0), int(y1 - y0)


# ----------------------------------------------------------------------------- cycles

@dataclass
class CycleReport:
    """One cycle's result with the simulator's truth beside it (for reporting)."""

    index: int
    scene_seed: int
    result: object                      # PickResult
    true_position_mm: tuple | None      # the object's top centre before the pick (truth)
    final_position_mm: tuple | None     # where the object lies after the cycle (truth)
    place_error_mm: float | None
    position_error_mm: tuple | None     # computed minus true top centre
    extra: dict = field(default_factory=dict)

    @property
    def placed(self) -> bool:
        return (self.result.success and self.place_error_mm is not None
                and self.place_error_mm <= PLACE_TOLERANCE_MM)

    def to_dict(self) -> dict:
        r = self.result
        m = r.measurement

        def rnd(v):
            return None if v is None else [round(float(x), 3) for x in v]
        return {"cycle": self.index, "scene_seed": self.scene_seed, "success": r.success,
                "placed_within_tolerance": self.placed, "result": r.result,
                "failed_step": r.failed_step, "error": r.error,
                "cycle_time_s": round(r.cycle_time_s, 3),
                "computed_position_mm": None if m is None else rnd(m.triangulation.base_mm),
                "computed_position_binocular_mm": None if m is None or m.binocular is None
                else rnd(m.binocular.base_mm),
                "sigma_mm": None if m is None else rnd(m.triangulation.sigma_base_mm),
                "true_position_mm": rnd(self.true_position_mm),
                "position_error_mm": rnd(self.position_error_mm),
                "final_position_mm": rnd(self.final_position_mm),
                "place_mm": None if r.place_mm is None else list(r.place_mm),
                "place_error_mm": None if self.place_error_mm is None
                else round(self.place_error_mm, 3),
                "grip_force_n": r.grip_force_n, "held_force_n": r.held_force_n,
                "held_opening_mm": r.held_opening_mm,
                "true_width_mm": self.extra.get("true_width_mm"),
                "steps": [s.to_dict() for s in r.steps]}


def _object(truth: dict, name: str) -> dict | None:
    return next((o for o in truth["objects"] if o["name"] == name), None)


def run_cycles(cell: HeadlessCell, model, *, cycles: int, seed: int, place_mm=None,
               run_log=None, on_cycle=None) -> list[CycleReport]:
    """``cycles`` pick-and-place cycles, each on a new scene ``seed + i``."""
    from services.geometry import Pose

    sim, s = cell.sim, cell.settings
    place = tuple(place_mm) if place_mm is not None else tuple(s.pick.place_position_mm)
    home = Pose(*s.robot.home_pose)
    reports = []
    for i in range(cycles):
        scene_seed = seed + i
        truth = sim.truth()
        if Pose(*truth["flange"]).distance_to(home) > 0.5 or truth["moving"]:
            sim.control("home")  # set-up after a failed cycle, not a robot command
        sim.control("scene", seed=scene_seed)
        before = _object(sim.truth(), model.name)
        # a link lost in the last cycle reconnects first (an operator waits for green too)
        wait_until(cell.app, lambda: cell.robot.state == cell.gripper.state == "connected", 15.0)
        res = cell.run_cycle(model, place_mm=place)
        if run_log is not None:
            run_log.append(res.to_row())
        after = _object(sim.truth(), model.name)
        true_top = None if before is None else (before["x"], before["y"],
                                                before["z"] + before["height_mm"])
        final = None if after is None else (after["x"], after["y"], after["z"])
        err = None
        if res.success and final is not None and not after["held"]:
            err = float(np.linalg.norm(np.subtract(final, place)))
        pos_err = None
        if res.measurement is not None and true_top is not None:
            pos_err = tuple(float(a - b) for a, b in zip(res.measurement.triangulation.base_mm,
                                                          true_top, strict=True))
        rep = CycleReport(i, scene_seed, res, true_top, final, err, pos_err,
                          {"true_width_mm": None if before is None else before["width_mm"]})
        reports.append(rep)
        if on_cycle is not None:
            on_cycle(rep)
    return reports


def summarise(reports: list[CycleReport]) -> dict:
    n = len(reports)
    ok = [r for r in reports if r.placed]
    times = [r.result.cycle_time_s for r in reports if r.result.success]
    errs = [r.place_error_mm for r in reports if r.place_error_mm is not None]
    pos = [np.linalg.norm(r.position_error_mm) for r in reports if r.position_error_mm]
    # how far the fingers stayed open on the held object beyond its true width: 0 when
    # they closed across its short side, more the further the grasp turned from it
    wide = [r.result.held_opening_mm - r.extra["true_width_mm"] for r in reports
            if r.result.held and r.result.held_opening_mm is not None
            and r.extra.get("true_width_mm") is not None]
    failures: dict[str, int] = {}
    for r in reports:
        if not r.placed:
            key = r.result.failed_step or "placed too far"
            failures[key] = failures.get(key, 0) + 1
    return {"cycles": n, "succeeded": len(ok), "place_tolerance_mm": PLACE_TOLERANCE_MM,
            "median_cycle_time_s": round(statistics.median(times), 3) if times else None,
            "max_cycle_time_s": round(max(times), 3) if times else None,
            "worst_place_error_mm": round(max(errs), 3) if errs else None,
            "median_place_error_mm": round(statistics.median(errs), 3) if errs else None,
            "median_position_error_mm": round(float(np.median(pos)), 3) if pos else None,
            "worst_position_error_mm": round(float(np.max(pos)), 3) if pos else None,
            "median_opening_over_width_mm": round(statistics.median(wide), 2) if wide else None,
            "worst_opening_over_width_mm": round(max(wide), 2) if wide else None,
            "failures_by_step": failures}


# -------------------------------------------------------------------------------- CLI

def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", help="name of the model to pick (taught from the simulated "
                                 "camera first if it is not in the library)")
    p.add_argument("--place", nargs=3, type=float, metavar=("X", "Y", "Z"),
                   help="place position, base frame mm (default: settings pick.place_position_mm)")
    p.add_argument("--sim", action="store_true",
                   help="run on the simulated cell (required headless)")
    p.add_argument("--robot", choices=ROBOT_KINDS, default=None,
                   help="robot kind to drive on the simulated cell (default: settings robot.kind)")
    p.add_argument("--gripper", choices=GRIPPER_KINDS, default=None,
                   type=lambda v: "robotiq-2f" if v == "robotiq" else v,
                   help="gripper kind to drive on the simulated cell (default: settings "
                        "gripper.kind); 'robotiq' is short for 'robotiq-2f'")
    p.add_argument("--json", action="store_true", help="print machine-readable JSON")
    p.add_argument("--seed", type=int, default=None,
                   help="scene seed of the first cycle (cycle i uses seed + i; default: "
                        "settings sim.seed)")
    p.add_argument("--cycles", type=int, default=1, help="cycles to run, each on a new scene")
    p.add_argument("--settings", type=Path, default=None,
                   help="settings file (default: the user's config directory)")


def _fmt(v) -> str:
    return "–" if v is None else "(" + ", ".join(f"{x:.1f}" for x in v) + ")"


def _print_cycle(rep: CycleReport) -> None:
    r = rep.result
    d = rep.to_dict()
    status = "ok" if rep.placed else ("FAILED" if not r.success else "PLACED TOO FAR")
    line = (f"cycle {rep.index + 1} (scene {rep.scene_seed}): {status}, "
            f"{r.cycle_time_s:.2f} s; computed {_fmt(d['computed_position_mm'])} mm, "
            f"true {_fmt(d['true_position_mm'])} mm")
    if rep.place_error_mm is not None:
        line += f"; place error {rep.place_error_mm:.2f} mm"
    if r.error:
        line += f"; {r.error}"
    print(line, flush=True)


def run(args: argparse.Namespace) -> int:
    if not args.sim:
        print("gripsight pick: only --sim is available headless (the console picks on "
              "hardware)", file=sys.stderr)
        return 2
    if args.cycles < 1:
        print(f"gripsight pick: --cycles must be >= 1, got {args.cycles}", file=sys.stderr)
        return 2
    from services.settings import load_settings, with_value

    settings, problems = load_settings(args.settings)
    for p in problems:
        print(f"gripsight pick: settings: {p}", file=sys.stderr)
    if args.robot:
        settings = with_value(settings, "robot.kind", args.robot)
    if args.gripper:
        settings = with_value(settings, "gripper.kind", args.gripper)
    return pick_on_sim(settings, args.model, place=args.place, seed=args.seed,
                       cycles=args.cycles, as_json=args.json)


def pick_on_sim(settings, model_name: str, *, place=None, seed=None, cycles: int = 1,
                as_json: bool = False, out=None, teach_turn_deg: float = 0.0,
                teach_margin: float | None = None) -> int:
    """Start a simulated cell and run ``cycles`` pick-and-place cycles; print the result.

    A model not in the library is taught first (:func:`teach_from_sim`, with
    ``teach_turn_deg`` and ``teach_margin``: a loose box around a turned object)."""
    from PySide6 import QtCore

    from app.composition import start_sim
    from app.pick_calibration import ensure_calibration
    from services.paths import library_dir
    from services.run_log import RunLog
    from services.vision.models import ModelLibrary, ModelNotFoundError, VisionInputError

    out = out or sys.stdout
    notes: list[str] = []

    def say(level: str, msg: str) -> None:
        if not as_json and level in ("warning", "error") or msg.startswith("pick: calibration") \
                or "headless calibration" in msg:
            print(msg, file=sys.stderr if as_json else out, flush=True)

    QtCore.QCoreApplication.instance() or QtCore.QCoreApplication(sys.argv[:1])
    seed = settings.sim.seed if seed is None else int(seed)
    try:
        calibration = ensure_calibration(settings, simulated=True, log=say)
    except Exception as exc:
        print(f"gripsight pick: no calibration: {exc}", file=sys.stderr)
        return 1
    notes.append(f"calibration: {calibration.description}")
    library = ModelLibrary(library_dir(settings.vision.library_dir))
    try:
        model = library.get(model_name)
        taught = False
    except ModelNotFoundError:
        model, taught = None, True
    except VisionInputError as exc:
        print(f"gripsight pick: model {model_name!r}: {exc}", file=sys.stderr)
        return 1
    sim = start_sim(settings, seed=seed)
    cell = None
    try:
        cell = HeadlessCell(settings, sim, calibration, [model] if model else [],
                            log=lambda lv, m: say(lv, m))
        cell.wait_ready()
        if model is None:
            try:
                model, msg = teach_from_sim(cell, calibration, model_name,
                                            turn_deg=teach_turn_deg, margin=teach_margin)
            except (LookupError, VisionInputError) as exc:
                print(f"gripsight pick: {exc}", file=sys.stderr)
                return 1
            library.add(model)
            cell.vision[1].set_models([model])
            notes.append(msg)
            if not as_json:
                print(msg, file=out, flush=True)
        t0 = time.monotonic()
        reports = run_cycles(cell, model, cycles=cycles, seed=seed, place_mm=place,
                             run_log=RunLog(),
                             on_cycle=None if as_json else _print_cycle)
        wall = time.monotonic() - t0
    finally:
        if cell is not None:
            cell.close()
        sim.stop()
    summary = summarise(reports)
    summary["wall_time_s"] = round(wall, 1)
    if as_json:
        doc = {"model": model_name, "taught": taught, "notes": notes, "summary": summary,
               "cycles": [r.to_dict() for r in reports]}
        if cycles == 1:
            doc.update(reports[0].to_dict())
        print(json.dumps(doc, indent=2), file=out)
    else:
        s = summary
        print(f"{s['succeeded']} of {s['cycles']} cycles placed the object within "
              f"{PLACE_TOLERANCE_MM:g} mm; median cycle time {s['median_cycle_time_s']} s; "
              f"worst place error {s['worst_place_error_mm']} mm", file=out)
    return 0 if summary["succeeded"] == len(reports) else 1
