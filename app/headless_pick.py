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

from services.cell.headless import HeadlessCell as ServiceCell
from services.cell.headless import wait_until
from services.settings import GRIPPER_KINDS, ROBOT_KINDS

__all__ = ["add_arguments", "run", "HeadlessCell", "CycleReport", "teach_from_sim",
           "run_cycles", "PLACE_TOLERANCE_MM", "wait_until"]

#: A cycle counts as a success when the object ends this close to the place position.
PLACE_TOLERANCE_MM = 5.0


class HeadlessCell(ServiceCell):
    """Links, capture, vision and the pick sequence on a running simulated cell.

    Parameters
    ----------
    settings : Settings
    sim : SimProcess
    calibration : CellCalibration
    models : sequence of Model
        What the vision worker identifies.
    camera_url : str, optional
        Read the camera here instead of the simulator's own stream (a relay).
    """

    def __init__(self, settings, sim, calibration, models, *, log=None,
                 camera_url: str | None = None) -> None:
        from app.cell_wiring import cell_parts

        super().__init__(settings, **cell_parts(settings, camera=camera_url or sim.camera_url,
                                                calibration=calibration, models=models),
                         log=log)
        self.sim = sim
        self.connect(sim.robot_address, sim.gripper_port)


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
    from services.gripper.forces import default_force_n
    from services.vision.features import DetectorSettings
    from services.vision.models import Thresholds, teach

    s = cell.settings
    frame, px = place_for_teaching(cell, calibration, name, turn_deg=turn_deg)
    roi = loose_box(px, margin)
    model = teach(frame.image, roi, name=name, detector=DetectorSettings.from_settings(s.vision),
                  thresholds=Thresholds.from_settings(s.vision),
                  grip_force_n=default_force_n(s.gripper))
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


def cycle_report(index: int, scene_seed: int, res, before: dict | None, after: dict | None,
                 place) -> CycleReport:
    """A cycle's result beside the simulator's truth of the object before and after."""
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
    return CycleReport(index, scene_seed, res, true_top, final, err, pos_err,
                       {"true_width_mm": None if before is None else before["width_mm"]})


def follow_progress(sequence, progress):
    """Show the sequence's current step on ``progress``; returns the disconnecting call."""
    if progress is None:
        return lambda: None
    sequence.step_started.connect(progress.step)
    return lambda: sequence.step_started.disconnect(progress.step)


def home_for_setup(sim, settings) -> None:
    """Put the simulated arm home when a failed cycle left it elsewhere (set-up, through
    the control port: not a robot command)."""
    from services.geometry import Pose

    truth = sim.truth()
    if Pose(*truth["flange"]).distance_to(Pose(*settings.robot.home_pose)) > 0.5 \
            or truth["moving"]:
        sim.control("home")


def run_cycles(cell: HeadlessCell, model, *, cycles: int, seed: int, place_mm=None,
               run_log=None, on_cycle=None, layout: str = "paper",
               progress=None) -> list[CycleReport]:
    """``cycles`` pick-and-place cycles, each on a new scene ``seed + i`` of ``layout``.

    The place is the next free slot of ``settings.pick.place_pattern`` (from
    ``place_mm`` or the place position); the cycles end early when the pattern is full.
    """
    from services.pick.place_pattern import PlacePattern

    sim, s = cell.sim, cell.settings
    pattern = PlacePattern.from_settings(s.pick, origin_mm=place_mm)
    reports = []
    unfollow = follow_progress(cell.sequence, progress)
    try:
        for i in range(cycles):
            slot = run_log.next_slot(pattern.key) if run_log is not None and \
                pattern.n_slots is not None else 0
            if pattern.n_slots is not None and slot >= pattern.n_slots:
                cell._on_log("error", f"pick: the place pattern is full ({pattern.describe()}); "
                             f"{i} of {cycles} cycles run; reset the slots to go on")
                break
            place = pattern.position(slot)
            scene_seed = seed + i
            home_for_setup(sim, s)
            sim.control("scene", seed=scene_seed, layout=layout)
            before = _object(sim.truth(), model.name)
            # a link lost in the last cycle reconnects first (an operator waits for green too)
            wait_until(cell.app, lambda: cell.robot.state == cell.gripper.state == "connected",
                       15.0)
            if progress is not None:
                progress.start_item()
            res = cell.run_cycle(model, place_mm=place, slot=slot, place_pattern=pattern.key)
            if run_log is not None:
                run_log.append(res.to_row())
            rep = cycle_report(i, scene_seed, res, before, _object(sim.truth(), model.name),
                               place)
            if progress is not None:
                progress.finish_item(ok=rep.placed)
            reports.append(rep)
            if on_cycle is not None:
                on_cycle(rep)
    finally:
        unfollow()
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
    baselines: dict[str, int] = {}
    for r in reports:
        vp = r.result.view_plan
        if vp is not None:
            key = ("re-centred, " if vp.recentre is not None else "") + \
                f"{vp.baseline_mm:.0f} mm at {vp.direction_deg:+.0f} deg"
            baselines[key] = baselines.get(key, 0) + 1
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
            "failures_by_step": failures,
            "baselines_chosen": dict(sorted(baselines.items(), key=lambda kv: -kv[1]))}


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
    p.add_argument("--all", action="store_true",
                   help="pick every instance of the model on one scene, nearest first, into "
                        "the place pattern's next free slots, until none is left")
    p.add_argument("--pattern", choices=("single", "row", "grid"), default=None,
                   help="place pattern (default: settings pick.place_pattern; a row or grid "
                        "of pick.place_cols x pick.place_rows slots)")
    p.add_argument("--reset-slots", action="store_true",
                   help="empty the place pattern's slots first (its next free slot is kept "
                        "in the run log across runs)")
    p.add_argument("--scene", choices=("paper", "border", "yellow4"), default="paper",
                   help="simulated scene layout: the paper's scene, the same with the target "
                        "near the image border (side or corner by seed), or four yellow clips "
                        "and the white clip")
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
    if args.pattern:
        settings = with_value(settings, "pick.place_pattern", args.pattern)
    return pick_on_sim(settings, args.model, place=args.place, seed=args.seed,
                       cycles=args.cycles, as_json=args.json, layout=args.scene,
                       pick_all=args.all, reset_slots=args.reset_slots)


