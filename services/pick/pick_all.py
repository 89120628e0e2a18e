"""Pick all: every accepted instance of a model, nearest first, into a place pattern.

    start(model) --> [slot = next free] --> PickSequence.pick(nearest, slot) --> finished
        success --> next cycle (view 1 again: objects move when a neighbour is taken)
        view 1 shows none --> done ("none left")
        failure, stop, or the pattern full --> done (with that reason)

Each cycle identifies afresh from the home pose, so an object nudged by its neighbour's
pick is found where it now lies. The first free slot comes from the run log
(:meth:`services.run_log.RunLog.next_slot`), so a run continues where the last one left
the pattern; within a run the slots are counted here, one per object let go.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from PySide6 import QtCore

from services.pick.place_pattern import PatternFull, PlacePattern

__all__ = ["PickAll", "PickAllOutcome", "NONE_LEFT", "FAILED", "FULL", "STOPPED"]

NONE_LEFT, FAILED, FULL, STOPPED = "none left", "failed", "pattern full", "stopped"


@dataclass(frozen=True)
class PickAllOutcome:
    """How a pick-all run ended.

    Attributes
    ----------
    model : str
    end : {"none left", "failed", "pattern full", "stopped"}
    message : str
        For the operator.
    results : tuple of PickResult
        Every cycle, in order (the last one found none when ``end`` is "none left").
    picked : int
        Objects put down.
    """

    model: str
    end: str
    message: str
    results: tuple = field(default=(), repr=False)
    picked: int = 0

    @property
    def success(self) -> bool:
        return self.end == NONE_LEFT


class PickAll(QtCore.QObject):
    """Runs :class:`~services.pick.sequence.PickSequence` cycles until none is left.

    Parameters
    ----------
    sequence : PickSequence
    pattern : PlacePattern, keyword-only
    run_log : RunLog or None, keyword-only
        Where the next free slot is read at the start (None: slot 0).
    max_cycles : int, keyword-only
        A bound on the cycles of one run (a guard against an object that keeps being
        seen but never taken).
    vision : object with ``identified`` Signal(VisionResult), optional, keyword-only
        When the pattern fills up, one look from the home pose tells whether anything is
        left ("none left") or not ("pattern full"); without it a full pattern ends the
        run as "pattern full".

    Signals
    -------
    cycle_started(int, int, str)
        Cycle number (from 1), slot, the slot's name.
    cycle_finished(object)
        The cycle's PickResult.
    finished(object)
        :class:`PickAllOutcome`, once per run.
    """

    cycle_started = QtCore.Signal(int, int, str)
    cycle_finished = QtCore.Signal(object)
    finished = QtCore.Signal(object)

    def __init__(self, sequence, *, pattern: PlacePattern, run_log=None, max_cycles: int = 100,
                 vision=None, parent: QtCore.QObject | None = None) -> None:
        super().__init__(parent)
        self.sequence = sequence
        self.pattern = pattern
        self.run_log = run_log
        self.max_cycles = int(max_cycles)
        self._running = False
        self._stopping = False
        self._model = None
        self._results: list = []
        self._slot = 0
        self._picked = 0
        self._look_after: float | None = None
        self._look_timer = QtCore.QTimer(self)
        self._look_timer.setSingleShot(True)
        self._look_timer.timeout.connect(self._look_timed_out)
        self.vision = vision
        if vision is not None:
            vision.identified.connect(self._on_vision)
        sequence.finished.connect(self._on_cycle)

    @property
    def running(self) -> bool:
        return self._running

    @property
    def slot(self) -> int:
        """The slot the current (or next) object goes to."""
        return self._slot

    def start(self, model) -> bool:
        """Start picking every instance of ``model``; False if a run or a cycle is on."""
        if self._running or self.sequence.running:
            return False
        self._running, self._stopping = True, False
        self._model, self._results, self._picked = model, [], 0
        self._slot = self.run_log.next_slot(self.pattern.key) if self.run_log is not None else 0
        self._next()
        return True

    def stop(self, reason: str = "stopped by the operator") -> None:
        """Stop the running cycle (the sequence's Stop) and end the run."""
        if not self._running:
            return
        self._stopping = True
        if self.sequence.running:
            self.sequence.stop(reason)
        else:
            self._end(STOPPED, f"pick all {reason}")

    def _next(self) -> None:
        name = getattr(self._model, "name", self._model)
        n = self.pattern.n_slots
        if n is not None and self._slot >= n and self.vision is not None and self._results \
                and self._look_after is None:
            # the last slot is taken: is anything left to pick?
            self._look_after = time.monotonic() + self.sequence.settle_s
            self._look_timer.start(round(self.sequence.settings.pick.step_timeout_s * 1000))
            return
        if n is not None and self._slot >= n:
            self._end(FULL, str(PatternFull(
                f"the place pattern is full ({self.pattern.describe()}: {n} of {n} slots "
                f"used); {self._picked} {name!r} put down in this run; reset the slots to "
                "go on")))
            return
        if len(self._results) >= self.max_cycles:
            self._end(FAILED, f"pick all stopped after {self.max_cycles} cycles")
            return
        place = self.pattern.position(self._slot if n is not None else 0)
        self.cycle_started.emit(len(self._results) + 1, self._slot,
                                self.pattern.slot_name(self._slot if n is not None else 0))
        if not self.sequence.pick(self._model, place_mm=place, nearest=True,
                                  slot=self._slot if n is not None else 0,
                                  place_pattern=self.pattern.key):
            self._end(FAILED, "the pick sequence is busy")

    @QtCore.Slot(object)
    def _on_cycle(self, result) -> None:
        if not self._running or result.kind != "pick":
            return
        self._results.append(result)
        self.cycle_finished.emit(result)
        name = getattr(self._model, "name", self._model)
        if result.slot is not None:
            self._picked += 1
            if self.pattern.n_slots is not None:
                self._slot += 1
        if self._stopping or result.result == "stopped":
            self._end(STOPPED, f"pick all stopped: {result.error}")
        elif result.success:
            QtCore.QTimer.singleShot(0, self, self._next)  # after the others saw this result
        elif result.nothing_found and result.failed_step == "identify 1":
            self._end(NONE_LEFT, f"no {name!r} left: {self._picked} picked")
        else:
            self._end(FAILED, f"pick all ended after {self._picked} picked: {result.error}")

    @QtCore.Slot(object)
    def _on_vision(self, result) -> None:
        if not self._running or self._look_after is None:
            return
        if getattr(result.frame, "exposed", -1e300) <= self._look_after:
            return
        name = getattr(self._model, "name", self._model)
        seen = [d for d in result.identification.for_model(name) if d.accepted]
        self._look_timer.stop()
        if not seen:
            self._end(NONE_LEFT, f"no {name!r} left: {self._picked} picked; the place "
                      f"pattern is now full ({self.pattern.describe()})")
        else:
            self._end(FULL, str(PatternFull(
                f"the place pattern is full ({self.pattern.describe()}) and {len(seen)} "
                f"{name!r} are left; {self._picked} put down in this run; reset the slots "
                "to go on")))

    @QtCore.Slot()
    def _look_timed_out(self) -> None:
        if self._running and self._look_after is not None:
            self._end(FULL, f"the place pattern is full ({self.pattern.describe()}); no "
                      "identification came to tell whether anything is left")

    def _end(self, end: str, message: str) -> None:
        self._look_timer.stop()
        self._look_after = None
        self._running = False
        out = PickAllOutcome(str(getattr(self._model, "name", self._model)), end, message,
                             tuple(self._results), self._picked)
        self.finished.emit(out)
