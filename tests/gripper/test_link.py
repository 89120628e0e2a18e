"""Gripper link against the real simulated gripper on its pseudo-terminal."""

from __future__ import annotations

import math
import time

import pytest

from services.gripper import protocol as gp
from services.gripper.link import GripperLinkLike

TCP_MM = 140.0  # finger-tip centre below the flange (docs/sim.md)


def _open(qtbot, link, port):
    link.open_port(port)
    qtbot.waitUntil(lambda: link.state == "connected", timeout=5000)


def _open_silent(qtbot, link, pty):
    """Open the silent pty, answer the link's handshake for the device, wait: connected.

    If a loaded machine delays the answer past a short ``command_timeout_s``, the link
    tries again and the next handshake is answered."""
    link.open_port(pty.name)
    deadline = time.monotonic() + 10.0
    while link.state != "connected":
        assert time.monotonic() < deadline, f"link never connected: {link.state}"
        qtbot.waitUntil(lambda: b"$STATUS" in pty.peek() and b"\n" in pty.peek(),
                        timeout=5000)
        pty.answer_handshake()
        try:
            qtbot.waitUntil(lambda: link.state == "connected", timeout=1000)
        except qtbot.TimeoutError:
            pass


def _finish(qtbot, cmd, timeout=5000):
    qtbot.waitUntil(lambda: cmd.finished, timeout=timeout)
    return cmd


def _inject(sim, data: bytes) -> None:
    sim.control("gripper_inject", hex=data.hex(), to="host")


def test_link_satisfies_the_interface(make_link):
    assert isinstance(make_link(), GripperLinkLike)


def test_close_on_nothing_then_open(qtbot, make_link, sim_cell):
    link = make_link()
    _open(qtbot, link, sim_cell.gripper_port)
    close = link.close_fingers(8.0)
    events = []
    close.accepted.connect(lambda: events.append("accepted"))
    _finish(qtbot, close)
    assert close.state == "done", close.reason
    assert events == ["accepted"]
    st = close.result
    assert isinstance(st, gp.Status)
    assert (st.state, st.held, st.opening_mm, st.force_n) == ("EMPTY", False, 0.0, 0.0)
    opened = _finish(qtbot, link.open_fingers())
    assert opened.state == "done", opened.reason
    st = _finish(qtbot, link.query_status()).result
    assert st.state == "OPEN" and st.opening_mm == pytest.approx(85.0)


def test_close_on_an_object_holds_it(qtbot, make_link, sim_cell):
    clip = next(o for o in sim_cell.truth()["objects"] if o["name"] == "yellow_clip")
    tip_z = clip["height_mm"] / 2
    sim_cell.control("teleport", pose=[clip["x"], clip["y"], tip_z + TCP_MM, 180.0, 0.0,
                                       -clip["yaw_deg"]])
    link = make_link()
    _open(qtbot, link, sim_cell.gripper_port)
    close = _finish(qtbot, link.close_fingers(8.0))
    assert close.state == "done", close.reason
    st = close.result
    assert st.state == "HOLDING" and st.held
    assert st.force_n == pytest.approx(8.0, abs=0.01)
    assert st.opening_mm == pytest.approx(clip["width_mm"], abs=0.5)  # across the short side
    truth = sim_cell.truth()["gripper"]
    assert truth["held_object"] == "yellow_clip"


def test_force_out_of_range_refused_and_nothing_sent(qtbot, make_link, sim_cell):
    link = make_link()
    _open(qtbot, link, sim_cell.gripper_port)
    for force in (0.0, -1.0, 40.5, math.nan, math.inf, "strong", None):
        cmd = link.close_fingers(force)
        with qtbot.waitSignal(cmd.failed, timeout=1000) as failed:
            pass
        assert "(0, 40] N" in failed.args[0] and repr(force) in failed.args[0]
        assert "nothing sent" in failed.args[0]
    qtbot.wait(100)
    assert link.sent_sentences == [gp.encode(gp.QueryStatus(1))]  # the handshake's only
    assert sim_cell.truth()["gripper"]["state"] == "OPEN"
    edge = _finish(qtbot, link.close_fingers(40.0))  # the top of the range is allowed
    assert edge.state == "done" and edge.result.state == "EMPTY"


def test_commands_fail_at_once_when_not_connected(qtbot, make_link):
    link = make_link()
    for make in (link.open_fingers, lambda: link.close_fingers(5.0), link.query_status,
                 link.stop_fingers):
        cmd = make()
        with qtbot.waitSignal(cmd.failed, timeout=1000) as failed:
            pass
        assert failed.args == ["gripper link not connected"]


