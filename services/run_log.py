"""The run log: one row per pick or measurement cycle, in SQLite (Qt-free, stdlib only).

The file is ``services.paths.run_log_path()`` (``<data>/runs.sqlite``) unless a path
is given. Schema (``PRAGMA user_version = 2``), table ``cycles``:

==================  =======  ===========================================================
column              type     meaning
==================  =======  ===========================================================
id                  INTEGER  primary key, increasing
started_at          TEXT     ISO 8601 UTC wall time of the start
kind                TEXT     ``pick`` or ``measure``
model               TEXT     the model picked
result              TEXT     ``success``, ``failed`` or ``stopped``
failed_step         TEXT     the step that failed or was stopped (NULL on success)
error               TEXT     why it failed ('' on success)
cycle_time_s        REAL     start to end, s
camera_{x,y,z}_mm   REAL     object centre in camera 1's frame (triangulation), mm
base_{x,y,z}_mm     REAL     the same in the robot base frame, mm
sigma_{x,y,z}_mm    REAL     1-sigma of the base-frame position, mm
binocular_{x,y,z}_mm REAL    the paper's eqs. (2)-(4), camera 1's frame, mm
disparity_px        REAL     parallax between the views, px
grip_force_n        REAL     grip force commanded, N
held_force_n        REAL     force the gripper reported when the grip was checked, N
place_{x,y,z}_mm    REAL     place position, mm
calibration         TEXT     which intrinsics and hand-eye files were used
slot                INTEGER  the place pattern's slot the object was put in (NULL: not
                             put down, e.g. a failed cycle)
place_pattern       TEXT     the pattern that slot belongs to (``PlacePattern.key``)
details             TEXT     JSON: steps (name, start, duration, outcome, detail), both
                             views (poses, detections), the plan's targets and the
                             force samples of the grip
==================  =======  ===========================================================

Only what the console computed or commanded is recorded; nothing from a simulator's
ground truth. Positions not reached (a cycle that failed early) are NULL.

Table ``slot_resets`` (``id``, ``at`` ISO time, ``place_pattern``, ``after_cycle``):
the operator emptied the pattern's slots once cycle ``after_cycle`` had been logged.
:meth:`RunLog.next_slot` is one past the highest slot used since the last reset. A
version-1 file gains the two columns and the table when first opened.

Every call opens its own connection, so the log may be used from any thread.
"""

from __future__ import annotations

import json
import math
import sqlite3
from collections.abc import Mapping
from pathlib import Path

__all__ = ["RunLog", "RunLogError", "COLUMNS", "SCHEMA_VERSION"]

SCHEMA_VERSION = 2
COLUMNS: tuple[tuple[str, str], ...] = (
    ("started_at", "TEXT NOT NULL"), ("kind", "TEXT NOT NULL"), ("model", "TEXT NOT NULL"),
    ("result", "TEXT NOT NULL"), ("failed_step", "TEXT"), ("error", "TEXT NOT NULL"),
    ("cycle_time_s", "REAL"),
    ("camera_x_mm", "REAL"), ("camera_y_mm", "REAL"), ("camera_z_mm", "REAL"),
    ("base_x_mm", "REAL"), ("base_y_mm", "REAL"), ("base_z_mm", "REAL"),
    ("sigma_x_mm", "REAL"), ("sigma_y_mm", "REAL"), ("sigma_z_mm", "REAL"),
    ("binocular_x_mm", "REAL"), ("binocular_y_mm", "REAL"), ("binocular_z_mm", "REAL"),
    ("disparity_px", "REAL"), ("grip_force_n", "REAL"), ("held_force_n", "REAL"),
    ("place_x_mm", "REAL"), ("place_y_mm", "REAL"), ("place_z_mm", "REAL"),
    ("calibration", "TEXT"), ("details", "TEXT NOT NULL"),
    ("slot", "INTEGER"), ("place_pattern", "TEXT"),
)
_V2_COLUMNS = (("slot", "INTEGER"), ("place_pattern", "TEXT"))
_RESETS = ("CREATE TABLE IF NOT EXISTS slot_resets (id INTEGER PRIMARY KEY AUTOINCREMENT, "
           "at TEXT NOT NULL, place_pattern TEXT NOT NULL, after_cycle INTEGER NOT NULL)")
_NAMES = tuple(n for n, _ in COLUMNS)
_TEXT = {n for n, t in COLUMNS if t.startswith("TEXT")}
_REQUIRED = {n for n, t in COLUMNS if "NOT NULL" in t}
_RESULTS = ("success", "failed", "stopped")
_KINDS = ("pick", "measure")


class RunLogError(ValueError):
    """A record that does not fit the schema, or a file that is not a run log."""


def _check(row: Mapping) -> dict:
    if not isinstance(row, Mapping):
        raise RunLogError(f"a run log record is a mapping of columns, got {type(row).__name__}")
    unknown = sorted(set(row) - set(_NAMES))
    if unknown:
        raise RunLogError(f"unknown run log columns {unknown}; the columns are {list(_NAMES)}")
    out = {}
    for name in _NAMES:
        v = row.get(name, "" if name in ("error",) else None)
        if name == "details" and v is None:
            v = "{}"
        if v is None:
            if name in _REQUIRED:
                raise RunLogError(f"run log column {name!r} is required")
        elif name == "slot":
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise RunLogError(f"run log column 'slot' takes a slot number >= 0, got {v!r:.60}")
        elif name in _TEXT:
            if not isinstance(v, str):
                raise RunLogError(f"run log column {name!r} takes text, got {v!r:.60}")
        else:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise RunLogError(f"run log column {name!r} takes a number, got {v!r:.60}")
            v = float(v)
            if not math.isfinite(v):
                v = None  # SQLite has no NaN; a missing figure is NULL
        out[name] = v
    if out["result"] not in _RESULTS:
        raise RunLogError(f"result must be one of {_RESULTS}, got {out['result']!r}")
    if out["kind"] not in _KINDS:
        raise RunLogError(f"kind must be one of {_KINDS}, got {out['kind']!r}")
    try:
        json.loads(out["details"])
    except (TypeError, ValueError) as exc:
        raise RunLogError(f"details must be JSON text: {exc}") from None
    return out


