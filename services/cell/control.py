"""What a line controller may ask of a cell, and when: the cell's state machine, its
commands and their refusals, in the cell's Qt thread.

    [OPC UA method (server thread)] --submit(fn, Future)--> [CellControl (Qt thread)]
        identify / measure / pick / stop / reset --> PickSequence, vision worker, links
        --Future result or Refused(code, reason)--> [the method's answer]
    [PickSequence.finished], [vision results] --> counters, LastResult, result_ready

The states follow OPC 40100-1 (Machine Vision)'s vision state machine: Preoperational
(a link, the camera or the calibration is not there yet), Operational (with the
automatic-mode sub-states Ready and SingleExecution), Halted (after Stop, until
Reset) and Error (a device link was lost during a cycle, until Reset with the links
back; lost while idle, the cell is Preoperational until the link is back).

A motion command (Measure, Pick) runs only when the console allows it
(``motion_allowed``: the operator switched to remote; the headless service always
does), nothing runs, the cell is Operational, and its arguments are valid; anything
else is refused with a status code name and the reason, before anything is sent to a
device.
"""

from __future__ import annotations

import datetime as _dt
import math
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from dataclasses import dataclass, field

from PySide6 import QtCore

__all__ = ["CellControl", "Refused", "CellResult", "BAD_INVALID_ARGUMENT", "BAD_INVALID_STATE",
           "BAD_NOT_IMPLEMENTED", "BAD_TIMEOUT", "IDENTIFY_TIMEOUT_S"]

BAD_INVALID_ARGUMENT = "BadInvalidArgument"
BAD_INVALID_STATE = "BadInvalidState"
BAD_NOT_IMPLEMENTED = "BadNotImplemented"
BAD_TIMEOUT = "BadTimeout"
#: Identify waits at most this long for a frame taken after the call to be identified.
IDENTIFY_TIMEOUT_S = 5.0
_POLL_MS = 200


class Refused(Exception):
    """A command not carried out: ``code`` (an OPC UA status code name) and why."""

    def __init__(self, code: str, reason: str) -> None:
        super().__init__(f"{code}: {reason}")
        self.code, self.reason = code, reason


def _now_iso() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="milliseconds")


@dataclass(frozen=True)
class CellResult:
    """One identification or cycle, as the line reads it (``LastResult``, the event).

    ``x, y, z`` are base-frame mm (NaN when not measured); ``centre_px`` the image
    centre of an identification; ``step`` the failed step ("" on success).
    """

    kind: str                       # "identify", "measure" or "pick"
    model: str
    result: str                     # "found", "not found", "success", "failed", "stopped"
    step: str = ""
    error: str = ""
    x: float = math.nan
    y: float = math.nan
    z: float = math.nan
    sigma: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    centre_px: tuple[float, float] = (math.nan, math.nan)
    angle_deg: float = math.nan
    inliers: int = 0
    colour_score: float = math.nan
    candidates: int = 0
    cycle_time_s: float = math.nan
    time: str = field(default_factory=_now_iso)

    @classmethod
    def from_pick(cls, res) -> CellResult:
        """From a :class:`services.pick.results.PickResult`."""
        m = res.measurement
        kw: dict = {}
        if m is not None:
            kw.update(zip("xyz", (float(v) for v in m.triangulation.base_mm), strict=True))
            if m.triangulation.sigma_base_mm is not None:
                kw["sigma"] = tuple(float(v) for v in m.triangulation.sigma_base_mm)
            v = m.view2
            kw.update(centre_px=tuple(float(c) for c in v.centre_px), inliers=int(v.inliers),
                      angle_deg=math.nan if v.angle_deg is None else float(v.angle_deg),
                      colour_score=math.nan if v.colour_score is None else float(v.colour_score),
                      candidates=int(v.candidates))
        return cls(res.kind, res.model, res.result, res.failed_step or "", res.error,
                   cycle_time_s=float(res.cycle_time_s), **kw)


def _best(ident, name: str):
    accepted = [d for d in ident.for_model(name) if d.accepted]
    return (max(accepted, key=lambda d: d.inliers), len(accepted)) if accepted else (None, 0)