def test_garbage_from_the_device_is_reported_and_the_link_stays_up(qtbot, make_link, sim_cell):
    link = make_link()
    problems = []
    link.protocol_error.connect(problems.append)
    _open(qtbot, link, sim_cell.gripper_port)
    good_unknown = gp.encode(gp.Status(4242, 1.0, 0.0, False, 0, "OPEN"))
    _inject(sim_cell, b"hello\r\n")                          # line noise
    _inject(sim_cell, b"$STA,1,2.0,")                        # cut off ...
    _inject(sim_cell, b"$ACK,9,OPEN*00\r\n")                 # ... by this, with a bad checksum
    _inject(sim_cell, b"$STA," + b"7" * 120 + b"\r\n")       # never terminated in time
    _inject(sim_cell, good_unknown)                          # valid, but for no command
    _inject(sim_cell, b"$STA,3\r\n")                         # terminated, no checksum
    qtbot.waitUntil(lambda: len(problems) >= 6, timeout=3000)
    assert "noise on the line: 'hello'" in problems[0]
    assert "truncated sentence" in problems[1]
    assert "checksum 00 given" in problems[2]
    assert "no terminator within 82 bytes" in problems[3]
    assert "unknown sequence number 4242" in problems[4]
    assert "ends with '*HH'" in problems[5]
    assert link.state == "connected"
    st = _finish(qtbot, link.query_status())
    assert st.state == "done" and st.result.state == "OPEN"


def test_nak_names_the_code(qtbot, make_link, sim_cell):
    link = make_link()
    _open(qtbot, link, sim_cell.gripper_port)
    sim_cell.control("gripper_fault", fault=int(gp.Fault.JAM))
    try:
        cmd = _finish(qtbot, link.open_fingers())
    finally:
        sim_cell.control("gripper_fault", fault=0)
    assert cmd.state == "failed"
    assert f"NAK {cmd.id} 30 (FAULT)" in cmd.reason and "fault 2" in cmd.reason
    assert _finish(qtbot, link.open_fingers()).state == "done"


def test_stop_during_close(qtbot, make_link, sim_cell):
    link = make_link()
    _open(qtbot, link, sim_cell.gripper_port)
    close = link.close_fingers(8.0)
    qtbot.waitUntil(lambda: close.state == "accepted", timeout=3000)
    qtbot.wait(200)
    stop = _finish(qtbot, link.stop_fingers())
    _finish(qtbot, close)
    assert stop.state == "done"
    assert close.state == "done" and close.result.state == "STOPPED"
    assert 0 < close.result.opening_mm < 85


def test_status_polling(qtbot, make_link, sim_cell):
    link = make_link(poll_status_hz=20.0)
    statuses = []
    link.status_received.connect(statuses.append)
    _open(qtbot, link, sim_cell.gripper_port)
    qtbot.waitUntil(lambda: len(statuses) >= 4, timeout=3000)
    assert {s.state for s in statuses} == {"OPEN"}
    seqs = [s.seq for s in statuses]
    assert seqs == sorted(set(seqs))


def test_seq_wraps_after_65535(qtbot, make_link, sim_cell):
    link = make_link()
    _open(qtbot, link, sim_cell.gripper_port)
    link._next_seq = gp.MAX_SEQ  # as if 65534 commands had gone before
    a = _finish(qtbot, link.query_status())
    b = _finish(qtbot, link.query_status())
    assert (a.id, a.state, b.id, b.state) == (gp.MAX_SEQ, "done", 1, "done")


def test_seq_skips_numbers_still_pending(qtbot, make_link, silent_pty):
    link = make_link(command_timeout_s=5.0)
    _open_silent(qtbot, link, silent_pty)
    first = link.query_status()
    link._next_seq = first.id  # wrapped round to a number still in use
    second = link.query_status()
    assert second.id != first.id and link.pending_count == 2


def test_unanswered_command_times_out_and_a_late_reply_is_only_logged(qtbot, make_link,
                                                                      silent_pty):
    # the device talks (it answers the second query) but never answers the first
    link = make_link(command_timeout_s=0.3)
    problems, logs = [], []
    link.protocol_error.connect(problems.append)
    link.log.connect(lambda lvl, msg: logs.append(msg))
    _open_silent(qtbot, link, silent_pty)
    first, second = link.query_status(), link.query_status()
    qtbot.waitUntil(lambda: silent_pty.peek() == gp.encode(gp.QueryStatus(first.id))
                    + gp.encode(gp.QueryStatus(second.id)), timeout=2000)
    silent_pty.write(gp.encode(gp.Status(second.id, 85.0, 0.0, False, 0, "OPEN")))
    assert _finish(qtbot, second).state == "done"
    cmd = _finish(qtbot, first, timeout=3000)
    assert cmd.state == "failed" and cmd.reason == f"no reply to STATUS #{cmd.id} within 0.3 s"
    silent_pty.write(gp.encode(gp.Status(cmd.id, 85.0, 0.0, False, 0, "OPEN")))
    qtbot.waitUntil(lambda: any("late reply" in m for m in logs), timeout=2000)
    assert problems == [] and link.state == "connected"


