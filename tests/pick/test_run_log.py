"""The SQLite run log: round trip, typed errors for bad records and bad files."""

from __future__ import annotations

import sqlite3

import pytest

from services.pick.results import PickResult, StepRecord
from services.run_log import COLUMNS, RunLog, RunLogError


def _row(**kw):
    res = PickResult("pick", "yellow_clip", "failed", "2026-01-01T00:00:00.000+00:00", 4.25,
                     "grip", "grip: nothing held", grip_force_n=8.0, held_force_n=0.0,
                     held=False, force_samples=((0.05, 0.0), (0.1, 0.0)),
                     place_mm=(450.0, 250.0, 0.0),
                     steps=(StepRecord("identify 1", 0.0, 0.3, "done", "ok"),
                            StepRecord("grip", 3.0, 1.2, "failed", "grip: nothing held")))
    row = res.to_row()
    row.update(kw)
    return row


def test_cycles_round_trip_newest_first(tmp_path):
    log = RunLog(tmp_path / "sub" / "runs.sqlite")
    assert log.count() == 0 and log.recent() == []
    a = log.append(_row())
    b = log.append(_row(result="success", failed_step=None, error=""))
    assert b > a and log.count() == 2
    rows = log.recent()
    assert [r["id"] for r in rows] == [b, a]
    old = rows[1]
    assert old["result"] == "failed" and old["error"] == "grip: nothing held"
    assert old["grip_force_n"] == 8.0 and old["place_y_mm"] == 250.0
    assert old["base_x_mm"] is None  # no measurement in this cycle
    assert old["details"]["steps"][1]["name"] == "grip"
    assert old["details"]["force_samples"] == [[0.05, 0.0], [0.1, 0.0]]
    assert set(COLUMNS[i][0] for i in range(len(COLUMNS))) <= set(old)


def test_the_file_holds_the_documented_schema(tmp_path):
    path = tmp_path / "runs.sqlite"
    RunLog(path).append(_row())
    con = sqlite3.connect(path)
    cols = [r[1] for r in con.execute("PRAGMA table_info(cycles)")]
    version = con.execute("PRAGMA user_version").fetchone()[0]
    con.close()
    assert cols == ["id", *[n for n, _ in COLUMNS]]
    assert version == 2


def test_the_next_free_slot_is_remembered_across_runs_and_reset(tmp_path):
    path = tmp_path / "runs.sqlite"
    grid, row = "grid of 2 x 2 from (450, 250, 0) mm", "row of 3"
    assert RunLog(path).next_slot(grid) == 0
    for slot in (0, 1):
        RunLog(path).append(_row(slot=slot, place_pattern=grid))
    RunLog(path).append(_row(result="failed", failed_step="grip", error="grip: nothing held",
                             place_pattern=grid))  # not put down: no slot
    RunLog(path).append(_row(slot=0, place_pattern=row))
    again = RunLog(path)  # another run, the same file
    assert again.next_slot(grid) == 2 and again.next_slot(row) == 1
    again.reset_slots(grid)
    assert again.next_slot(grid) == 0 and again.next_slot(row) == 1
    again.append(_row(slot=0, place_pattern=grid))
    assert RunLog(path).next_slot(grid) == 1
    rows = RunLog(path).recent()
    assert [r["slot"] for r in rows] == [0, 0, None, 1, 0]


def test_a_version_1_file_gains_the_slot_columns(tmp_path):
    path = tmp_path / "runs.sqlite"
    con = sqlite3.connect(path)
    v1 = [(n, t) for n, t in COLUMNS if n not in ("slot", "place_pattern")]
    con.execute("CREATE TABLE cycles (id INTEGER PRIMARY KEY AUTOINCREMENT, "
                + ", ".join(f"{n} {t}" for n, t in v1) + ")")
    con.execute("INSERT INTO cycles (started_at, kind, model, result, error, details) "
                "VALUES ('2026-01-01T00:00:00', 'pick', 'clip', 'success', '', '{}')")
    con.execute("PRAGMA user_version = 1")
    con.commit()
    con.close()
    log = RunLog(path)
    assert log.next_slot("grid") == 0
    log.append(_row(slot=3, place_pattern="grid"))
    assert log.next_slot("grid") == 4 and log.count() == 2
    assert log.recent()[1]["slot"] is None


@pytest.mark.parametrize("change, match", [
    ({"colour": 1}, "unknown run log columns"),
    ({"result": "maybe"}, "result must be one of"),
    ({"kind": "dance"}, "kind must be one of"),
    ({"cycle_time_s": "fast"}, "takes a number"),
    ({"model": 5}, "takes text"),
    ({"model": None}, "'model' is required"),
    ({"details": "{not json"}, "details must be JSON"),
])
def test_a_bad_record_gets_a_typed_error_naming_it(tmp_path, change, match):
    log = RunLog(tmp_path / "runs.sqlite")
    with pytest.raises(RunLogError, match=match):
        log.append(_row(**change))
    assert log.count() == 0


def test_nan_is_stored_as_null(tmp_path):
    log = RunLog(tmp_path / "runs.sqlite")
    log.append(_row(cycle_time_s=float("nan")))
    assert log.recent(1)[0]["cycle_time_s"] is None


def test_a_file_that_is_not_a_run_log_is_reported(tmp_path):
    junk = tmp_path / "runs.sqlite"
    junk.write_bytes(b"not a database at all " * 50)
    with pytest.raises(RunLogError, match="not a usable run log"):
        RunLog(junk).append(_row())
    other = tmp_path / "other.sqlite"
    con = sqlite3.connect(other)
    con.execute("PRAGMA user_version = 7")
    con.close()
    with pytest.raises(RunLogError, match="schema version 7"):
        RunLog(other).recent()
    with pytest.raises(RunLogError, match="positive integer"):
        RunLog(tmp_path / "x.sqlite").recent(0)
