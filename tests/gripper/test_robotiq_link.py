"""The Robotiq link against the real simulated 2F-85 (Modbus RTU on its pseudo-terminal):
activation, held and nothing held, the faults the issue names, and the status rate."""

from __future__ import annotations

import dataclasses

import pytest

from services.gripper.link import GripperLinkLike
from services.gripper.robotiq.link import RobotiqGripperLink
from services.settings import GripperSettings


@pytest.fixture
def sim(robotiq_sim):
    robotiq_sim.control("gripper_mute", mute=False)
    robotiq_sim.control("gripper_fault", fault=0)
    robotiq_sim.control("home")
    robotiq_sim.control("scene", seed=7)
    return robotiq_sim


@pytest.fixture
def link(qtbot, sim):
    made = RobotiqGripperLink(dataclasses.replace(GripperSettings(), kind="robotiq-2f",
                                                  command_timeout_s=1.0),
                              poll_status_hz=None, reopen_max_s=0.4)
    made.messages = []
    made.log.connect(lambda level, msg: made.messages.append((level, msg)))
    made.open_port(sim.gripper_port)
    qtbot.waitUntil(lambda: made.state == "connected", timeout=8000)
    yield made
    made.close()


def _finish(qtbot, cmd, timeout=8000):
    qtbot.waitUntil(lambda: cmd.finished, timeout=timeout)
    return cmd


def _over(sim, name: str):
    o = next(o for o in sim.truth()["objects"] if o["name"] == name)
    sim.control("teleport", pose=[o["x"], o["y"], 6.0 + 140.0, 180.0, 0.0, -o["yaw_deg"]])
    return o


def test_connected_only_once_activated_with_the_progress_shown(link, sim):
    assert isinstance(link, GripperLinkLike)
    words = [m for _lvl, m in link.messages]
    assert any("resetting, then activating" in m for m in words)
    assert any("activation completed (gSTA = 3)" in m for m in words)
    assert words.index(next(m for m in words if "activation completed (gSTA = 3)" in m)) < \
        words.index(next(m for m in words if "connected to" in m))
    assert sim.truth()["gripper"]["registers"]["gSTA"] == 3


def test_close_on_the_clip_is_held_at_its_width_then_open_drops_it(qtbot, link, sim):
    clip = _over(sim, "yellow_clip")
    close = _finish(qtbot, link.close_fingers(30.0))
    assert close.state == "done", close.reason
    st = close.result
    assert st.held and st.state == "HOLDING" and st.force_n == 30.0
    assert st.registers.gOBJ == 2
    assert abs(st.opening_mm - clip["width_mm"]) < 1.0
    assert sim.truth()["gripper"]["held_object"] == "yellow_clip"
    opened = _finish(qtbot, link.open_fingers())
    assert opened.state == "done", opened.reason
    assert not sim.truth()["gripper"]["held"]


def test_close_on_nothing_is_nothing_held(qtbot, link, sim):
    sim.control("teleport", pose=[450.0, 0.0, 300.0, 180.0, 0.0, 0.0])
    close = _finish(qtbot, link.close_fingers(20.0))
    assert close.state == "done", close.reason
    st = close.result
    assert (st.held, st.state, st.registers.gOBJ, st.opening_mm) == (False, "EMPTY", 3, 0.0)


def test_a_force_outside_the_model_range_is_refused_and_nothing_sent(qtbot, link):
    sent = len(link.sent_sentences)
    close = _finish(qtbot, link.close_fingers(8.0))
    assert close.state == "failed"
    assert "2F-85's grip force must be a number in [20, 235] N, got 8.0" in close.reason
    assert len(link.sent_sentences) == sent


def test_overcurrent_during_the_close_fails_it_with_the_fault_quoted(qtbot, link, sim):
    _over(sim, "yellow_clip")
    sim.control("gripper_fault", fault=0x0E, during="close")
    close = _finish(qtbot, link.close_fingers(30.0))
    assert close.state == "failed"
    assert "gFLT 0x0E (major fault: overcurrent triggered)" in close.reason
    assert link.state == "connected"
    assert not sim.truth()["gripper"]["held"]


def test_crc_corrupted_replies_are_counted_and_the_link_stays_up(qtbot, link, sim):
    problems, states = [], []
    link.protocol_error.connect(problems.append)
    link.state_changed.connect(states.append)
    sim.control("gripper_corrupt", replies=3)
    outcomes = [_finish(qtbot, link.query_status()) for _ in range(4)]
    assert [c.state for c in outcomes] == ["failed"] * 3 + ["done"]
    assert all("CRC check failed" in c.reason for c in outcomes[:3])
    assert link.crc_errors == 3 and len(problems) == 3 and "CrcError" in problems[0]
    assert states == [] and link.state == "connected"


def test_the_port_closed_mid_grip_is_link_lost_then_it_reconnects_and_reactivates(
        qtbot, link, sim):
    _over(sim, "yellow_clip")
    lost = []
    link.disconnected.connect(lost.append)
    close = link.close_fingers(235.0)  # the most force: the squeeze takes ~1.5 s
    qtbot.waitUntil(lambda: sim.truth()["gripper"]["registers"]["gOBJ"] == 0, timeout=3000)
    sim.control("gripper_hang_up", seconds=0.5)
    _finish(qtbot, close, timeout=4000)
    assert close.state == "failed" and "gripper link lost" in close.reason
    assert lost and "gripper link lost" in lost[0]
    n_before = sum("activation completed (gSTA = 3)" in m for _lvl, m in link.messages)
    qtbot.waitUntil(lambda: link.state == "connected", timeout=10000)
    assert sum("activation completed (gSTA = 3)" in m for _lvl, m in link.messages) == n_before + 1
    assert sim.truth()["gripper"]["registers"]["gSTA"] == 3


def test_a_silent_gripper_is_link_lost(qtbot, link, sim):
    sim.control("gripper_mute", mute=True)
    q = _finish(qtbot, link.query_status(), timeout=4000)
    assert q.state == "failed" and "no reply from the gripper" in q.reason
    assert link.state != "connected"
    sim.control("gripper_mute", mute=False)
    qtbot.waitUntil(lambda: link.state == "connected", timeout=10000)