class RunLog:
    """The cycles table in one SQLite file.

    Parameters
    ----------
    path : path, optional
        Defaults to :func:`services.paths.run_log_path`. Created (with its folder) on
        first use.
    """

    def __init__(self, path: str | Path | None = None) -> None:
        if path is None:
            from services.paths import run_log_path

            path = run_log_path()
        self.path = Path(path)

    def _connect(self) -> sqlite3.Connection:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            con = sqlite3.connect(self.path, timeout=5.0)
            con.row_factory = sqlite3.Row
            version = con.execute("PRAGMA user_version").fetchone()[0]
            if version == 0:
                cols = ", ".join(f"{n} {t}" for n, t in COLUMNS)
                con.execute(f"CREATE TABLE IF NOT EXISTS cycles "
                            f"(id INTEGER PRIMARY KEY AUTOINCREMENT, {cols})")
                con.execute(_RESETS)
                con.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
                con.commit()
            elif version == 1:  # the place pattern's slots came with version 2
                for n, t in _V2_COLUMNS:
                    con.execute(f"ALTER TABLE cycles ADD COLUMN {n} {t}")
                con.execute(_RESETS)
                con.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
                con.commit()
            elif version != SCHEMA_VERSION:
                con.close()
                raise RunLogError(f"{self.path}: run log schema version {version}, this "
                                  f"console writes version {SCHEMA_VERSION}")
        except sqlite3.DatabaseError as exc:
            raise RunLogError(f"{self.path} is not a usable run log (SQLite: {exc})") from None
        return con

    def append(self, row: Mapping) -> int:
        """Add one cycle (a mapping of :data:`COLUMNS`, e.g. ``PickResult.to_row()``).

        Returns
        -------
        int
            The new row's id.

        Raises
        ------
        RunLogError
            Unknown or mistyped columns, or a file that is not a run log.
        """
        rec = _check(row)
        con = self._connect()
        try:
            with con:
                cur = con.execute(
                    f"INSERT INTO cycles ({', '.join(_NAMES)}) VALUES "
                    f"({', '.join('?' for _ in _NAMES)})", [rec[n] for n in _NAMES])
            return int(cur.lastrowid)
        except sqlite3.DatabaseError as exc:
            raise RunLogError(f"{self.path}: could not write the cycle (SQLite: {exc})") from None
        finally:
            con.close()

    def recent(self, limit: int = 200) -> list[dict]:
        """The last ``limit`` cycles, newest first, as dicts (``details`` parsed)."""
        if not isinstance(limit, int) or isinstance(limit, bool) or limit < 1:
            raise RunLogError(f"limit must be a positive integer, got {limit!r}")
        if not self.path.exists():
            return []
        con = self._connect()
        try:
            rows = con.execute("SELECT * FROM cycles ORDER BY id DESC LIMIT ?",
                               (limit,)).fetchall()
        except sqlite3.DatabaseError as exc:
            raise RunLogError(f"{self.path}: could not read (SQLite: {exc})") from None
        finally:
            con.close()
        out = []
        for r in rows:
            d = dict(r)
            try:
                d["details"] = json.loads(d["details"] or "{}")
            except ValueError:
                d["details"] = {}
            out.append(d)
        return out

    def next_slot(self, place_pattern: str) -> int:
        """One past the highest slot of ``place_pattern`` used since its last reset (0
        when none)."""
        if not self.path.exists():
            return 0
        con = self._connect()
        try:
            after = con.execute("SELECT MAX(after_cycle) FROM slot_resets WHERE place_pattern = ?",
                                (place_pattern,)).fetchone()[0] or 0
            top = con.execute("SELECT MAX(slot) FROM cycles WHERE place_pattern = ? AND id > ? "
                              "AND slot IS NOT NULL", (place_pattern, after)).fetchone()[0]
        except sqlite3.DatabaseError as exc:
            raise RunLogError(f"{self.path}: could not read (SQLite: {exc})") from None
        finally:
            con.close()
        return 0 if top is None else int(top) + 1

    def reset_slots(self, place_pattern: str) -> None:
        """The operator emptied the pattern: the next slot is 0 again."""
        import datetime as _dt

        if not isinstance(place_pattern, str) or not place_pattern:
            raise RunLogError(f"place_pattern must be a non-empty string, got {place_pattern!r}")
        con = self._connect()
        try:
            with con:
                last = con.execute("SELECT MAX(id) FROM cycles").fetchone()[0] or 0
                con.execute("INSERT INTO slot_resets (at, place_pattern, after_cycle) "
                            "VALUES (?, ?, ?)",
                            (_dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
                             place_pattern, int(last)))
        except sqlite3.DatabaseError as exc:
            raise RunLogError(f"{self.path}: could not reset the slots (SQLite: {exc})") from None
        finally:
            con.close()

    def count(self) -> int:
        if not self.path.exists():
            return 0
        con = self._connect()
        try:
            return int(con.execute("SELECT COUNT(*) FROM cycles").fetchone()[0])
        finally:
            con.close()
