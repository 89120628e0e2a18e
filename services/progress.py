"""Progress of long work on a terminal: item k of N, successes so far, the current step,
time left. Qt-free, stdlib only.

The line is redrawn in place (carriage return) and only when the stream is a terminal,
so a log file or a pipe (``--json`` on stdout) never receives it. It is written to
standard error by default, which keeps standard output for results.

    progress = Progress(200, what="cycle")
    progress.start_item()          # cycle 1 of 200
    progress.step("identify 1")
    progress.finish_item(ok=True)
    progress.close()
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO

__all__ = ["Progress", "format_duration"]


def format_duration(seconds: float) -> str:
    """``"42 s"``, ``"3 min 05 s"``, ``"1 h 02 min"``."""
    s = max(0, int(round(seconds)))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {(s % 3600) // 60:02d} min"


class Progress:
    """A one-line progress display.

    Parameters
    ----------
    total : int or None
        Items to do (None: unknown, e.g. pick all).
    what : str
        The item's name ("cycle", "view", "scene").
    stream : text stream, optional
        Default ``sys.stderr``.
    enabled : bool, optional
        Default: whether ``stream`` is a terminal.
    clock : callable
        Seconds, monotonic (for tests).
    min_interval_s : float
        Redraws closer together than this are skipped (the final one never is).
    """

    def __init__(self, total: int | None, *, what: str = "cycle", stream: TextIO | None = None,
                 enabled: bool | None = None, clock: Callable[[], float] = time.monotonic,
                 min_interval_s: float = 0.1) -> None:
        if total is not None and (isinstance(total, bool) or not isinstance(total, int)
                                  or total < 0):
            raise ValueError(f"total must be a non-negative integer or None, got {total!r}")
        self.total = total
        self.what = what
        self.stream = stream if stream is not None else sys.stderr
        if enabled is None:
            isatty = getattr(self.stream, "isatty", None)
            enabled = bool(isatty and isatty())
        self.enabled = enabled
        self.min_interval_s = float(min_interval_s)
        self._clock = clock
        self._t0 = clock()
        self._item_t0 = self._t0
        self.done = 0
        self.succeeded = 0
        self.current = 0
        self._step = ""
        self._durations: list[float] = []
        self._last_draw = -1e9
        self._width = 0

    # --- what the work reports ---------------------------------------------------------
    def start_item(self) -> None:
        self.current = self.done + 1
        self._item_t0 = self._clock()
        self._step = ""
        self._draw(force=True)

    def step(self, name: str) -> None:
        self._step = str(name)
        self._draw(force=True)  # a step is news; only ``tick`` redraws are throttled

    def tick(self) -> None:
        """Redraw (elapsed time, time left), at most every ``min_interval_s``."""
        self._draw()

    def finish_item(self, *, ok: bool) -> None:
        now = self._clock()
        self._durations.append(now - self._item_t0)
        self.done += 1
        self.succeeded += bool(ok)
        self._step = "done" if ok else "failed"
        self._draw(force=True)

    def clear(self) -> None:
        """Blank the line (before other output to the same terminal); the next update
        draws it again."""
        if self.enabled and self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self.stream.flush()
            self._width = 0

    def close(self) -> None:
        """End the line (a newline), so that what follows starts on its own."""
        if self.enabled and self._width:
            self.stream.write("\n")
            self.stream.flush()
        self._width = 0

    # --- the line ----------------------------------------------------------------------
    def time_left_s(self) -> float | None:
        """From the mean item time so far; None while unknown."""
        if self.total is None or not self._durations:
            return None
        mean = sum(self._durations) / len(self._durations)
        running = 0.0
        if self.current > self.done:
            running = min(self._clock() - self._item_t0, mean)
        return max(0.0, (self.total - self.done) * mean - running)

    def line(self) -> str:
        n = self.current or self.done
        of = f" of {self.total}" if self.total is not None else ""
        parts = [f"{self.what} {n}{of}", f"{self.succeeded} ok" +
                 (f", {self.done - self.succeeded} failed" if self.done > self.succeeded else "")]
        if self._step:
            parts.append(self._step)
        parts.append(f"{format_duration(self._clock() - self._t0)} elapsed")
        left = self.time_left_s()
        if left is not None:
            parts.append(f"about {format_duration(left)} left")
        return " | ".join(parts)

    def _draw(self, *, force: bool = False) -> None:
        if not self.enabled:
            return
        now = self._clock()
        if not force and now - self._last_draw < self.min_interval_s:
            return
        self._last_draw = now
        text = self.line()
        pad = max(0, self._width - len(text))
        self.stream.write("\r" + text + " " * pad)
        self.stream.flush()
        self._width = len(text)