def pick_on_sim(settings, model_name: str, *, place=None, seed=None, cycles: int = 1,
                as_json: bool = False, out=None, teach_turn_deg: float = 0.0,
                teach_margin: float | None = None, layout: str = "paper",
                pick_all: bool = False, reset_slots: bool = False, progress=None) -> int:
    """Start a simulated cell and run ``cycles`` pick-and-place cycles (or, with
    ``pick_all``, pick every instance on scene ``seed``); print the result.

    A model not in the library is taught first (:func:`teach_from_sim`, with
    ``teach_turn_deg`` and ``teach_margin``: a loose box around a turned object).
    Progress goes to ``progress`` (default: a :class:`services.progress.Progress` on
    standard error, shown only when that is a terminal)."""
    from PySide6 import QtCore

    from services.paths import library_dir
    from services.pick.calibration_choice import ensure_calibration
    from services.run_log import RunLog
    from services.sim.process import start_sim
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
    from services.sim.world import PLAIN_BLOCKS

    # the texture-poor blocks are in the simulated scenes only when asked for
    sim = start_sim(settings, seed=seed,
                    extra_args=("--plain-blocks",) if model_name in PLAIN_BLOCKS else ())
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
        from services.pick.place_pattern import PlacePattern
        from services.progress import Progress

        pattern = PlacePattern.from_settings(settings.pick, origin_mm=place)
        run_log = RunLog()
        if reset_slots:
            run_log.reset_slots(pattern.key)
        if progress is None:
            progress = Progress(None if pick_all else cycles, what="cycle")

        def printed(rep) -> None:
            progress.clear()
            _print_cycle(rep)
        t0 = time.monotonic()
        if pick_all:
            outcome, reports, unmoved = run_pick_all(
                cell, model, pattern=pattern, run_log=run_log, seed=seed, layout=layout,
                progress=progress, on_cycle=None if as_json else printed)
        else:
            reports = run_cycles(cell, model, cycles=cycles, seed=seed, place_mm=place,
                                 run_log=run_log, layout=layout, progress=progress,
                                 on_cycle=None if as_json else printed)
        wall = time.monotonic() - t0
        progress.close()
    finally:
        if cell is not None:
            cell.close()
        sim.stop()
    if pick_all:
        return _report_all(outcome, reports, unmoved, pattern, model_name, taught, notes,
                           wall, as_json, out)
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
    return 0 if summary["succeeded"] == len(reports) == cycles else 1


def _report_all(outcome, reports, unmoved, pattern, model_name, taught, notes, wall,
                as_json, out) -> int:
    doc = summarise_all(outcome, reports, unmoved, pattern)
    doc["wall_time_s"] = round(wall, 1)
    if as_json:
        print(json.dumps({"model": model_name, "taught": taught, "notes": notes,
                          "pick_all": doc, "cycles": [r.to_dict() | {
                              "object": r.extra.get("object"), "slot": r.extra.get("slot")}
                              for r in reports]}, indent=2), file=out)
    else:
        print(f"pick all: {outcome.message}; place pattern: {doc['pattern']}", file=out)
        for s in doc["slots"]:
            print(f"  {s['object']}: slot {s['slot'] + 1}, place error "
                  f"{s['place_error_mm']} mm", file=out)
        print(f"  left where they were: {', '.join(unmoved) or 'none'}", file=out)
    return 0 if outcome.success else 1


