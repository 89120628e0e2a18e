"""Robot link against the real simulated controller (and a scripted one for bad peers)."""

from __future__ import annotations

import math
import time

from services.geometry import Pose
from services.robot import protocol as rp
from services.robot.link import RobotLinkLike

HOME = Pose(450.0, 0.0, 400.0, 180.0, 0.0, 0.0)


def _connect(qtbot, link, address):
    link.connect_to(*address)
    qtbot.waitUntil(lambda: link.state == "connected", timeout=5000)


def _finish(qtbot, cmd, timeout=5000):
    qtbot.waitUntil(lambda: cmd.finished, timeout=timeout)
    return cmd


def _close_pose(a, b, tol=0.01) -> bool:
    return all(abs(x - y) < tol for x, y in zip(a, b, strict=True))


def _ids(lines):
    return [int(line.split()[0]) for line in lines]


def _movel_lines_in_sim_log(sim) -> int:
    return sim.log_path.read_text(errors="replace").count("robot: MOVEL ")


def test_link_satisfies_the_interface(make_link):
    assert isinstance(make_link(), RobotLinkLike)


def test_move_accepted_then_done_and_pose(qtbot, make_link, sim_cell):
    link = make_link()
    states = []
    link.state_changed.connect(states.append)
    _connect(qtbot, link, sim_cell.robot_address)
    assert states == ["connecting", "connected"]
    target = Pose(450.0, 40.0, 380.0, 180.0, 0.0, 0.0)
    cmd = link.move_linear(target, 200.0)
    events = []
    cmd.accepted.connect(lambda: events.append("accepted"))
    cmd.done.connect(lambda r: events.append(("done", r)))
    _finish(qtbot, cmd)
    assert cmd.state == "done", cmd.reason
    assert events == ["accepted", ("done", target)]
    assert _close_pose(sim_cell.truth()["flange"], target.as_tuple())

    poses = []
    link.pose_received.connect(poses.append)
    got = _finish(qtbot, link.get_pose())
    assert got.state == "done"
    assert _close_pose(got.result.as_tuple(), target.as_tuple())
    assert poses == [got.result]
    ping = _finish(qtbot, link.ping())
    assert ping.state == "done" and 0 < ping.result < 5


UNSAFE = [
    (Pose(450, 0, 10, 180, 0, 0), 100.0, "z = 10.000 mm is outside the workspace"),
    (Pose(900, 0, 400, 180, 0, 0), 100.0, "x = 900.000 mm is outside"),
    ((450, 0, math.nan, 180, 0, 0), 100.0, "z = nan is not a finite number"),
    ((450, 0, 400, math.inf, 0, 0), 100.0, "rx = inf"),
    (HOME, 300.0, "speed = 300 mm/s is above the cap of 250"),
    (HOME, 0.0, "speed = 0 mm/s must be positive"),
    (HOME, math.nan, "speed = nan"),
]


def test_unsafe_targets_refused_and_nothing_sent(qtbot, make_link, sim_cell):
    link = make_link()
    _connect(qtbot, link, sim_cell.robot_address)
    before = sim_cell.truth()["flange"]
    for pose, speed, words in UNSAFE:
        cmd = link.move_linear(pose, speed)
        assert cmd.state == "failed"  # refused at once ...
        with qtbot.waitSignal(cmd.failed, timeout=1000) as failed:  # ... told after return
            pass
        assert words in failed.args[0] and "nothing sent" in failed.args[0], failed.args
    qtbot.wait(100)
    assert link.sent_lines == [b"1 POSE\n"]  # the handshake's, and nothing else
    truth = sim_cell.truth()
    assert truth["flange"] == before and not truth["moving"]
    assert _movel_lines_in_sim_log(sim_cell) == 0


def test_commands_fail_at_once_when_not_connected(qtbot, make_link):
    link = make_link()
    for make in (lambda: link.move_linear(HOME, 100.0), link.get_pose, link.stop, link.ping):
        cmd = make()
        with qtbot.waitSignal(cmd.failed, timeout=1000) as failed:
            pass
        assert failed.args == ["robot link not connected"]
    assert link.sent_lines == []


def test_controller_refusal_names_the_error(qtbot, make_link, sim_cell):
    link = make_link()
    _connect(qtbot, link, sim_cell.robot_address)
    # inside the console's box but below the simulated arm's reach (z >= 20 mm is fine,
    # the shoulder dead zone is not): the controller, not the link, refuses it
    cmd = _finish(qtbot, link.move_linear(Pose(150, 0, 350, 180, 0, 0), 100.0))
    assert cmd.state == "failed"
    assert "ERR" in cmd.reason and "201 (UNREACHABLE)" in cmd.reason
    assert link.state == "connected"