class CellControl(QtCore.QObject):
    """The cell's commands for a line controller, with their refusals.

    Parameters
    ----------
    sequence : PickSequence
    vision : IdentifyWorker
        ``identified`` signal, ``models()``, ``set_models()``.
    robot, gripper : device links (``state``, ``stop()``, ``stop_fingers()``, ``disconnected``)
    camera_ok : callable() -> bool
        Whether frames arrive.
    models : callable() -> sequence of Model
        The taught models (the recipes).
    motion_allowed : callable() -> str, keyword-only
        "" when motion commands may run, else why not (the console: remote off).
    parent : QObject, optional

    Signals
    -------
    state_changed(str, str)
        State and automatic-mode sub-state ("" outside Operational).
    links_changed(object)
        ``{"camera": ..., "robot": ..., "gripper": ...}`` states.
    result_ready(object)
        A :class:`CellResult` per identification and per cycle.
    counters_changed(object)
        The counters dict.
    recipes_changed(object)
        The taught models as recipes: a list of dicts (name, thresholds, grip force).
    command(str, str)
        Who (the session's user) and what was asked, as a line of text.
    log(str, str)
        Level, message.
    """

    state_changed = QtCore.Signal(str, str)
    links_changed = QtCore.Signal(object)
    result_ready = QtCore.Signal(object)
    counters_changed = QtCore.Signal(object)
    recipes_changed = QtCore.Signal(object)
    command = QtCore.Signal(str, str)
    log = QtCore.Signal(str, str)

    def __init__(self, sequence, vision, robot, gripper, *, camera_ok: Callable[[], bool],
                 models: Callable[[], Sequence], motion_allowed: Callable[[], str] = lambda: "",
                 parent: QtCore.QObject | None = None) -> None:
        super().__init__(parent)
        self.sequence, self.vision, self.robot, self.gripper = sequence, vision, robot, gripper
        self._camera_ok, self._models, self._motion_allowed = camera_ok, models, motion_allowed
        self.counters = {"Identifications": 0, "Measurements": 0, "Picks": 0,
                         "PicksSucceeded": 0, "PicksFailed": 0, "Refusals": 0}
        self.last_result: CellResult | None = None
        self.selected_recipe = ""
        self._halted = ""
        self._error = ""
        self._cycle: tuple[str, Future] | None = None
        self._identify: list[tuple[str, float, Future]] = []
        self._state = ("", "")
        self._links: dict = {}
        self._recipes: list = []
        self._failed_at: float | None = None
        self._shut = False
        sequence.finished.connect(self._on_finished)
        vision.identified.connect(self._on_vision)
        for name, link in (("robot", robot), ("gripper", gripper)):
            link.disconnected.connect(lambda why, n=name: self._on_lost(n, why))
        self._timer = QtCore.QTimer(self)
        self._timer.setInterval(_POLL_MS)
        self._timer.timeout.connect(self._poll)
        self._timer.start()
        self._poll()

    # --- state --------------------------------------------------------------------------
    def links(self) -> dict:
        return {"camera": "connected" if self._camera_ok() else "no frames",
                "robot": self.robot.state, "gripper": self.gripper.state}

    def state(self) -> tuple[str, str]:
        """(state, automatic-mode sub-state) after OPC 40100-1's vision state machine."""
        if self._halted:
            return "Halted", ""
        if self._error:
            return "Error", ""
        links = self.links()
        if any(v != "connected" for v in links.values()) or self.sequence.calibration is None:
            return "Preoperational", ""
        return "Operational", "SingleExecution" if self.sequence.running else "Ready"

    def why_not_operational(self) -> str:
        if self._halted:
            return f"halted ({self._halted}): call Reset"
        if self._error:
            return f"in error ({self._error}): call Reset once the links are back"
        down = [f"{k} {v}" for k, v in self.links().items() if v != "connected"]
        if down:
            return "not ready: " + ", ".join(down)
        if self.sequence.calibration is None:
            return "no camera calibration loaded (intrinsics and hand-eye)"
        return ""

    def recipes(self) -> list[dict]:
        """The taught models as recipes (OPC 40100-1's recipe: what a job runs with)."""
        return [{"name": m.name, "min_inliers": int(m.thresholds.min_inliers),
                 "min_colour_score": float(m.thresholds.min_colour_score),
                 "ratio": float(m.thresholds.ratio), "grip_force_n": float(m.grip_force_n)}
                for m in self._models()]

    def _poll(self) -> None:
        recipes = self.recipes()
        if recipes != self._recipes:
            self._recipes = recipes
            self.recipes_changed.emit(recipes)
        links = self.links()
        if links != self._links:
            self._links = links
            self.links_changed.emit(dict(links))
        st = self.state()
        if st != self._state:
            self._state = st
            self.state_changed.emit(*st)
        now = time.monotonic()
        for entry in [e for e in self._identify if now - e[1] > IDENTIFY_TIMEOUT_S]:
            self._identify.remove(entry)
            self._refuse(entry[2], BAD_TIMEOUT, f"Identify({entry[0]!r}): no frame taken after "
                         f"the call was identified within {IDENTIFY_TIMEOUT_S:g} s "
                         f"(camera {links['camera']})")

    def _on_lost(self, name: str, why: str) -> None:
        """A link lost during a cycle is Error (until Reset); lost while idle, the cell is
        Preoperational until the link is back, without a Reset."""
        if self._shut:
            return
        # the sequence hears the loss first (it connected first) and has already ended
        # the cycle when this runs: a failure within the last second is that cycle
        interrupted = self.sequence.running or (
            self._failed_at is not None and time.monotonic() - self._failed_at < 1.0)
        if interrupted and not self._error:
            self._error = f"{name} link lost during a cycle: {why}"
            self.log.emit("error", f"cell: {self._error}")
        self._poll()

    # --- refusals -----------------------------------------------------------------------
    def _refuse(self, fut: Future, code: str, reason: str) -> None:
        self.counters["Refusals"] += 1
        self.counters_changed.emit(dict(self.counters))
        self.log.emit("warning", f"remote: refused ({code}): {reason}")
        if not fut.done():
            fut.set_exception(Refused(code, reason))

    def _model(self, name):
        if not isinstance(name, str):
            raise Refused(BAD_INVALID_ARGUMENT, f"model must be a string, got "
                          f"{type(name).__name__} {name!r}")
        name = name or self.selected_recipe
        models = {m.name: m for m in self._models()}
        if name not in models:
            raise Refused(BAD_INVALID_ARGUMENT, f"no model {name!r} in the library (models: "
                          f"{', '.join(sorted(models)) or 'none'})")
        return models[name]

    def _check_motion(self, what: str, *, gripper: bool) -> None:
        why = self._motion_allowed()
        if why:
            raise Refused(BAD_INVALID_STATE, f"{what}: {why}")
        if self.sequence.running:
            raise Refused(BAD_INVALID_STATE, f"{what}: a cycle is "
                          f"running (step '{self.sequence.step}')")
        if self.robot.state != "connected":
            raise Refused(BAD_INVALID_STATE, f"{what}: the robot is not connected "
                          f"({self.robot.state})")
        if gripper and self.gripper.state != "connected":
            raise Refused(BAD_INVALID_STATE, f"{what}: the gripper is not connected "
                          f"({self.gripper.state})")
        why = self.why_not_operational()
        if why:
            raise Refused(BAD_INVALID_STATE, f"{what}: {why}")

    def _guarded(self, fut: Future, fn: Callable[[], None]) -> None:
        try:
            fn()
        except Refused as exc:
            self._refuse(fut, exc.code, exc.reason)

    def _heard(self, who: str, text: str) -> None:
        self.command.emit(who, text)
        self.log.emit("info", f"remote ({who}): {text}")

    # --- commands (Qt thread; each answers through its Future) --------------------------
    def select_recipe(self, name, fut: Future, *, who: str = "") -> None:
        def go():
            self._heard(who, f"PrepareRecipe({name!r})")
            self.selected_recipe = self._model(name).name
            fut.set_result(self.selected_recipe)
        self._guarded(fut, go)

    def identify(self, name, fut: Future, *, who: str = "") -> None:
        """Identify ``name`` in the first frame taken after the call (nothing moves)."""
        def go():
            self._heard(who, f"Identify({name!r})")
            model = self._model(name)
            if model.name not in [m.name for m in self.vision.models()]:
                self.vision.set_models((*self.vision.models(), model))
            self._identify.append((model.name, time.monotonic(), fut))
        self._guarded(fut, go)

    def measure(self, name, fut: Future, *, who: str = "") -> None:
        """Two views and the 3-D position of ``name``, then back (the robot moves)."""
        def go():
            self._heard(who, f"Measure({name!r})")
            model = self._model(name)
            self._check_motion("Measure", gripper=False)
            self._cycle = ("measure", fut)
            self.sequence.measure(model)
        self._guarded(fut, go)

    def pick(self, name, place, fut: Future, *, who: str = "") -> None:
        """Pick ``name`` and place it at ``place`` (x, y, surface z) mm, base frame."""
        def go():
            self._heard(who, f"Pick({name!r}, {', '.join(repr(v) for v in place)})")
            model = self._model(name)
            try:
                xyz = tuple(float(v) for v in place)
            except (TypeError, ValueError):
                raise Refused(BAD_INVALID_ARGUMENT, f"place must be 3 numbers (x, y, z) mm, "
                              f"got {place!r}") from None
            if len(xyz) != 3 or not all(math.isfinite(v) for v in xyz):
                raise Refused(BAD_INVALID_ARGUMENT, f"place must be 3 finite numbers "
                              f"(x, y, z) mm, got {place!r}")
            self._check_motion("Pick", gripper=True)
            self._cycle = ("pick", fut)
            self.sequence.pick(model, place_mm=xyz)
        self._guarded(fut, go)

    def pick_all(self, name, fut: Future, *, who: str = "") -> None:
        def go():
            self._heard(who, f"PickAll({name!r})")
            self._model(name)
            raise Refused(BAD_NOT_IMPLEMENTED, "PickAll: picking every instance in one "
                          "command is not in this build (issue 13); call Pick once per object")
        self._guarded(fut, go)

    def stop(self, fut: Future | None = None, *, who: str = "",
             reason: str = "stopped by the line controller") -> None:
        """Stop at once (never refused): the running cycle, the robot; Halted until Reset."""
        self._heard(who, "Stop()")
        self.halt(f"Stop from {who or 'a client'}", reason=reason)
        if fut is not None and not fut.done():
            fut.set_result(None)

    def halt(self, why: str, *, reason: str = "stopped") -> None:
        """Stop motion and enter Halted (also the console's Stop)."""
        self._halted = why
        if self.sequence.running:
            self.sequence.stop(reason)
        else:
            if self.robot.state == "connected":
                self.robot.stop()
            if self.gripper.state == "connected":
                self.gripper.stop_fingers()
        self._poll()

    def reset(self, fut: Future, *, who: str = "") -> None:
        """Leave Halted or Error (refused while a cycle runs or with a link still down)."""
        def go():
            self._heard(who, "Reset()")
            if self.sequence.running:
                raise Refused(BAD_INVALID_STATE, f"Reset: a cycle is running (step "
                              f"'{self.sequence.step}'); Stop it first")
            if self._error and any(v != "connected" for k, v in self.links().items()
                                   if k != "camera"):
                raise Refused(BAD_INVALID_STATE, f"Reset: still {self._error}; links "
                              f"{self.links()}")
            self._halted = self._error = ""
            self._poll()
            fut.set_result(self.state()[0])
        self._guarded(fut, go)

    # --- results ------------------------------------------------------------------------
    def _publish(self, result: CellResult) -> None:
        self.last_result = result
        self.counters_changed.emit(dict(self.counters))
        self.result_ready.emit(result)

    def _on_vision(self, vr) -> None:
        if not self._identify:
            return
        ident = vr.identification
        for entry in list(self._identify):
            name, t_req, fut = entry
            if vr.frame.timestamp <= t_req or vr.model(name) is None:
                continue
            self._identify.remove(entry)
            det, n = _best(ident, name)
            if det is None:
                res = CellResult("identify", name, "not found")
            else:
                res = CellResult("identify", name, "found",
                                 centre_px=tuple(float(v) for v in det.centre),
                                 angle_deg=math.nan if det.angle_deg is None
                                 else float(det.angle_deg), inliers=int(det.inliers),
                                 colour_score=math.nan if det.colour_score is None
                                 else float(det.colour_score), candidates=n)
            self.counters["Identifications"] += 1
            self._publish(res)
            if not fut.done():
                fut.set_result(res)

    def _on_finished(self, res) -> None:
        self._failed_at = time.monotonic() if res.result == "failed" else None
        result = CellResult.from_pick(res)
        if res.kind == "pick":
            self.counters["Picks"] += 1
            self.counters["PicksSucceeded" if res.success else "PicksFailed"] += 1
        else:
            self.counters["Measurements"] += 1
        self._publish(result)
        cycle, self._cycle = self._cycle, None
        if cycle is not None and not cycle[1].done():
            cycle[1].set_result(result)
        self._poll()

    def shutdown(self, reason: str = "the cell is shutting down") -> None:
        """Stop motion, answer what waits with BadInvalidState, stop the timer."""
        if self._shut:
            return
        self._shut = True
        self._timer.stop()
        if self.sequence.running:
            self.sequence.stop(f"stopped: {reason}")
        for _name, _t, fut in self._identify:
            if not fut.done():
                fut.set_exception(Refused(BAD_INVALID_STATE, reason))
        self._identify.clear()
        if self._cycle is not None and not self._cycle[1].done():
            self._cycle[1].set_exception(Refused(BAD_INVALID_STATE, reason))
        self._cycle = None
