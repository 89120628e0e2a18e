"""The sequence under faults, against the real simulator process: a robot server that
dies mid-motion, garbage on the serial line, a grip on nothing, targets outside the
workspace, the operator's Stop."""

from __future__ import annotations

import time

import pytest

from app.headless_pick import wait_until
from services.geometry import Pose
from tests.pick.conftest import MODEL, fast_settings, make_cell


def _obj(truth, name=MODEL):
    return next((o for o in truth["objects"] if o["name"] == name), None)


def _start(cell, model, **kw):
    box: list = []
    cell.sequence.finished.connect(lambda r: box.append((time.monotonic(), r)))
    assert cell.sequence.pick(model, **kw)
    return box


def _wait_step(cell, name, *, moving=None, timeout_s=20.0):
    sim = cell.sim
    ok = wait_until(cell.app, lambda: cell.sequence.step == name and (
        moving is None or sim.truth()["moving"] == moving), timeout_s)
    assert ok, f"step {name!r} not reached (now {cell.sequence.step!r})"


def _movels(lines):
    return [ln for ln in lines if b" MOVEL " in ln]


def test_robot_server_killed_mid_motion_stops_the_pick_and_nothing_is_resent(cell, sim_cell,
                                                                              model):
    box = _start(cell, model)
    _wait_step(cell, "approach", moving=True)
    sim_cell.control("robot_server", up=False)
    t_down = time.monotonic()
    frozen = sim_cell.truth()["flange"]
    assert wait_until(cell.app, lambda: bool(box), 2.0)
    t_end, res = box[0]
    print(f"link loss reported {1000 * (t_end - t_down):.0f} ms after the server went down")
    assert res.result == "failed" and res.failed_step == "approach"
    assert "robot link lost" in res.error
    sent_at_failure = set(cell.robot.sent_lines)

    # the arm stays where the power loss left it, the link comes back by itself
    sim_cell.control("robot_server", up=True)
    assert wait_until(cell.app, lambda: cell.robot.state == "connected", 10.0)
    wait_until(cell.app, lambda: False, 1.0)
    new = [ln for ln in cell.robot.sent_lines if ln not in sent_at_failure]
    assert _movels(new) == [], f"a motion was sent after the loss: {new}"
    after = sim_cell.truth()
    assert not after["moving"]
    assert Pose(*after["flange"]).distance_to(Pose(*frozen)) < 0.01


def test_garbage_and_truncated_sentences_on_the_serial_line_are_logged_and_the_pick_goes_on(
        cell, sim_cell, model):
    problems: list[str] = []
    states: list[str] = []
    cell.gripper.protocol_error.connect(problems.append)
    cell.gripper.state_changed.connect(states.append)
    box = _start(cell, model)
    _wait_step(cell, "grip")
    junk = (b"\x00\xff\xfeline noise\r\n"          # noise outside any sentence
            b"$STA,7,12.0"                           # truncated: cut by the next '$'
            b"$ACK,9999,OPEN*00\r\n")                # bad checksum
    sim_cell.control("gripper_inject", hex=junk.hex(), to="host")
    assert wait_until(cell.app, lambda: bool(box), 30.0)
    res = box[0][1]
    assert res.success, res.error
    assert len(problems) >= 3, problems
    text = " | ".join(problems)
    assert "noise" in text and "truncated" in text and "checksum" in text
    assert states == [], f"the gripper link changed state: {states}"
    assert cell.gripper.state == "connected"


def test_a_grip_on_nothing_fails_nothing_held_opens_and_retreats(cell, sim_cell, model):
    box = _start(cell, model)
    _wait_step(cell, "descend")
    sim_cell.control("remove", name=MODEL)
    assert wait_until(cell.app, lambda: bool(box), 30.0)
    res = box[0][1]
    assert res.result == "failed" and res.failed_step == "grip"
    assert "nothing held" in res.error
    assert res.held is False
    truth = sim_cell.truth()
    assert truth["gripper"]["state"] == "OPEN" and not truth["gripper"]["held"]
    assert not truth["moving"]
    assert Pose(*truth["flange"]).distance_to(res.plan.approach) < 0.01


def test_a_place_outside_the_workspace_is_refused_before_the_robot_moves(cell, sim_cell, model):
    before = sim_cell.truth()["flange"]
    res = cell.run_cycle(model, place_mm=(2000.0, 0.0, 0.0))
    assert res.result == "failed" and res.failed_step == "identify 1"
    assert "target outside the workspace" in res.error and "x=2000.0" in res.error
    assert "limits x [150, 750]" in res.error
    assert _movels(cell.robot.sent_lines) == []
    after = sim_cell.truth()
    assert not after["moving"] and after["flange"] == before


def test_a_grasp_below_a_raised_workspace_floor_is_refused_after_the_views(qapp, sim_cell,
                                                                         calibration, model):
    # flange z >= 200 mm: the approach (~232 mm) fits, the descent (~144 mm) does not
    settings = fast_settings(**{"robot.workspace_min_mm": (150.0, -400.0, 200.0)})
    cell = make_cell(settings, sim_cell, calibration, model)
    try:
        res = cell.run_cycle(model)
        assert res.result == "failed" and res.failed_step == "locate", res.error
        assert "descend: target outside the workspace" in res.error
        moves = _movels(cell.robot.sent_lines)
        assert len(moves) == 1, moves  # only the move D between the views
        wait_until(cell.app, lambda: False, 0.3)
        t = sim_cell.truth()
        assert not t["moving"]
        assert Pose(*t["flange"]).distance_to(res.measurement.view2.pose) < 0.01
    finally:
        cell.close()


@pytest.mark.parametrize("on_stop", ["hold", "open"])
def test_stop_during_the_lift_stops_the_robot_and_the_gripper_follows_on_stop(
        qapp, sim_cell, calibration, model, on_stop):
    cell = make_cell(fast_settings(**{"pick.on_stop": on_stop, "robot.speed_mm_s": 300.0}),
                     sim_cell, calibration, model)
    try:
        box = _start(cell, model)
        _wait_step(cell, "lift", moving=True, timeout_s=30.0)
        cell.sequence.stop()
        assert box and box[0][1].result == "stopped" and box[0][1].failed_step == "lift"
        assert wait_until(cell.app, lambda: not sim_cell.truth()["moving"], 1.0)
        held_at = sim_cell.truth()["flange"]
        wait_until(cell.app, lambda: False, 1.2)
        t = sim_cell.truth()
        assert t["flange"] == held_at
        obj = _obj(t)
        if on_stop == "hold":
            assert obj["held"] and t["gripper"]["held"]
        else:
            assert not obj["held"] and t["gripper"]["state"] in ("OPENING", "OPEN")
    finally:
        cell.close()


def test_a_pick_without_the_gripper_fails_before_the_robot_moves(cell, sim_cell, model):
    cell.gripper.close()
    res = cell.run_cycle(model)
    assert res.failed_step == "identify 1" and "gripper link not connected" in res.error
    assert _movels(cell.robot.sent_lines) == []