def test_stop_ends_the_motion_with_stopped(qtbot, make_link, sim_cell):
    link = make_link()
    _connect(qtbot, link, sim_cell.robot_address)
    move = link.move_linear(Pose(450, 150, 400, 180, 0, 0), 30.0)
    qtbot.waitUntil(lambda: move.state == "accepted", timeout=3000)
    qtbot.wait(200)
    stop = _finish(qtbot, link.stop())
    _finish(qtbot, move)
    assert stop.state == "done"
    assert move.state == "failed" and "302 (STOPPED)" in move.reason
    y = sim_cell.truth()["flange"][1]
    assert 0 < y < 150


def test_server_killed_mid_motion_fails_fast_reconnects_and_never_resends(
        qtbot, make_link, sim_cell):
    link = make_link(reconnect_max_s=0.8)
    _connect(qtbot, link, sim_cell.robot_address)
    move = link.move_linear(Pose(450, 200, 400, 180, 0, 0), 20.0)  # a 10 s motion
    failed_at = []
    move.failed.connect(lambda why: failed_at.append(time.monotonic()))
    qtbot.waitUntil(lambda: move.state == "accepted", timeout=3000)
    qtbot.wait(300)

    t_kill = time.monotonic()
    sim_cell.control("robot_server", up=False)
    qtbot.waitUntil(lambda: move.finished, timeout=1000)  # well within a second
    assert move.state == "failed" and move.reason.startswith("robot link lost"), move.reason
    frozen = sim_cell.truth()
    assert not frozen["moving"] and 0 < frozen["flange"][1] < 200

    t_up = time.monotonic()
    sim_cell.control("robot_server", up=True)
    qtbot.waitUntil(lambda: link.state == "connected", timeout=10000)
    t_connected = time.monotonic()
    print(f"\nfailure detected {1000 * (failed_at[0] - t_kill):.1f} ms after the kill request; "
          f"reconnected {1000 * (t_connected - t_up):.0f} ms after the server came back")

    qtbot.wait(800)  # the interrupted move must not resume
    later = sim_cell.truth()
    assert not later["moving"] and _close_pose(later["flange"], frozen["flange"], 1e-6)
    assert [line for line in link.sent_lines if b"MOVEL" in line] == \
        [rp.encode_request(rp.MoveL(move.id, Pose(450, 200, 400, 180, 0, 0), 20.0))]
    assert _movel_lines_in_sim_log(sim_cell) == 1

    pose = _finish(qtbot, link.get_pose())
    assert pose.state == "done" and pose.id > move.id
    assert _close_pose(pose.result.as_tuple(), frozen["flange"], 0.01)
    ids = _ids(link.sent_lines)
    assert ids == sorted(set(ids))  # unique and increasing across the reconnect


def test_pose_polling_feeds_pose_received(qtbot, make_link, sim_cell):
    link = make_link(poll_pose_hz=10.0)
    poses = []
    link.pose_received.connect(poses.append)
    _connect(qtbot, link, sim_cell.robot_address)
    qtbot.waitUntil(lambda: len(poses) >= 3, timeout=3000)
    assert _close_pose(poses[-1].as_tuple(), HOME.as_tuple())
    link.set_pose_polling(None)
    qtbot.wait(150)
    n = len(poses)
    qtbot.wait(300)
    assert len(poses) == n


# --- a scripted controller: what the simulator never does -----------------------------

def _ok_everything(line: bytes) -> list[bytes]:
    rid, kind = line.split()[0].decode(), line.split()[1:2]
    if kind == [b"POSE"]:
        return [f"OK {rid} 450 0 400 180 0 0\n".encode()]
    return [f"OK {rid}\n".encode()]


def _handshake_then(respond):
    """A controller that answers the link's handshake (its first POSE), then ``respond``s."""
    state = {"greeted": False}

    def _respond(line: bytes) -> list[bytes]:
        if not state["greeted"] and line.split()[1:2] == [b"POSE"]:
            state["greeted"] = True
            return [f"OK {line.split()[0].decode()} 450 0 400 180 0 0\n".encode()]
        return respond(line)

    return _respond


def _silent(_line: bytes) -> list[bytes]:
    return []


