"""What a pick (or a measurement) produced: immutable records, Qt-free.

They cross from the sequence to the widgets, the run log and the headless report as
they are. ``to_dict`` gives JSON-ready summaries; :meth:`PickResult.to_row` the run
log's columns (:mod:`services.run_log`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

from services.geometry import Pose
from services.pick.plan import PickPlan
from services.vision.stereo import StereoPosition

__all__ = ["StepRecord", "ViewRecord", "Measurement", "PickResult", "SUCCESS", "FAILED",
           "STOPPED"]

SUCCESS, FAILED, STOPPED = "success", "failed", "stopped"


def _r(v, nd=3):
    return None if v is None else round(float(v), nd)


@dataclass(frozen=True)
class StepRecord:
    """One step of a cycle.

    Attributes
    ----------
    name : str
    started_s : float
        Start, seconds after the cycle started.
    duration_s : float
    outcome : {"done", "failed", "stopped"}
    detail : str
        What the step found or why it failed.
    """

    name: str
    started_s: float
    duration_s: float
    outcome: str
    detail: str = ""

    def to_dict(self) -> dict:
        return {"name": self.name, "started_s": _r(self.started_s), "duration_s":
                _r(self.duration_s), "outcome": self.outcome, "detail": self.detail}


@dataclass(frozen=True)
class ViewRecord:
    """One of the two views: where the robot was and what identification found.

    Attributes
    ----------
    pose : Pose
        Flange pose the robot reported for this view.
    frame_seq : int
        Sequence number of the frame identified.
    frame_age_s : float
        Frame exposure time (``Frame.exposed``) minus the time the robot reported the
        motion done (or the pose
        read, for view 1): how long after settling the frame was taken.
    centre_px : (2,) tuple
        The chosen detection's centre, observed pixels.
    angle_deg : float or None
    inliers : int
    colour_score : float or None
    candidates : int
        Accepted instances of the model in the frame.
    detail : str
        The detection's own explanation.
    """

    pose: Pose
    frame_seq: int
    frame_age_s: float
    centre_px: tuple[float, float]
    angle_deg: float | None
    inliers: int
    colour_score: float | None
    candidates: int
    detail: str

    def to_dict(self) -> dict:
        return {"pose": [round(v, 3) for v in self.pose.as_tuple()], "frame_seq": self.frame_seq,
                "frame_age_s": _r(self.frame_age_s), "centre_px": [_r(v, 2) for v in
                                                                   self.centre_px],
                "angle_deg": _r(self.angle_deg, 2), "inliers": self.inliers,
                "colour_score": _r(self.colour_score, 1), "candidates": self.candidates,
                "detail": self.detail}


def _stereo_dict(p: StereoPosition | None) -> dict | None:
    if p is None:
        return None
    return {"method": p.method, "camera_mm": [_r(v) for v in p.camera_mm],
            "base_mm": None if p.base_mm is None else [_r(v) for v in p.base_mm],
            "sigma_camera_mm": [_r(v) for v in p.sigma_camera_mm],
            "sigma_base_mm": None if p.sigma_base_mm is None else [_r(v) for v in
                                                                   p.sigma_base_mm],
            "disparity_px": _r(p.disparity_px), "ray_gap_mm": _r(p.ray_gap_mm),
            "baseline_mm": _r(p.baseline_mm)}


@dataclass(frozen=True)
class Measurement:
    """The two-view 3-D position of one object (pick steps 1-3).

    Attributes
    ----------
    model : str
    view1, view2 : ViewRecord
    triangulation : StereoPosition
        The general method from the two poses the robot reached (used for the pick).
    binocular : StereoPosition or None
        The paper's eqs. (2)-(4) with the commanded D (reported for comparison); None
        when it was degenerate.
    binocular_error : str
        Why ``binocular`` is None.
    short_axis_deg : float or None
        Base-frame direction of the object's short side.
    calibration : str
        Which intrinsics and hand-eye were used.
    """

    model: str
    view1: ViewRecord
    view2: ViewRecord
    triangulation: StereoPosition
    binocular: StereoPosition | None
    binocular_error: str = ""
    short_axis_deg: float | None = None
    calibration: str = ""

    @property
    def base_mm(self) -> tuple[float, float, float]:
        return self.triangulation.base_mm  # type: ignore[return-value]

    def to_dict(self) -> dict:
        return {"model": self.model, "view1": self.view1.to_dict(),
                "view2": self.view2.to_dict(),
                "triangulation": _stereo_dict(self.triangulation),
                "binocular": _stereo_dict(self.binocular),
                "binocular_error": self.binocular_error,
                "short_axis_deg": _r(self.short_axis_deg, 2), "calibration": self.calibration}


@dataclass(frozen=True)
class PickResult:
    """The outcome of one cycle (a pick or a measurement).

    Attributes
    ----------
    kind : {"pick", "measure"}
    model : str
    result : {"success", "failed", "stopped"}
    started_at : str
        ISO 8601 UTC wall time of the start.
    cycle_time_s : float
        From start to the end (success or not).
    failed_step : str or None
    error : str
        Why it failed or stopped ("" on success); names the step.
    measurement : Measurement or None
    plan : PickPlan or None
    grip_force_n : float or None
        Force commanded for the grip.
    held_force_n : float or None
        Force the gripper reported when the grip was checked.
    held_opening_mm : float or None
        Finger opening the gripper reported then: the object's width across the fingers
        when it is held (the grasp closed across its short side if this is its width).
    held : bool or None
    force_samples : tuple of (float, float)
        (seconds since the grip started, force N) during the grip.
    place_mm : (3,) tuple or None
    steps : tuple of StepRecord
    view_plan : services.pick.view_plan.ViewPlan or None
        Where the camera went for the two views (re-centring, baseline, expected depth
        sigma).
    slot : int or None
        The place pattern's slot the object was put in (None: not placed, or no
        pattern).
    place_pattern : str
        The pattern the slot belongs to (``PlacePattern.key``), "" without one.
    nothing_found : bool
        View 1 showed no accepted instance of the model (for pick all: none is left).
    """

    kind: str
    model: str
    result: str
    started_at: str
    cycle_time_s: float
    failed_step: str | None = None
    error: str = ""
    measurement: Measurement | None = None
    plan: PickPlan | None = None
    grip_force_n: float | None = None
    held_force_n: float | None = None
    held: bool | None = None
    force_samples: tuple[tuple[float, float], ...] = field(default=(), repr=False)
    place_mm: tuple[float, float, float] | None = None
    steps: tuple[StepRecord, ...] = field(default=(), repr=False)
    held_opening_mm: float | None = None
    view_plan: object = None
    slot: int | None = None
    place_pattern: str = ""
    nothing_found: bool = False

    @property
    def success(self) -> bool:
        return self.result == SUCCESS

    def to_dict(self) -> dict:
        return {"kind": self.kind, "model": self.model, "result": self.result,
                "success": self.success, "started_at": self.started_at,
                "cycle_time_s": _r(self.cycle_time_s), "failed_step": self.failed_step,
                "error": self.error,
                "measurement": None if self.measurement is None else self.measurement.to_dict(),
                "plan": None if self.plan is None else self.plan.to_dict(),
                "grip_force_n": _r(self.grip_force_n, 2), "held_force_n":
                _r(self.held_force_n, 2), "held": self.held,
                "held_opening_mm": _r(self.held_opening_mm, 2),
                "force_samples": [[_r(t), _r(f, 2)] for t, f in self.force_samples],
                "place_mm": None if self.place_mm is None else list(self.place_mm),
                "view_plan": None if self.view_plan is None else self.view_plan.to_dict(),
                "slot": self.slot, "place_pattern": self.place_pattern,
                "steps": [s.to_dict() for s in self.steps]}

    def to_row(self) -> dict:
        """The run log's columns (see :mod:`services.run_log`)."""
        m = self.measurement
        tri = m.triangulation if m is not None else None
        bino = m.binocular if m is not None else None
        cam = tri.camera_mm if tri is not None else (None, None, None)
        base = tri.base_mm if tri is not None and tri.base_mm else (None, None, None)
        sig = tri.sigma_base_mm if tri is not None and tri.sigma_base_mm else (None, None, None)
        bcam = bino.camera_mm if bino is not None else (None, None, None)
        place = self.place_mm or (None, None, None)
        details = {"steps": [s.to_dict() for s in self.steps],
                   "measurement": None if m is None else m.to_dict(),
                   "plan": None if self.plan is None else self.plan.to_dict(),
                   "view_plan": None if self.view_plan is None else self.view_plan.to_dict(),
                   "force_samples": [[_r(t), _r(f, 2)] for t, f in self.force_samples]}
        return {
            "started_at": self.started_at, "kind": self.kind, "model": self.model,
            "result": self.result, "failed_step": self.failed_step, "error": self.error,
            "cycle_time_s": self.cycle_time_s,
            "camera_x_mm": cam[0], "camera_y_mm": cam[1], "camera_z_mm": cam[2],
            "base_x_mm": base[0], "base_y_mm": base[1], "base_z_mm": base[2],
            "sigma_x_mm": sig[0], "sigma_y_mm": sig[1], "sigma_z_mm": sig[2],
            "binocular_x_mm": bcam[0], "binocular_y_mm": bcam[1], "binocular_z_mm": bcam[2],
            "disparity_px": tri.disparity_px if tri is not None else None,
            "grip_force_n": self.grip_force_n, "held_force_n": self.held_force_n,
            "place_x_mm": place[0], "place_y_mm": place[1], "place_z_mm": place[2],
            "calibration": m.calibration if m is not None else None,
            "details": json.dumps(details),
            "slot": self.slot, "place_pattern": self.place_pattern or None,
        }