def test_a_silent_device_behind_an_open_port_is_a_lost_link(qtbot, make_link, silent_pty):
    link = make_link(command_timeout_s=0.3)
    lost = []
    link.disconnected.connect(lost.append)
    _open_silent(qtbot, link, silent_pty)
    cmd = _finish(qtbot, link.query_status(), timeout=3000)
    assert cmd.state == "failed" and cmd.reason.startswith("gripper link lost"), cmd.reason
    assert "no reply from the gripper for 0.3 s" in cmd.reason
    assert lost == [cmd.reason] and link.state != "connected"


def test_a_port_with_no_gripper_behind_it_is_never_called_connected(
        qtbot, make_link, silent_pty):
    # a USB serial adapter opens whether or not a gripper is on its cable
    link = make_link(command_timeout_s=0.3)
    states, connected, logs = [], [], []
    link.state_changed.connect(states.append)
    link.connected.connect(lambda: connected.append(True))
    link.log.connect(lambda lvl, msg: logs.append((lvl, msg)))
    link.open_port(silent_pty.name)
    qtbot.waitUntil(lambda: sum("no gripper answered" in m for _, m in logs) >= 3,
                    timeout=5000)
    assert connected == [] and "connected" not in states and link.state != "connected"
    warned = [(lvl, m) for lvl, m in logs if "no gripper answered" in m]
    assert all(lvl == "warning" for lvl, _ in warned)
    assert (f"port {silent_pty.name} is open, but no gripper answered the handshake's STATUS "
            "within 0.3 s (is it powered and connected?)") in warned[0][1]
    assert [m.rsplit(" in ", 1)[1] for _, m in warned[:3]] == ["0.2 s", "0.4 s", "0.4 s"]
    assert _finish(qtbot, link.query_status()).reason == "gripper link not connected"
    # the gripper is switched on: the next attempt's handshake is answered
    silent_pty.peek()
    silent_pty._seen = b""  # what the unanswered attempts sent
    qtbot.waitUntil(lambda: b"$STATUS" in silent_pty.peek() and b"\n" in silent_pty.peek(),
                    timeout=5000)
    silent_pty.answer_handshake()
    qtbot.waitUntil(lambda: link.state == "connected", timeout=5000)
    assert connected == [True]


def test_muted_simulated_gripper_is_lost_then_found_again(qtbot, make_link, sim_cell):
    link = make_link(poll_status_hz=10.0, command_timeout_s=0.5)
    lost = []
    link.disconnected.connect(lost.append)
    _open(qtbot, link, sim_cell.gripper_port)
    assert _finish(qtbot, link.query_status()).state == "done"
    t_mute = time.monotonic()
    sim_cell.control("gripper_mute", mute=True)
    qtbot.waitUntil(lambda: bool(lost), timeout=5000)
    t_lost = time.monotonic()
    assert "no reply from the gripper for 0.5 s" in lost[0], lost[0]
    assert sim_cell.truth()["gripper_muted"] is True
    sim_cell.control("gripper_mute", mute=False)
    qtbot.waitUntil(lambda: link.state == "connected", timeout=10000)
    assert _finish(qtbot, link.query_status()).state == "done"
    print(f"\nsilent gripper reported as a lost link {1000 * (t_lost - t_mute):.0f} ms "
          "after the mute")


def test_port_that_disappears_fails_pending_and_is_reopened(qtbot, make_link, silent_pty):
    link = make_link(command_timeout_s=5.0)
    logs = []
    link.log.connect(lambda lvl, msg: logs.append(msg))
    _open_silent(qtbot, link, silent_pty)
    cmd = link.open_fingers()
    failed_at = []
    cmd.failed.connect(lambda why: failed_at.append(time.monotonic()))
    qtbot.wait(50)
    t0 = time.monotonic()
    silent_pty.close()  # the device end goes away (cable pulled, USB adapter gone)
    qtbot.waitUntil(lambda: cmd.finished, timeout=1000)
    assert cmd.state == "failed" and cmd.reason.startswith("gripper link lost")
    print(f"\ngripper port loss detected {1000 * (failed_at[0] - t0):.1f} ms after it went")
    qtbot.waitUntil(lambda: sum("re-opening" in m for m in logs) >= 3, timeout=5000)
    assert link.state in ("connecting", "disconnected")


def test_sim_stopped_mid_close_fails_with_link_lost(qtbot, make_link, sim_cell):
    link = make_link()
    _open(qtbot, link, sim_cell.gripper_port)
    close = link.close_fingers(8.0)
    qtbot.waitUntil(lambda: close.state == "accepted", timeout=3000)
    sim_cell.stop()
    _finish(qtbot, close, timeout=2000)
    assert close.state == "failed" and "gripper link lost" in close.reason
    assert link.state in ("connecting", "disconnected")