def test_garbage_and_unsolicited_replies_are_reported_and_the_link_stays_up(
        qtbot, make_link, scripted):
    peer = scripted(_ok_everything, on_connect=(
        b"OK 999\n"                 # no command 999
        b"HELLO there\n"            # not a reply
        b"DONE abc\n"               # id not a number
        + b"X" * 400 + b"\n"        # over-long
        b"ERR 0 100 cannot parse\n"  # controller-side error about no command
        b"OK 7 \xff\xfe\n"))        # not ASCII
    link = make_link()
    problems = []
    link.protocol_error.connect(problems.append)
    _connect(qtbot, link, peer.address)
    qtbot.waitUntil(lambda: len(problems) >= 6, timeout=3000)
    assert "unknown command id 999" in problems[0]
    assert "unknown reply 'HELLO'" in problems[1]
    assert "'abc'" in problems[2]
    assert "longer than 256 bytes" in problems[3]
    assert "error for no command" in problems[4] and "100 (SYNTAX)" in problems[4]
    assert "not ASCII" in problems[5]
    assert link.state == "connected"
    ping = _finish(qtbot, link.ping())
    assert ping.state == "done"


def _answers_getpose_only(line):
    if line.split()[1:2] == [b"POSE"]:
        return [f"OK {line.split()[0].decode()} 450 0 400 180 0 0\n".encode()]
    return []


def test_no_reply_times_out_and_a_late_reply_is_only_logged(qtbot, make_link, scripted):
    peer = scripted(_answers_getpose_only)  # talks, but never answers a PING
    link = make_link(command_timeout_s=0.3)
    problems, logs = [], []
    link.protocol_error.connect(problems.append)
    link.log.connect(lambda lvl, msg: logs.append((lvl, msg)))
    _connect(qtbot, link, peer.address)
    ping = link.ping()
    assert _finish(qtbot, link.get_pose()).state == "done"
    cmd = _finish(qtbot, ping, timeout=3000)
    assert cmd.state == "failed" and cmd.reason == f"no reply to PING #{cmd.id} within 0.3 s"
    peer.send(f"OK {cmd.id}\n".encode())
    qtbot.waitUntil(lambda: any("late reply" in m for _, m in logs), timeout=2000)
    assert problems == [] and link.state == "connected"


def test_a_silent_controller_is_a_lost_link(qtbot, make_link, scripted):
    # the connection stays open but nothing comes back: the link must not look connected
    peer = scripted(_handshake_then(_silent))
    link = make_link(command_timeout_s=0.3, reconnect_max_s=0.5)
    lost = []
    link.disconnected.connect(lost.append)
    _connect(qtbot, link, peer.address)
    cmd = _finish(qtbot, link.ping(), timeout=3000)
    assert cmd.state == "failed" and cmd.reason.startswith("robot link lost"), cmd.reason
    assert "no reply from the controller for 0.3 s" in cmd.reason
    assert lost and lost[0] == cmd.reason and link.state != "connected"


def test_a_controller_that_never_answers_is_never_called_connected(
        qtbot, make_link, scripted):
    # the port accepts TCP connections but nothing behind it speaks the protocol (a
    # controller still booting, the wrong port): "connected" would be a lie
    peer = scripted(_silent)
    link = make_link(command_timeout_s=0.3, reconnect_max_s=0.4)
    states, connected, logs = [], [], []
    link.state_changed.connect(states.append)
    link.connected.connect(lambda: connected.append(True))
    link.log.connect(lambda lvl, msg: logs.append((lvl, msg)))
    link.connect_to(*peer.address)
    qtbot.waitUntil(lambda: sum("no controller answered" in m for _, m in logs) >= 3,
                    timeout=5000)
    assert connected == [] and "connected" not in states and link.state != "connected"
    warned = [m for lvl, m in logs if "no controller answered" in m]
    assert all(lvl == "warning" for lvl, m in logs if "no controller answered" in m)
    assert (f"{peer.address[0]}:{peer.address[1]} accepted the connection, but no controller "
            "answered the handshake's POSE within 0.3 s") in warned[0]
    # every attempt asked once, on a connection of its own, and the back-off grew
    assert [line.split()[1] for line in peer.received][:3] == [b"POSE"] * 3
    assert [m.rsplit(" in ", 1)[1] for m in warned[:3]] == ["0.2 s", "0.4 s", "0.4 s"]
    cmd = _finish(qtbot, link.ping())
    assert cmd.reason == "robot link not connected"
    # the controller wakes up: the next attempt is answered and the link is connected
    peer.respond = _ok_everything
    qtbot.waitUntil(lambda: link.state == "connected", timeout=5000)
    assert connected == [True]


