"""Where picked objects are put down: a single point, a row, or a grid of slots, Qt-free.

A pattern starts at ``pick.place_position_mm`` (x, y and the z of the surface, base
frame). Slot ``i`` of a row is ``origin + i * place_pitch_mm``; slot ``i`` of a grid of
``rows x cols`` is in row ``i // cols`` and column ``i % cols``:
``origin + (i % cols) * place_pitch_mm + (i // cols) * place_row_pitch_mm``. Slots are
filled in order. The next free one is the run log's business
(:meth:`services.run_log.RunLog.next_slot`), so that it is remembered across runs; a
pattern is known there by :attr:`PlacePattern.key`, so a changed pattern starts afresh.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["PlacePattern", "PatternFull", "PATTERN_KINDS"]

PATTERN_KINDS = ("single", "row", "grid")


class PatternFull(ValueError):
    """Every slot of the pattern holds an object: reset the slots to start again."""


def _vec(v, n: int, what: str) -> tuple[float, ...]:
    try:
        t = tuple(float(x) for x in v)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be {n} numbers, got {v!r}") from None
    if len(t) != n or not all(math.isfinite(x) for x in t):
        raise ValueError(f"{what} must be {n} finite numbers, got {v!r}")
    return t


@dataclass(frozen=True)
class PlacePattern:
    """Slots in the base frame.

    Attributes
    ----------
    kind : {"single", "row", "grid"}
    origin_mm : (x, y, z)
        Slot 0 (z: the surface the object is put on).
    rows, cols : int
        A row has ``cols`` slots; a grid ``rows`` rows of them; "single" has one slot
        that is used again and again.
    pitch_mm, row_pitch_mm : (dx, dy)
        Slot to slot along a row; row to row.
    """

    kind: str
    origin_mm: tuple[float, float, float]
    rows: int = 1
    cols: int = 1
    pitch_mm: tuple[float, float] = (0.0, 0.0)
    row_pitch_mm: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if self.kind not in PATTERN_KINDS:
            raise ValueError(f"place pattern must be one of {PATTERN_KINDS}, got {self.kind!r}")
        object.__setattr__(self, "origin_mm", _vec(self.origin_mm, 3, "place position"))
        object.__setattr__(self, "pitch_mm", _vec(self.pitch_mm, 2, "place pitch"))
        object.__setattr__(self, "row_pitch_mm", _vec(self.row_pitch_mm, 2, "row pitch"))
        for name in ("rows", "cols"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"place pattern {name} must be a positive integer, got {v!r}")

    @classmethod
    def from_settings(cls, pick, *, origin_mm=None) -> PlacePattern:
        """From ``settings.pick``; ``origin_mm`` overrides the place position."""
        origin = pick.place_position_mm if origin_mm is None else origin_mm
        kind = pick.place_pattern
        return cls(kind, tuple(origin), rows=pick.place_rows if kind == "grid" else 1,
                   cols=1 if kind == "single" else pick.place_cols,
                   pitch_mm=tuple(pick.place_pitch_mm), row_pitch_mm=tuple(pick.place_row_pitch_mm))

    @property
    def n_slots(self) -> int | None:
        """How many slots; None for "single" (its one slot never fills)."""
        return None if self.kind == "single" else self.rows * self.cols

    def position(self, slot: int) -> tuple[float, float, float]:
        """The place position (x, y, surface z) of ``slot``."""
        n = self.n_slots
        if isinstance(slot, bool) or not isinstance(slot, int) or slot < 0 or (
                n is not None and slot >= n) or (n is None and slot != 0):
            raise ValueError(f"slot must be 0..{(n or 1) - 1} of the {self.describe()}, "
                             f"got {slot!r}")
        r, c = divmod(slot, self.cols)
        x, y, z = self.origin_mm
        return (x + c * self.pitch_mm[0] + r * self.row_pitch_mm[0],
                y + c * self.pitch_mm[1] + r * self.row_pitch_mm[1], z)

    def positions(self) -> list[tuple[float, float, float]]:
        return [self.position(i) for i in range(self.n_slots or 1)]

    def describe(self) -> str:
        o = ", ".join(f"{v:g}" for v in self.origin_mm)
        if self.kind == "single":
            return f"single place at ({o}) mm"
        p = ", ".join(f"{v:g}" for v in self.pitch_mm)
        if self.kind == "row":
            return f"row of {self.cols} from ({o}) mm, pitch ({p}) mm"
        rp = ", ".join(f"{v:g}" for v in self.row_pitch_mm)
        return (f"grid of {self.rows} x {self.cols} from ({o}) mm, pitch ({p}) mm, "
                f"row pitch ({rp}) mm")

    @property
    def key(self) -> str:
        """The pattern's name in the run log (its full description)."""
        return self.describe()

    def slot_name(self, slot: int) -> str:
        if self.kind == "single":
            return "the place position"
        if self.kind == "row":
            return f"slot {slot + 1} of {self.cols}"
        r, c = divmod(slot, self.cols)
        return f"slot {slot + 1} of {self.n_slots} (row {r + 1}, column {c + 1})"
