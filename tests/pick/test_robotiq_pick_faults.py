"""The pick sequence on the simulated Robotiq 2F-85 under its faults: the port closed
mid-grip, an overcurrent during the close, a close on nothing (CRC-corrupted replies:
tests/gripper/test_robotiq_link.py)."""

from __future__ import annotations

import dataclasses

import pytest

from app.headless_pick import wait_until
from tests.pick.conftest import fast_settings, make_cell

SIM_SEED = 7  # the scene of the sentence-gripper pick tests (tests/conftest.py sim_cell)


@pytest.fixture
def cell(qapp, robotiq_sim, calibration, model):
    robotiq_sim.control("gripper_fault", fault=0)
    robotiq_sim.control("home")
    robotiq_sim.control("scene", seed=SIM_SEED)
    # the session's model grips with 8 N, below the 2F-85's least force (20 N)
    picked = dataclasses.replace(model, grip_force_n=30.0)
    c = make_cell(fast_settings(**{"gripper.kind": "robotiq-2f"}), robotiq_sim, calibration,
                  picked)
    c.picked = picked
    try:
        yield c
    finally:
        c.close()


def _pick_until(cell, step):
    """Start a pick and run it to ``step``. A pick that ends earlier in an identify step
    (vision on a heavily loaded machine, not what these tests are about) is started
    once more, saying so."""
    for attempt in (1, 2):
        box: list = []
        cell.sequence.finished.connect(box.append)
        assert cell.sequence.pick(cell.picked)
        assert wait_until(cell.app, lambda b=box: cell.sequence.step == step or b, 60.0)
        if not box:
            return box
        cell.sequence.finished.disconnect(box.append)
        if attempt == 2 or not box[0].failed_step.startswith("identify"):
            raise AssertionError(f"the pick ended before {step!r}: {box[0].error}")
        print(f"first pick ended in {box[0].failed_step} ({box[0].error}); once more")
        cell.sim.control("home")
        cell.sim.control("scene", seed=SIM_SEED)
    raise AssertionError("unreachable")


def test_the_port_closed_mid_grip_fails_the_pick_then_the_link_reconnects_and_reactivates(
        cell, robotiq_sim):
    box = _pick_until(cell, "grip")
    robotiq_sim.control("gripper_hang_up", seconds=0.5)
    assert wait_until(cell.app, lambda: bool(box), 10.0)
    res = box[0]
    assert res.result == "failed" and res.failed_step == "grip"
    assert "gripper link lost" in res.error
    assert not robotiq_sim.truth()["moving"]
    before = sum("activation completed (gSTA = 3)" in m for _lvl, m in cell.messages)
    assert wait_until(cell.app, lambda: cell.gripper.state == "connected", 15.0)
    assert sum("activation completed (gSTA = 3)" in m for _lvl, m in cell.messages) == before + 1


def test_an_overcurrent_during_the_close_stops_the_pick_with_the_fault_quoted(
        cell, robotiq_sim):
    robotiq_sim.control("gripper_fault", fault=0x0E, during="close")
    box = _pick_until(cell, "grip")
    assert wait_until(cell.app, lambda: bool(box), 15.0)
    res = box[0]
    assert res.result == "failed" and res.failed_step == "grip"
    assert "gFLT 0x0E (major fault: overcurrent triggered)" in res.error
    truth = robotiq_sim.truth()
    assert not truth["moving"] and not truth["gripper"]["held"]
    assert truth["gripper"]["fault"] == 0x0E


def test_a_close_on_nothing_fails_nothing_held_from_gobj_3(cell, robotiq_sim):
    box = _pick_until(cell, "descend")
    robotiq_sim.control("remove", name="yellow_clip")
    assert wait_until(cell.app, lambda: bool(box), 30.0)
    res = box[0]
    assert res.result == "failed" and res.failed_step == "grip"
    assert "nothing held" in res.error and res.held is False
    assert "state EMPTY" in res.error  # gOBJ 3 after the close: at the request, nothing held
    truth = robotiq_sim.truth()
    assert truth["gripper"]["state"] == "OPEN" and not truth["gripper"]["held"]
