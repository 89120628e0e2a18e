"""The UR link against the simulated UR controller process, and its fault tests.

Every test talks to a real ``gripsight sim --robot ur`` over loopback RTDE, secondary and
Dashboard sockets; faults are injected through the cell's control port.
"""

from __future__ import annotations

import dataclasses
import re
import time

import pytest

from services.geometry import Pose
from services.robot.link import RobotLinkLike
from services.robot.ur.link import URRobotLink
from services.settings import RobotSettings
from services.sim.process import SimProcess

HOME = Pose(450.0, 0.0, 400.0, 180.0, 0.0, 0.0)
FAR = Pose(450.0, 150.0, 300.0, 180.0, 0.0, 0.0)  # 1.2 s at 150 mm/s


@pytest.fixture(scope="module")
def ur_module(tmp_path_factory):
    proc = SimProcess.start(seed=7, robot="ur", log_path=tmp_path_factory.mktemp("sim") / "sim.log",
                             timeout_s=60.0)  # a loaded machine starts it slowly
    try:
        yield proc
    finally:
        proc.stop()


@pytest.fixture
def ur_sim(ur_module):
    ur_module.control("robot_server", up=True)
    ur_module.control("robot_mute", mute=False)
    ur_module.control("ur_reset")
    ur_module.control("home")
    return ur_module


@pytest.fixture
def make_ur_link():
    links = []

    def _make(*, poll_pose_hz=None, **overrides):
        s = dataclasses.replace(RobotSettings(), kind="ur", **overrides)
        link = URRobotLink(s, poll_pose_hz=poll_pose_hz)
        links.append(link)
        return link

    yield _make
    for link in links:
        link.close()


def _up(qtbot, link, sim):
    link.connect_to(*sim.robot_address)
    qtbot.waitUntil(lambda: link.state == "connected" and link.dashboard.state == "connected"
                    and link.secondary_connected and link.remote_control is True, timeout=5000)


def _finish(qtbot, cmd, timeout=8000):
    qtbot.waitUntil(lambda: cmd.finished, timeout=timeout)
    return cmd


def _started(sim) -> list[str]:
    """The programs the simulated controller started, in order (from its log)."""
    return re.findall(r"ur: program (\S+) started", sim.log_path.read_text(errors="replace"))


def _programs(sim) -> int:
    return sum(name.startswith("gripsight_move_") for name in _started(sim))


def test_the_link_moves_the_arm_and_reads_its_pose(qtbot, make_ur_link, ur_sim):
    link = make_ur_link(poll_pose_hz=5.0)
    assert isinstance(link, RobotLinkLike)
    _up(qtbot, link, ur_sim)
    qtbot.wait(1000)
    rate = link.state_rate_hz  # a figure, not a pass mark: benchmarks/ur_state_rate.py
    print(f"RTDE state rate the link receives: {rate:.0f} Hz (asked 125 Hz)")
    assert rate > 0
    target = Pose(450.0, 40.0, 380.0, 180.0, 0.0, 0.0)
    cmd = link.move_linear(target, 200.0)
    events = []
    cmd.accepted.connect(lambda: events.append("accepted"))
    cmd.done.connect(lambda r: events.append(("done", r)))
    _finish(qtbot, cmd)
    assert cmd.state == "done", cmd.reason
    assert events == ["accepted", ("done", target)]
    assert Pose(*ur_sim.truth()["flange"]).distance_to(target) < 0.01
    got = _finish(qtbot, link.get_pose())
    assert got.result.distance_to(target) < 0.01
    ur_sim.control("home")  # moved behind the link's back: the next read must see it
    got = _finish(qtbot, link.get_pose())
    assert got.result.distance_to(HOME) < 0.01
    ping = _finish(qtbot, link.ping())
    assert ping.state == "done" and 0 < ping.result < 1


def test_unsafe_targets_are_refused_and_nothing_is_sent(qtbot, make_ur_link, ur_sim):
    link = make_ur_link()
    _up(qtbot, link, ur_sim)
    before = _programs(ur_sim)
    for pose, speed, words in [(Pose(450, 0, 10, 180, 0, 0), 100.0, "z = 10.000 mm is outside"),
                               (HOME, 300.0, "above the cap of 250"),
                               ((450, 0, float("nan"), 180, 0, 0), 100.0, "not a finite")]:
        cmd = _finish(qtbot, link.move_linear(pose, speed))
        assert cmd.state == "failed" and "unsafe target refused, nothing sent" in cmd.reason
        assert words in cmd.reason
    qtbot.wait(200)
    assert _programs(ur_sim) == before and not ur_sim.truth()["moving"]


def test_rtde_dropped_mid_motion_fails_within_a_second_and_is_never_resent(
        qtbot, make_ur_link, ur_sim):
    link = make_ur_link()
    _up(qtbot, link, ur_sim)
    cmd = link.move_linear(FAR, 150.0)
    qtbot.waitUntil(lambda: cmd.state == "accepted", timeout=3000)
    started = len(_started(ur_sim))
    ur_sim.control("ur_drop_rtde")
    t0 = time.monotonic()
    qtbot.waitUntil(lambda: cmd.finished, timeout=1000)
    print(f"RTDE drop: the motion failed {1000 * (time.monotonic() - t0):.0f} ms later")
    assert cmd.state == "failed" and "robot link lost" in cmd.reason
    qtbot.waitUntil(lambda: link.state == "connected", timeout=5000)
    qtbot.waitUntil(lambda: not ur_sim.truth()["moving"], timeout=2000)  # the stop program
    qtbot.wait(500)
    after = _started(ur_sim)[started:]
    assert after and all(n.startswith("gripsight_stop_") for n in after), after  # no re-send