def test_a_controller_that_refuses_the_handshake_still_answers(qtbot, make_link, scripted):
    peer = scripted(lambda line: [f"ERR {line.split()[0].decode()} 500 booting\n".encode()])
    link = make_link()
    logs = []
    link.log.connect(lambda lvl, msg: logs.append((lvl, msg)))
    _connect(qtbot, link, peer.address)
    assert any(lvl == "warning" and "handshake's POSE was answered with an error" in m
               and "500 (INTERNAL) booting" in m for lvl, m in logs), logs


def test_motion_without_done_times_out_and_sends_stop(qtbot, make_link, scripted):
    peer = scripted(_ok_everything)  # OKs the MOVEL, never says DONE
    link = make_link(motion_timeout_s=0.4)
    _connect(qtbot, link, peer.address)
    move = _finish(qtbot, link.move_linear(HOME, 100.0), timeout=3000)
    assert move.state == "failed"
    assert move.reason == f"motion #{move.id} not done within 0.4 s"
    qtbot.waitUntil(lambda: any(b"STOP" in line for line in peer.received), timeout=2000)
    assert [line.split()[1] for line in peer.received] == [b"POSE", b"MOVEL", b"STOP"]


def test_bad_pose_reply_fails_the_command(qtbot, make_link, scripted):
    peer = scripted(lambda line: [f"OK {line.split()[0].decode()} 1 2 3 4 5\n".encode()])
    link = make_link()
    _connect(qtbot, link, peer.address)
    cmd = _finish(qtbot, link.get_pose())
    assert cmd.state == "failed" and "5 values, expected 6" in cmd.reason


def test_peer_hang_up_fails_pending_and_backs_off(qtbot, make_link, scripted):
    peer = scripted(_handshake_then(_silent))
    link = make_link(reconnect_max_s=0.4)
    logs = []
    link.log.connect(lambda lvl, msg: logs.append(msg))
    _connect(qtbot, link, peer.address)
    cmd = link.ping()
    peer.close()  # the controller goes away and stays away
    _finish(qtbot, cmd, timeout=1000)
    assert cmd.state == "failed" and cmd.reason.startswith("robot link lost")
    qtbot.waitUntil(lambda: sum("reconnecting" in m for m in logs) >= 4, timeout=5000)
    delays = [m.rsplit(" in ", 1)[1] for m in logs if "reconnecting" in m][:4]
    assert delays == ["0.2 s", "0.4 s", "0.4 s", "0.4 s"]  # doubling, capped at 0.4 s
    assert link.state in ("connecting", "disconnected")


def test_close_fails_pending_and_stops_reconnecting(qtbot, make_link, scripted):
    peer = scripted(_handshake_then(_silent))
    link = make_link()
    _connect(qtbot, link, peer.address)
    cmd = link.ping()
    reasons = []
    link.disconnected.connect(reasons.append)
    link.close()
    assert cmd.state == "failed" and cmd.reason == "robot link closed"
    assert reasons == ["robot link closed"] and link.state == "disconnected"
    qtbot.wait(500)
    assert link.state == "disconnected" and len(peer.clients) == 1


def test_ids_are_never_reused_by_one_link(qtbot, make_link, scripted):
    peer = scripted(_ok_everything)
    link = make_link()
    _connect(qtbot, link, peer.address)
    first = [_finish(qtbot, link.ping()).id for _ in range(3)]
    peer.drop_clients()  # the controller drops us; the link comes back on its own
    qtbot.waitUntil(lambda: link.state == "connected" and len(peer.clients) == 1,
                    timeout=5000)
    second = [_finish(qtbot, link.ping()).id for _ in range(3)]
    assert first + second == sorted(set(first + second))


def test_muted_simulated_controller_is_lost_then_found_again(qtbot, make_link, sim_cell):
    # the real simulator keeps the TCP connection open and stops answering
    link = make_link(poll_pose_hz=5.0, command_timeout_s=0.5, reconnect_max_s=0.5)
    lost = []
    link.disconnected.connect(lost.append)
    _connect(qtbot, link, sim_cell.robot_address)
    assert _finish(qtbot, link.ping()).state == "done"
    t_mute = time.monotonic()
    sim_cell.control("robot_mute", mute=True)
    qtbot.waitUntil(lambda: bool(lost), timeout=5000)
    t_lost = time.monotonic()
    assert "no reply from the controller for 0.5 s" in lost[0], lost[0]
    assert sim_cell.truth()["robot_muted"] is True
    sim_cell.control("robot_mute", mute=False)
    qtbot.waitUntil(lambda: link.state == "connected", timeout=10000)
    assert _finish(qtbot, link.get_pose()).state == "done"
    print(f"\nsilence reported as a lost link {1000 * (t_lost - t_mute):.0f} ms after the mute")
