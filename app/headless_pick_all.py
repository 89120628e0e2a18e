"""``gripsight pick MODEL --sim --all``: pick every instance on one simulated scene.

The wiring of :class:`services.pick.pick_all.PickAll` on a :class:`HeadlessCell`, and
the report beside the simulator's truth (for the report only, as for ``--cycles``):
which object each cycle moved, where it ended against its slot, and whether anything
else on the table moved.
"""

from __future__ import annotations

import math

from app.headless_pick import cycle_report, follow_progress, home_for_setup, wait_until

__all__ = ["run_pick_all", "summarise_all"]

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