def test_a_protective_stop_fails_the_motion_and_the_dashboard_unlocks_it(
        qtbot, make_ur_link, ur_sim):
    ur_sim.control("ur_state", protective_lock_s=2.5)
    link = make_ur_link()
    logs = []
    link.log.connect(lambda level, msg: logs.append((level, msg)))
    _up(qtbot, link, ur_sim)
    cmd = link.move_linear(FAR, 150.0)
    qtbot.waitUntil(lambda: cmd.state == "accepted", timeout=3000)
    ur_sim.control("ur_fault", fault="protective_stop")
    _finish(qtbot, cmd, 1000)
    assert cmd.state == "failed" and "protective stop" in cmd.reason
    frozen = ur_sim.truth()["flange"]
    refused = _finish(qtbot, link.move_linear(HOME, 150.0))
    assert "refused, nothing sent: protective stop" in refused.reason
    early = _finish(qtbot, link.dashboard_command("unlock_protective_stop"))
    assert early.state == "failed" and "Cannot unlock protective stop until" in early.reason
    assert any(level == "error" and "\u201cCannot unlock protective stop" in m
               for level, m in logs)
    qtbot.wait(2600)
    unlock = _finish(qtbot, link.dashboard_command("unlock_protective_stop"))
    assert unlock.state == "done", unlock.reason
    qtbot.waitUntil(lambda: link.state_now is not None and link.state_now.safety_mode == 1,
                    timeout=5000)
    assert ur_sim.truth()["flange"] == frozen
    again = _finish(qtbot, link.move_linear(HOME, 250.0))
    assert again.state == "done", again.reason


def test_powered_off_or_local_control_is_refused_and_nothing_moves(qtbot, make_ur_link,
                                                                  ur_sim):
    link = make_ur_link(command_timeout_s=1.5)
    _up(qtbot, link, ur_sim)
    ur_sim.control("ur_state", power="off")
    qtbot.waitUntil(lambda: link.state_now is not None and link.state_now.robot_mode == 3,
                    timeout=5000)
    cmd = _finish(qtbot, link.move_linear(FAR, 150.0))
    assert "refused, nothing sent: robot not in normal mode (robot mode POWER_OFF" in cmd.reason
    for action in ("power_on", "brake_release"):
        assert _finish(qtbot, link.dashboard_command(action)).state == "done"
    qtbot.waitUntil(lambda: link.state_now is not None and link.state_now.robot_mode == 7,
                    timeout=5000)

    ur_sim.control("ur_state", remote=False)
    cmd = _finish(qtbot, link.move_linear(FAR, 150.0), 4000)
    # refused when the link has heard of it, else the program never starts
    assert cmd.state == "failed" and "remote control" in cmd.reason, cmd.reason
    qtbot.waitUntil(lambda: link.remote_control is False, timeout=3000)
    cmd = _finish(qtbot, link.move_linear(FAR, 150.0))
    assert "refused, nothing sent: the controller is in local control" in cmd.reason
    power = _finish(qtbot, link.dashboard_command("power_off"))
    assert power.state == "failed" and "local control" in power.reason
    t = ur_sim.truth()
    assert not t["moving"] and Pose(*t["flange"]).distance_to(HOME) < 0.01


def test_an_emergency_stop_mid_motion_fails_it_by_name(qtbot, make_ur_link, ur_sim):
    link = make_ur_link()
    _up(qtbot, link, ur_sim)
    cmd = link.move_linear(FAR, 150.0)
    qtbot.waitUntil(lambda: cmd.state == "accepted", timeout=3000)
    ur_sim.control("ur_fault", fault="emergency_stop")
    _finish(qtbot, cmd, 1000)
    assert "emergency stop (ROBOT_EMERGENCY_STOP)" in cmd.reason
    refused = _finish(qtbot, link.dashboard_command("power_on"))
    assert refused.state == "failed" and "emergency stopped" in refused.reason


def test_garbage_on_rtde_is_a_typed_error_and_the_link_carries_on(qtbot, make_ur_link, ur_sim):
    link = make_ur_link()
    problems = []
    link.protocol_error.connect(problems.append)
    _up(qtbot, link, ur_sim)
    cmd = link.move_linear(FAR, 150.0)
    qtbot.waitUntil(lambda: cmd.state == "accepted", timeout=3000)
    ur_sim.control("ur_inject_rtde", hex="de ad be ef 00 01 ff 55 13 37 " * 5)
    qtbot.waitUntil(lambda: bool(problems), timeout=3000)
    assert "RTDE bytes from the controller skipped: 50 bytes" in problems[0]
    _finish(qtbot, cmd)
    assert cmd.state == "done", cmd.reason  # resynchronised: the motion went on
    assert link.state == "connected"


def test_a_silent_controller_is_a_lost_link(qtbot, make_ur_link, ur_sim):
    link = make_ur_link()
    _up(qtbot, link, ur_sim)
    reasons = []
    link.disconnected.connect(reasons.append)
    ur_sim.control("robot_mute", mute=True)
    t0 = time.monotonic()
    qtbot.waitUntil(lambda: bool(reasons), timeout=3000)
    assert "no RTDE data for" in reasons[0] and time.monotonic() - t0 < 2.0
    ur_sim.control("robot_mute", mute=False)
    qtbot.waitUntil(lambda: link.state == "connected", timeout=8000)