# --------------------------------------------------------------------------- pick all
# ``gripsight pick MODEL --sim --all``: pick every instance on one simulated scene. The
# wiring of :class:`services.pick.pick_all.PickAll` on a :class:`HeadlessCell`, and the
# report beside the simulator's truth (for the report only, as for ``--cycles``): which
# object each cycle moved, where it ended against its slot, and whether anything else on
# the table moved.

#: An object that moved less than this counts as left where it was, mm.
UNMOVED_MM = 0.5


def _objects(truth: dict) -> dict[str, dict]:
    return {o["name"]: o for o in truth["objects"]}


def _moved(before: dict, after: dict) -> float:
    return math.hypot(after["x"] - before["x"], after["y"] - before["y"])


def run_pick_all(cell, model, *, pattern, run_log=None, seed: int, layout: str = "paper",
                 progress=None, on_cycle=None, timeout_s: float | None = None):
    """Lay out scene ``seed`` and pick every ``model`` on it into ``pattern``.

    Returns ``(outcome, reports, unmoved)``: the :class:`PickAllOutcome`, one
    :class:`CycleReport` per cycle (the object it moved, its slot as the place), and
    the names of the objects that ended where they started.
    """
    from services.pick.pick_all import PickAll

    sim = cell.sim
    home_for_setup(sim, cell.settings)
    sim.control("scene", seed=seed, layout=layout)
    start = _objects(sim.truth())
    runner = PickAll(cell.sequence, pattern=pattern, run_log=run_log, vision=cell.vision[1])
    reports, box = [], []
    state = {"before": start, "place": None}

    def started(n: int, slot: int, _name: str) -> None:
        state["before"] = _objects(sim.truth())
        state["place"] = pattern.position(slot if pattern.n_slots is not None else 0)
        if progress is not None:
            progress.start_item()

    def finished(res) -> None:
        if run_log is not None:
            run_log.append(res.to_row())
        before, after = state["before"], _objects(sim.truth())
        moved = [(n, _moved(before[n], after[n])) for n in before if n in after]
        name = max(moved, key=lambda m: m[1])[0] if moved else None
        if name is not None and _moved(before[name], after[name]) < UNMOVED_MM:
            name = None  # nothing moved (view 1 found none, or a failure before the grip)
        rep = cycle_report(len(reports), seed, res, before.get(name), after.get(name),
                           state["place"])
        rep.extra["object"] = name
        rep.extra["slot"] = res.slot
        reports.append(rep)
        if progress is not None:
            progress.finish_item(ok=res.success)
        if on_cycle is not None:
            on_cycle(rep)

    runner.cycle_started.connect(started)
    runner.cycle_finished.connect(finished)
    runner.finished.connect(box.append)
    unfollow = follow_progress(cell.sequence, progress)
    try:
        if not runner.start(model):
            raise RuntimeError("a pick is already running")
        limit = timeout_s or 100 * cell.settings.pick.step_timeout_s
        if not wait_until(cell.app, lambda: bool(box), limit):
            runner.stop(f"the run did not end in {limit:g} s")
            wait_until(cell.app, lambda: bool(box), 5.0)
    finally:
        unfollow()
        cell.sequence.finished.disconnect(runner._on_cycle)
        cell.vision[1].identified.disconnect(runner._on_vision)
    end = _objects(sim.truth())
    unmoved = sorted(n for n in start if n in end and _moved(start[n], end[n]) < UNMOVED_MM)
    return box[0], reports, unmoved


def summarise_all(outcome, reports, unmoved, pattern) -> dict:
    placed = [r for r in reports if r.extra.get("slot") is not None]
    return {"end": outcome.end, "message": outcome.message, "picked": outcome.picked,
            "cycles": len(reports), "pattern": pattern.describe(),
            "slots": [{"object": r.extra.get("object"), "slot": r.extra.get("slot"),
                       "place_mm": list(r.result.place_mm),
                       "final_mm": None if r.final_position_mm is None
                       else [round(v, 2) for v in r.final_position_mm],
                       "place_error_mm": None if r.place_error_mm is None
                       else round(r.place_error_mm, 3)} for r in placed],
            "unmoved": unmoved}
